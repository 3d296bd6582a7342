"""What a LeRobot dataset does not hold, supplied by the user: poses read from named features, and intrinsics.

LeRobot has no standard feature for a camera pose, a base pose or camera intrinsics, so each is named:

- ``--camera-pose-key KEY``: ``T_world_cam`` of the OpenCV optical frame (x right, y down, z forward) in the
  world, per frame: 16 numbers (the 4 x 4 matrix, row-major) or 7 (``x y z qx qy qz qw``: position in metres, then
  the unit quaternion in ROS's ``geometry_msgs/Pose`` order; ``--quaternion-order wxyz`` for ``qw`` first).
- ``--base-pose-key KEY``: ``x, y, theta`` of the base in the same world (metres, radians CCW from world x).
- ``KEY[a:b]`` takes values ``a`` to ``b`` of a feature's flattened values, for poses packed into
  ``observation.state`` (``observation.state[0:3]``).
- ``--intrinsics fx,fy,cx,cy`` in pixels of the images, as ``make_episode`` takes them; or a JSON / YAML file:
  ``{"fx", "fy", "cx", "cy"}`` (the same numbers), a ROS ``CameraInfo`` (``k`` or ``K``, ``width``, ``height``)
  or a ROS calibration file (``camera_matrix.data``, ``image_width``, ``image_height``). The ROS forms put the
  top-left pixel's centre at 0, ours at 0.5, so their ``cx, cy`` gain half a pixel, as ``bag to-episode`` does.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..input_limits import JsonLimitError, read_bounded_json
from .frames_to_views import ROS_PIXEL_CENTRE_OFFSET
from .lerobot_errors import FeatureError, LeRobotError

_KEY = re.compile(r"^(?P<key>[^\[\]]+?)(?:\[(?P<start>\d*):(?P<stop>\d*)\])?$")
UNIT_QUATERNION_TOLERANCE = (
    1e-3  # float32 storage keeps the norm within 1e-6; 1e-3 still refuses a non-quaternion
)
MAX_CAMERA_FILE_BYTES = 1 << 20


@dataclass(frozen=True)
class KeySpec:
    """A feature name with an optional ``[start:stop]`` of its flattened values."""

    text: str
    key: str
    start: int | None = None
    stop: int | None = None

    def select(self, values: np.ndarray) -> np.ndarray:
        flat = values.reshape(values.shape[0], -1)
        return flat[:, self.start : self.stop] if self.start is not None or self.stop is not None else flat


def parse_key(text: str, flag: str, dataset) -> KeySpec:
    match = _KEY.match(text.strip()) if isinstance(text, str) else None
    if not match:
        raise FeatureError(dataset, flag, f"{text!r} must be a feature name, optionally with [start:stop]")
    start, stop = (int(match[g]) if match[g] else None for g in ("start", "stop"))
    return KeySpec(text.strip(), match["key"], start, stop)


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3 x 3 rotation of the unit quaternion ``(x, y, z, w)``."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def camera_poses(
    values: np.ndarray, spec: KeySpec, described: str, order: str, dataset, frames
) -> list[np.ndarray]:
    """``T_world_cam`` (4 x 4 float64) per row of ``values`` (rows x n, n = 16 or 7)."""
    count = values.shape[1]
    if count == 16:
        return [row.astype(np.float64).reshape(4, 4) for row in values]
    if count != 7:
        raise FeatureError(
            dataset,
            f"--camera-pose-key {spec.text}",
            f"gives {count} values a frame ({described}); a camera pose is 16 (T_world_cam, the 4x4 matrix "
            "row-major) or 7 (x y z qx qy qz qw)",
        )
    poses = []
    for frame, row in zip(frames, values.astype(np.float64)):
        q = row[3:] if order == "xyzw" else row[[4, 5, 6, 3]]
        norm = float(np.linalg.norm(q))
        if not abs(norm - 1.0) <= UNIT_QUATERNION_TOLERANCE:
            raise FeatureError(
                dataset,
                f"--camera-pose-key {spec.text} (frame {frame})",
                f"quaternion {np.round(row[3:], 6).tolist()} has norm {norm:.6f}, not 1: not x y z + a unit quaternion?",
            )
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = quaternion_matrix(*(q / norm)), row[:3]
        poses.append(T)
    return poses


def base_poses(
    values: np.ndarray, spec: KeySpec, described: str, dataset
) -> list[tuple[float, float, float]]:
    if values.shape[1] != 3:
        raise FeatureError(
            dataset,
            f"--base-pose-key {spec.text}",
            f"gives {values.shape[1]} values a frame ({described}); a base pose is 3 (x, y, theta): "
            "take them with KEY[start:stop] if they sit inside a larger feature",
        )
    return [tuple(float(v) for v in row) for row in values]


def _numbers(value, count: int) -> list[float] | None:
    flat = np.asarray(value, dtype=object).reshape(-1).tolist() if isinstance(value, (list, tuple)) else None
    if (
        flat is None
        or len(flat) != count
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in flat)
    ):
        return None
    return [float(v) for v in flat]


def _from_document(doc, source: str, dataset) -> dict:
    where = f"--intrinsics {source}"
    if not isinstance(doc, dict):
        raise LeRobotError(dataset, where, f"must hold an object, got {type(doc).__name__}")
    size = {}
    for ours, theirs in (("width", "image_width"), ("height", "image_height")):
        if doc.get(ours, doc.get(theirs)) is not None:
            size[ours] = doc.get(ours, doc.get(theirs))
    if all(k in doc for k in ("fx", "fy", "cx", "cy")):
        return {**{k: doc[k] for k in ("fx", "fy", "cx", "cy")}, **size}
    matrix = doc.get("k", doc.get("K"))
    if matrix is None and isinstance(doc.get("camera_matrix"), dict):
        matrix = doc["camera_matrix"].get("data")
    K = _numbers(matrix, 9)
    if K is None:
        raise LeRobotError(
            dataset,
            where,
            "needs fx, fy, cx, cy (pixels, as make_episode takes them), a CameraInfo's k / K (9 numbers) "
            "or a calibration file's camera_matrix.data",
        )
    centre = ROS_PIXEL_CENTRE_OFFSET  # ROS / OpenCV put the top-left pixel's centre at 0, we at 0.5
    return {"fx": K[0], "fy": K[4], "cx": K[2] + centre, "cy": K[5] + centre, **size}


def parse_intrinsics(text: str, dataset) -> dict:
    """``--intrinsics``: the dict of ``fx, fy, cx, cy`` (and ``width``, ``height`` when a file gives them) that
    ``make_episode`` checks against each image."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) == 4:
        try:
            return dict(zip(("fx", "fy", "cx", "cy"), map(float, parts)))
        except ValueError:
            pass
    path = Path(text).expanduser()
    if not path.is_file():
        raise LeRobotError(
            dataset,
            "--intrinsics",
            f"{text!r} is neither fx,fy,cx,cy (4 numbers, pixels) nor a JSON / YAML file",
        )
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        if path.stat().st_size > MAX_CAMERA_FILE_BYTES:
            raise LeRobotError(dataset, f"--intrinsics {text}", f"is over {MAX_CAMERA_FILE_BYTES:,} bytes")
        try:
            doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise LeRobotError(
                dataset, f"--intrinsics {text}", f"is not YAML: {str(exc).splitlines()[0]}"
            ) from None
    else:
        try:
            doc = read_bounded_json(path, max_bytes=MAX_CAMERA_FILE_BYTES)
        except JsonLimitError as exc:
            raise LeRobotError(dataset, f"--intrinsics {text}", str(exc)) from None
    return _from_document(doc, text, dataset)
