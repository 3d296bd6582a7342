"""The one image path: resize once, with the architecture's factor, inside an explicit pixel budget.

Qwen-VL processors resize again if handed an image whose sides are not multiples of
``patch_size * merge_size``; RoboBrain 2.5's own inference script resizes twice because
``qwen_vl_utils.process_vision_info`` defaults to Qwen2.5-VL's patch 14. We resize here with
qwen-vl-utils' ``smart_resize`` rule and the right factor (32 for Qwen3-VL, 28 for Qwen2.5-VL), then
tell the processor not to resize, and keep both sizes so absolute-pixel answers map back exactly.

The rule is written out here (``smart_resize``) rather than imported: ``qwen_vl_utils`` imports torch
and torchvision at module level, so every client that only needs the arithmetic (the openai client,
a replay run, ``parse``) paid their import. tests/engine/test_images.py holds it equal to the
installed qwen-vl-utils' on random sizes and budgets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from PIL import Image

from .types import ImageSize

# patch_size * spatial_merge_size of each architecture's vision tower.
ARCH_RESIZE_FACTOR = {"qwen3_vl": 32, "qwen3_vl_moe": 32, "qwen2_5_vl": 28, "qwen2_vl": 28}
ARCH_PATCH_SIZE = {"qwen3_vl": 16, "qwen3_vl_moe": 16, "qwen2_5_vl": 14, "qwen2_vl": 14}
MAX_ASPECT_RATIO = 200  # qwen-vl-utils' MAX_RATIO: a longer side past 200x the shorter is refused


@dataclass(frozen=True)
class PixelBudget:
    """Bounds on resized width*height, in pixels (the processor's ``shortest_edge``/``longest_edge``)."""

    min_pixels: int
    max_pixels: int

    def __post_init__(self) -> None:
        if not 0 < self.min_pixels <= self.max_pixels:
            raise ValueError(
                f"PixelBudget needs 0 < min_pixels <= max_pixels, got {self.min_pixels}, {self.max_pixels}"
            )


@dataclass(frozen=True)
class PreparedImage:
    """An image resized for the vision tower, with its original and resized sizes."""

    image: Image.Image
    original: ImageSize
    resized: ImageSize


def resize_factor(arch: str) -> int:
    if arch not in ARCH_RESIZE_FACTOR:
        raise KeyError(f"no resize factor for architecture {arch!r}; known: {sorted(ARCH_RESIZE_FACTOR)}")
    return ARCH_RESIZE_FACTOR[arch]


def smart_resize(height: int, width: int, factor: int, min_pixels: int, max_pixels: int) -> tuple[int, int]:
    """``(height, width)`` both multiples of ``factor``, with ``min_pixels <= h * w <= max_pixels`` and the
    aspect ratio kept as well as that allows: qwen-vl-utils' ``smart_resize``, step for step."""
    if not 0 < min_pixels <= max_pixels:
        raise ValueError(f"need 0 < min_pixels <= max_pixels, got {min_pixels}, {max_pixels}")
    if max(height, width) / min(height, width) > MAX_ASPECT_RATIO:
        raise ValueError(
            f"absolute aspect ratio must be smaller than {MAX_ASPECT_RATIO}, "
            f"got {max(height, width) / min(height, width)}"
        )
    h_bar = max(factor, round(height / factor) * factor)
    w_bar = max(factor, round(width / factor) * factor)
    if h_bar * w_bar > max_pixels:
        beta = math.sqrt((height * width) / max_pixels)
        h_bar = math.floor(height / beta / factor) * factor
        w_bar = math.floor(width / beta / factor) * factor
    elif h_bar * w_bar < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h_bar = math.ceil(height * beta / factor) * factor
        w_bar = math.ceil(width * beta / factor) * factor
    return h_bar, w_bar


def resized_size(width: int, height: int, arch: str, budget: PixelBudget) -> ImageSize:
    """The size the vision tower sees for a ``width`` x ``height`` image (qwen-vl-utils' rule)."""
    h, w = smart_resize(
        height, width, factor=resize_factor(arch), min_pixels=budget.min_pixels, max_pixels=budget.max_pixels
    )
    return ImageSize(width=int(w), height=int(h))


def prepare_image(image: np.ndarray, arch: str, budget: PixelBudget) -> PreparedImage:
    """Resize an H x W x 3 uint8 RGB array once, as qwen-vl-utils' ``fetch_image`` would."""
    original = ImageSize(width=int(image.shape[1]), height=int(image.shape[0]))
    target = resized_size(original.width, original.height, arch, budget)
    pil = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    if (target.width, target.height) != (original.width, original.height):
        pil = pil.resize((target.width, target.height), resample=Image.Resampling.BICUBIC)
    return PreparedImage(image=pil, original=original, resized=target)
