"""Pinhole intrinsics and the two maps between pixels and the OpenCV camera frame.

Pixel coordinates are *continuous* and measured from the image's top-left corner: ``u`` grows to
the right from the left edge, ``v`` grows down from the top edge, so the pixel in column ``i`` and
row ``j`` covers ``[i, i+1) x [j, j+1)`` and its centre is ``(i + 0.5, j + 0.5)``. This is the
convention the grounding formats use (native 0-1000 maps ``x = 1000`` to ``u = W``, the right
edge) and the one MuJoCo renders with, so a centred principal point is ``(W / 2, H / 2)``.
To read the array under a pixel, index ``image[int(v), int(u)]``.

Camera frame: OpenCV optical (x right, y down, z forward), metres.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of one image as stored (before any resize a model processor does).

    ``fx, fy`` are focal lengths and ``cx, cy`` the principal point, all in pixels of the stored
    image; ``width, height`` its size in pixels. No lens distortion: our images are rendered.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"CameraIntrinsics.{name} must be a finite number of pixels, got {value!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"CameraIntrinsics focal lengths must be > 0 px, got fx={self.fx}, fy={self.fy}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value <= 0:
                raise ValueError(
                    f"CameraIntrinsics.{name} must be a positive integer of pixels, got {value!r}"
                )

    @classmethod
    def from_fovy(cls, fovy_rad: float, width: int, height: int) -> CameraIntrinsics:
        """Intrinsics of a MuJoCo-style camera: vertical field of view, square pixels, centred.

        MuJoCo's ``fovy`` is the *vertical* full angle (``fy = H / 2 / tan(fovy / 2)``); the
        horizontal angle follows from the aspect ratio. ``fovy_rad`` is in radians (MJCF writes
        degrees: convert with ``math.radians``).
        """
        if not 0.0 < fovy_rad < math.pi:
            raise ValueError(f"fovy_rad must be in (0, pi) radians, got {fovy_rad!r} (degrees passed?)")
        f = (height / 2.0) / math.tan(fovy_rad / 2.0)
        return cls(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=int(width), height=int(height))

    @classmethod
    def from_fovx(cls, fovx_rad: float, width: int, height: int) -> CameraIntrinsics:
        """Like :meth:`from_fovy` but from the horizontal full angle (radians), as datasheets give."""
        if not 0.0 < fovx_rad < math.pi:
            raise ValueError(f"fovx_rad must be in (0, pi) radians, got {fovx_rad!r} (degrees passed?)")
        f = (width / 2.0) / math.tan(fovx_rad / 2.0)
        return cls(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=int(width), height=int(height))

    @property
    def fovy(self) -> float:
        """Vertical full field of view in radians (what MuJoCo's camera ``fovy`` means)."""
        return 2.0 * math.atan(self.height / 2.0 / self.fy)

    @property
    def fovx(self) -> float:
        """Horizontal full field of view in radians."""
        return 2.0 * math.atan(self.width / 2.0 / self.fx)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 ``K`` matrix (pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def contains(self, u: float, v: float) -> bool:
        """Whether the continuous pixel ``(u, v)`` lies inside the image (``0 <= u < W``, ``0 <= v < H``)."""
        return 0.0 <= u < self.width and 0.0 <= v < self.height

    def to_dict(self) -> dict:
        """JSON-ready form (the episode file's ``intrinsics`` field)."""
        return {
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "width": int(self.width),
            "height": int(self.height),
        }


def unproject_pixel(u: float, v: float, z: float, intrinsics: CameraIntrinsics) -> np.ndarray:
    """The 3D point (metres, OpenCV camera frame) seen at continuous pixel ``(u, v)`` at z-depth ``z``.

    ``z`` is the distance along the optical axis (what depth images store), not the ray length.
    """
    if not math.isfinite(z) or z <= 0:
        raise ValueError(f"unproject_pixel needs a finite depth > 0 m, got z={z!r} at pixel ({u}, {v})")
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    return np.array([x, y, z], dtype=np.float64)


def project_point(p_cam: np.ndarray, intrinsics: CameraIntrinsics) -> tuple[float, float]:
    """Continuous pixel ``(u, v)`` of a point in the OpenCV camera frame (metres).

    Raises ``ValueError`` for points at or behind the camera (``z <= 0``), which have no pixel;
    points in front but outside the image return coordinates outside ``[0, W) x [0, H)`` (check
    with :meth:`CameraIntrinsics.contains`).
    """
    p = np.asarray(p_cam, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(p)):
        raise ValueError(f"project_point needs a finite point, got {p.tolist()}")
    if p[2] <= 0:
        raise ValueError(f"point {p.tolist()} is at or behind the camera (z = {p[2]:.4f} m <= 0); no pixel")
    u = intrinsics.fx * p[0] / p[2] + intrinsics.cx
    v = intrinsics.fy * p[1] / p[2] + intrinsics.cy
    return float(u), float(v)
