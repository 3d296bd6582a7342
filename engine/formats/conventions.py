"""The three coordinate conventions models answer in, each with one parser and one formatter.

- ``NATIVE_1000`` (Qwen3-VL, RoboBrain 2.5, Qwen2-VL): integers 0..1000 relative to the original
  image, ``u_px = x / 1000 * W``.
- ``NORMALIZED`` (the paper's ``{"u", "v"}``): fractions of the image, ``u_px = u * W``.
- ``ABSOLUTE_RESIZED`` (Qwen2.5-VL, RoboBrain 2.0): pixels of the image the vision encoder saw after
  ``smart_resize``, ``u_px = x * W / resized_W``.

Pixels are continuous: ``u`` runs from 0 (left edge) to ``W`` (right edge), so a model's ``1000`` is
the edge itself (``PixelPoint.to_index`` maps it to the last column). Models overshoot the edge:
Qwen2.5-VL writes 644 on a 644-wide input, and its boxes reach past the resized image (Qwen's
maintainers advise clipping them: QwenLM/Qwen3-VL issue 1035, box ``[19, 300, 154, 476]`` on a
364x448 input). Values up to ``clip_tolerance`` of the range beyond either end are clipped to the
edge, and the parse says so (``GroundingAnswer.clipped``); anything further is rejected, because it
almost always means the model answered in another convention.
"""

from __future__ import annotations

import enum
import math

from .errors import AnswerRejected
from .types import ImageGeometry

EDGE_TOLERANCE = 0.01
"""Fraction of a fixed grid (0-1000, 0-1) a value may overshoot an edge and still be clipped to it."""
RESIZED_EDGE_TOLERANCE = 0.25
"""The same for absolute pixels of the resized image, whose boxes overshoot by several percent."""


class CoordinateConvention(enum.Enum):
    NATIVE_1000 = "native-1000"
    NORMALIZED = "normalized"
    ABSOLUTE_RESIZED = "absolute-resized"

    @property
    def clip_tolerance(self) -> float:
        """Fraction of the range a value may overshoot an edge and still be clipped to it."""
        return RESIZED_EDGE_TOLERANCE if self is CoordinateConvention.ABSOLUTE_RESIZED else EDGE_TOLERANCE

    @property
    def integer(self) -> bool:
        """Whether canonical answers in this convention are integers (else 3-decimal fractions)."""
        return self is not CoordinateConvention.NORMALIZED


def model_extent(convention: CoordinateConvention, geometry: ImageGeometry | None) -> tuple[float, float]:
    """The model-coordinate value that means the right and bottom edge, ``(x_max, y_max)``."""
    if convention is CoordinateConvention.NATIVE_1000:
        return 1000.0, 1000.0
    if convention is CoordinateConvention.NORMALIZED:
        return 1.0, 1.0
    if geometry is None or not geometry.has_resized:
        raise AnswerRejected(
            "absolute-pixel answers are in the resized image the vision encoder saw; pass its size "
            "(--resized-width/--resized-height, ImageGeometry.resized_width/resized_height)"
        )
    return float(geometry.resized_width), float(geometry.resized_height)


def _require_geometry(convention: CoordinateConvention, geometry: ImageGeometry | None) -> ImageGeometry:
    if geometry is None:
        raise AnswerRejected(
            f"{convention.value} coordinates need the stored image size to become pixels; pass "
            "ImageGeometry(width, height) (--width/--height)"
        )
    return geometry


def _clip_axis(
    axis: str, value: float, extent: float, convention: CoordinateConvention, clipped: list[str] | None
) -> float:
    if not math.isfinite(value):
        raise AnswerRejected(f"{axis}={value!r} is not a finite number")
    slack = convention.clip_tolerance * extent
    if value < -slack or value > extent + slack:
        raise AnswerRejected(
            f"{axis}={value:g} is outside 0..{extent:g} for {convention.value} coordinates "
            "(did the model answer in another coordinate convention?)"
        )
    inside = min(max(value, 0.0), extent)
    if inside != value and clipped is not None:
        clipped.append(f"{axis}={value:g} clipped to {inside:g}")
    return inside


def to_pixels(
    convention: CoordinateConvention,
    x: float,
    y: float,
    geometry: ImageGeometry | None,
    clipped: list[str] | None = None,
) -> tuple[float, float]:
    """Model coordinates -> ``(u, v)`` pixels of the stored image. Raises ``AnswerRejected``.

    A value past an edge (within ``convention.clip_tolerance``) is clipped to it, and ``clipped``
    (when given) gets one line per clipped value, in model units."""
    geometry = _require_geometry(convention, geometry)
    x_max, y_max = model_extent(convention, geometry)
    x = _clip_axis("x", float(x), x_max, convention, clipped)
    y = _clip_axis("y", float(y), y_max, convention, clipped)
    return x * geometry.width / x_max, y * geometry.height / y_max  # exact when the sizes match


def from_pixels(
    convention: CoordinateConvention, u: float, v: float, geometry: ImageGeometry | None
) -> tuple[int, int] | tuple[float, float]:
    """``(u, v)`` pixels -> the canonical model coordinates: ints, or fractions with 3 decimals.

    This writes supervision targets, so a pixel outside the image is a labelling bug: ``ValueError``.
    """
    if geometry is None:
        raise ValueError(f"formatting {convention.value} coordinates needs geometry=ImageGeometry(...)")
    try:
        x_max, y_max = model_extent(convention, geometry)
    except AnswerRejected as error:
        raise ValueError(error.reason) from None
    values = []
    for axis, pixel, size, extent in (("u", u, geometry.width, x_max), ("v", v, geometry.height, y_max)):
        pixel = float(pixel)
        if not math.isfinite(pixel) or pixel < 0.0 or pixel > size:
            raise ValueError(f"pixel {axis}={pixel!r} is outside the image (0..{size})")
        scaled = pixel / size * extent
        values.append(min(max(round(scaled), 0), int(extent)) if convention.integer else round(scaled, 3))
    return values[0], values[1]
