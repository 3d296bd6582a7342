"""The crop a second grounding pass looks at: a window around the first point, enlarged back to the
view's size (``PipelineConfig.affordance_zoom``).

Why enlarge instead of handing the crop over as it is: the image path resizes every image into the
model's pixel budget, so a small crop would reach the model at the same pixels per token as the
full view and the zoom would gain nothing. Enlarged to the view's own size, each image token covers
``1 / zoom`` of the scene it covered before. The window keeps the view's aspect ratio and is
shifted, never shrunk, to stay inside the image; points map back with each axis's own scale (the
two differ only by the rounding to whole pixels).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class ZoomWindow:
    """The crop ``[left, left + width) x [top, top + height)`` of the original view, in pixels, and
    the enlarged image's size ``enlarged_width`` x ``enlarged_height``."""

    left: int
    top: int
    width: int
    height: int
    enlarged_width: int
    enlarged_height: int

    def to_original(self, u: float, v: float) -> tuple[float, float]:
        """A point of the enlarged crop, in the original view's pixels."""
        return (
            self.left + u * self.width / self.enlarged_width,
            self.top + v * self.height / self.enlarged_height,
        )


def zoom_window(width: int, height: int, u: float, v: float, zoom: float) -> ZoomWindow:
    """The window of a ``width`` x ``height`` view centred on ``(u, v)`` as far as the image allows."""
    if width < 1 or height < 1:
        raise ValueError(f"zoom_window: the view must have pixels, got {width} x {height}")
    if not zoom >= 1.0:
        raise ValueError(f"zoom_window: zoom must be >= 1, got {zoom}")
    if not (np.isfinite(u) and np.isfinite(v)):
        raise ValueError(f"zoom_window: the point must be finite, got ({u}, {v})")
    crop_w, crop_h = max(1, round(width / zoom)), max(1, round(height / zoom))
    left = int(min(max(round(u - crop_w / 2), 0), width - crop_w))
    top = int(min(max(round(v - crop_h / 2), 0), height - crop_h))
    return ZoomWindow(
        left,
        top,
        crop_w,
        crop_h,
        enlarged_width=width,
        enlarged_height=max(1, round(crop_h * width / crop_w)),
    )


def zoomed_crop(rgb: np.ndarray, u: float, v: float, zoom: float) -> tuple[np.ndarray, ZoomWindow]:
    """``(enlarged crop, its window)``: the crop around ``(u, v)`` resized to ``rgb``'s width, its
    height in the window's proportion."""
    height, width = rgb.shape[:2]
    window = zoom_window(width, height, u, v, zoom)
    crop = rgb[window.top : window.top + window.height, window.left : window.left + window.width]
    size = (window.enlarged_width, window.enlarged_height)
    return np.ascontiguousarray(cv2.resize(crop, size, interpolation=cv2.INTER_LINEAR)), window


__all__ = ["ZoomWindow", "zoom_window", "zoomed_crop"]
