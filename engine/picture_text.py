"""Text on the result picture: one font, measured wrapping, drawing onto an RGB array.

Why not cv2's Hershey fonts: they have no real glyph metrics, so a caption cannot be wrapped to a
band's width, and they lack "θ" and arrows. DejaVu Sans ships with matplotlib (a dependency
already), and Pillow draws it the same way on every run, so the PNG stays byte-identical.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

Colour = tuple[int, int, int]


@lru_cache(maxsize=16)
def font(size: int, bold: bool = False) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """DejaVu Sans (bold) at ``size`` px from matplotlib's data folder; Pillow's own font if that is gone."""
    import matplotlib

    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name
    try:
        return ImageFont.truetype(str(path), size)
    except OSError:
        return ImageFont.load_default()


def text_width(text: str, size: int, bold: bool = False) -> int:
    """The drawn width of ``text`` in pixels."""
    return int(round(font(size, bold).getlength(text)))


def wrap(text: str, size: int, width: int, bold: bool = False, max_lines: int = 0) -> list[str]:
    """``text`` broken at spaces into lines no wider than ``width`` px (a longer word is cut);
    ``max_lines`` > 0 keeps that many, the last ending in an ellipsis when text was dropped."""
    lines: list[str] = []
    for paragraph in text.split("\n"):
        line = ""
        for word in paragraph.split(" "):
            candidate = f"{line} {word}" if line else word
            if text_width(candidate, size, bold) <= width:
                line = candidate
                continue
            if line:
                lines.append(line)
            while text_width(word, size, bold) > width and len(word) > 1:
                cut = len(word) - 1
                while cut > 1 and text_width(word[:cut], size, bold) > width:
                    cut -= 1
                lines.append(word[:cut])
                word = word[cut:]
            line = word
        lines.append(line)
    if max_lines and len(lines) > max_lines:
        last = lines[max_lines - 1]
        while last and text_width(last + " …", size, bold) > width:
            last = last[:-1]
        lines = lines[: max_lines - 1] + [last.rstrip() + " …"]
    return lines


def draw_texts(
    image: np.ndarray,
    texts: list[tuple[tuple[int, int], str, int, Colour, bool]],
    halo: bool = False,
) -> np.ndarray:
    """``image`` (H x W x 3 uint8) with each ``((x, y), text, size, colour, bold)`` drawn, ``(x, y)``
    its top-left; ``halo`` puts a white outline round the letters so they read over lines."""
    canvas = Image.fromarray(image)
    draw = ImageDraw.Draw(canvas)
    for (x, y), text, size, colour, bold in texts:
        draw.text(
            (x, y),
            text,
            fill=colour,
            font=font(size, bold),
            stroke_width=2 if halo else 0,
            stroke_fill=(255, 255, 255),
        )
    return np.asarray(canvas).copy()
