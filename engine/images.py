"""The one image path: resize once, with the architecture's factor, inside an explicit pixel budget.

Qwen-VL processors resize again if handed an image whose sides are not multiples of
``patch_size * merge_size``; RoboBrain 2.5's own inference script resizes twice because
``qwen_vl_utils.process_vision_info`` defaults to Qwen2.5-VL's patch 14. We resize here with
``qwen_vl_utils.smart_resize`` and the right factor (32 for Qwen3-VL, 28 for Qwen2.5-VL), then tell
the processor not to resize, and keep both sizes so absolute-pixel answers map back exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image

from .types import ImageSize

# patch_size * spatial_merge_size of each architecture's vision tower.
ARCH_RESIZE_FACTOR = {"qwen3_vl": 32, "qwen3_vl_moe": 32, "qwen2_5_vl": 28, "qwen2_vl": 28}
ARCH_PATCH_SIZE = {"qwen3_vl": 16, "qwen3_vl_moe": 16, "qwen2_5_vl": 14, "qwen2_vl": 14}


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


def resized_size(width: int, height: int, arch: str, budget: PixelBudget) -> ImageSize:
    """The size the vision tower sees for a ``width`` x ``height`` image (qwen-vl-utils' rule)."""
    from qwen_vl_utils import smart_resize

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
