"""Drawing on images the model sees: view IDs in the bottom-right corner and the red affordance dot."""

from __future__ import annotations

import cv2
import numpy as np


def draw_view_id(rgb: np.ndarray, view_id: int) -> np.ndarray:
    """A copy of ``rgb`` with ``view_id`` in white on a black box in the bottom-right corner.

    The label scales with the image (about 1/12 of the shorter side) so it survives the resize to
    the model's pixel budget.
    """
    image = np.ascontiguousarray(rgb.copy())
    height, width = image.shape[:2]
    text = str(view_id)
    scale = max(0.4, min(height, width) / 240.0)
    thickness = max(1, int(round(scale * 2)))
    (text_w, text_h), baseline = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    pad = max(2, int(round(4 * scale)))
    x1, y1 = width - text_w - 2 * pad, height - text_h - baseline - 2 * pad
    cv2.rectangle(image, (x1, y1), (width - 1, height - 1), (0, 0, 0), thickness=-1)
    cv2.putText(
        image,
        text,
        (x1 + pad, height - baseline - pad),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        (255, 255, 255),
        thickness,
        cv2.LINE_AA,
    )
    return image


def draw_red_dot(rgb: np.ndarray, u: float, v: float) -> np.ndarray:
    """A copy of ``rgb`` with a filled red dot (white rim) centred on continuous pixel ``(u, v)``."""
    image = np.ascontiguousarray(rgb.copy())
    radius = max(3, int(round(min(image.shape[:2]) / 60)))
    centre = (int(round(u - 0.5)), int(round(v - 0.5)))
    cv2.circle(
        image, centre, radius + max(1, radius // 3), (255, 255, 255), thickness=-1, lineType=cv2.LINE_AA
    )
    cv2.circle(image, centre, radius, (255, 0, 0), thickness=-1, lineType=cv2.LINE_AA)
    return image
