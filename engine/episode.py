"""The pipeline's input: a task, a robot and K remembered RGB-D views, and their on-disk folder.

Folder layout (DESIGN "Episode"), views numbered ``k = 0 .. K-1`` oldest first::

    episode.json    format_version, task, robot, num_views, per-view intrinsics/T_world_cam/base_pose
    robot/          only for a robot from a file: ``robot`` is then that file's path relative to the
                    folder (``robot/my_robot.toml``, copied there by ``save_episode``), resolved inside it
    rgb_k.png       H x W RGB, 8 bit
    depth_k.npy     H x W float32 z-depth in metres (0, NaN, inf = invalid), or instead
    depth_k.png     H x W 16-bit z-depth in millimetres (0 = invalid)

``load_episode`` checks everything and raises :class:`EpisodeError` naming the file, the field
and the bad value, because a silently wrong episode (millimetres read as metres, a transposed
pose) turns into a confidently wrong base pose much later. ``save_episode`` writes
``episode.json`` last, so a folder with it is complete.

Nothing is read from outside the folder: a file that resolves elsewhere (a symlink out) is
refused. The input limits of ``input_limits`` apply here and to the in-memory constructors alike:
image size (checked from the PNG or .npy header, before any pixel is decoded), names and
instruction (length, control characters, lone surrogates), number magnitudes, views per
episode, and ``episode.json``'s size and nesting.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from unilm_nav.errors import UserError

from .geometry.camera import CameraIntrinsics
from .geometry.depth import valid_depth_mask
from .geometry.frames import base_pose_to_matrix, invert_pose, rigid_transform_problem
from .input_limits import (
    MAX_ABS_POSE_VALUE,
    MAX_EPISODE_JSON_BYTES,
    MAX_FOCAL_PX,
    MAX_IMAGE_PIXELS,
    MAX_IMAGE_SIDE_PX,
    MAX_INSTRUCTION_CHARS,
    MAX_JSON_DEPTH,
    MAX_NAME_CHARS,
    MAX_VIEWS,
    JsonLimitError,
    image_size_problem,
    json_depth,
    number_problem,
    numeric_array_problem,
    png_header_problem,
    read_bounded_json,
    short_repr,
    text_problem,
)
from .robot_file import RobotFileError, copy_robot_file_into, robot_file_in_episode
from .robots import UnknownRobotError, get_robot, is_robot_file

FORMAT_VERSION = 1
TASK_KINDS = ("pick", "place")
MANIFEST = "episode.json"
_VIEW_FILE = re.compile(r"(rgb|depth)_(\d+)\.(png|npy)")
# A median valid depth above this (metres) is an indoor scene stored in millimetres.
_MAX_PLAUSIBLE_MEDIAN_DEPTH_M = 20.0


class EpisodeError(UserError, ValueError):
    """An episode (in memory or on disk) is malformed; ``path`` and ``field`` say where."""

    def __init__(self, path: str | Path, field: str, problem: str):
        self.path, self.field, self.problem = str(path), field, problem
        super().__init__(f"{self.path}: {field}: {problem}")


@dataclass(frozen=True)
class Task:
    """What to do: ``kind`` is ``"pick"`` or ``"place"``; names are free text as the user gave them."""

    kind: str
    object_name: str
    receptacle_name: str
    instruction: str = ""

    def __post_init__(self) -> None:
        if self.kind not in TASK_KINDS:
            raise EpisodeError("Task", "kind", f"{self.kind!r} is not a task kind; use one of {TASK_KINDS}")
        for name in ("object_name", "receptacle_name"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value.strip():
                raise EpisodeError("Task", name, f"must be a non-empty string, got {short_repr(value)}")
            problem = text_problem(value, MAX_NAME_CHARS)
            if problem:
                raise EpisodeError("Task", name, problem)
        problem = text_problem(self.instruction, MAX_INSTRUCTION_CHARS, allow_newlines=True)
        if problem:
            raise EpisodeError("Task", "instruction", problem)


def _check_rgb(rgb: Any, path: str | Path, name: str) -> None:
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise EpisodeError(path, name, f"must be H x W x 3 RGB, got shape {getattr(rgb, 'shape', type(rgb))}")
    if rgb.dtype != np.uint8:
        raise EpisodeError(path, name, f"must be uint8, got dtype {rgb.dtype}")
    check_image_size(rgb.shape, path, name)


def check_image_size(shape: tuple, path: str | Path, name: str) -> None:
    """Refuse an image (``H x W`` or ``H x W x C`` ``shape``) over ``input_limits.MAX_IMAGE_SIDE_PX`` / ``MAX_IMAGE_PIXELS``."""
    problem = image_size_problem(int(shape[1]), int(shape[0]))
    if problem:
        raise EpisodeError(path, name, problem)


def _check_depth(depth: Any, path: str | Path, name: str) -> None:
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        raise EpisodeError(path, name, f"must be H x W, got shape {getattr(depth, 'shape', type(depth))}")
    check_image_size(depth.shape, path, name)
    if depth.dtype != np.float32:
        raise EpisodeError(path, name, f"must be float32 metres, got dtype {depth.dtype}")
    negative = np.isfinite(depth) & (depth < 0)
    if negative.any():
        raise EpisodeError(
            path, name, f"has {int(negative.sum())} negative values (min {np.nanmin(depth):.3f} m)"
        )
    valid = valid_depth_mask(depth)
    if not valid.any():
        raise EpisodeError(path, name, "has no valid value (all 0, NaN or inf)")
    median = float(np.median(depth[valid]))
    if median > _MAX_PLAUSIBLE_MEDIAN_DEPTH_M:
        raise EpisodeError(path, name, f"median {median:.1f}: depth looks like millimetres; store metres")


def _check_same_size(rgb_shape: tuple, depth_shape: tuple, path: str | Path, name: str) -> None:
    if tuple(rgb_shape[:2]) != tuple(depth_shape):
        raise EpisodeError(
            path,
            name,
            f"is {depth_shape[1]}x{depth_shape[0]} (W x H) but the rgb is {rgb_shape[1]}x{rgb_shape[0]}",
        )


def _check_intrinsics(intrinsics: Any, rgb_shape: tuple, path: str | Path, name: str) -> None:
    if not isinstance(intrinsics, CameraIntrinsics):
        raise EpisodeError(path, name, f"must be CameraIntrinsics, got {type(intrinsics).__name__}")
    if (intrinsics.width, intrinsics.height) != (rgb_shape[1], rgb_shape[0]):
        raise EpisodeError(
            path,
            name,
            f"width x height {intrinsics.width}x{intrinsics.height} does not match the image "
            f"{rgb_shape[1]}x{rgb_shape[0]}; give the intrinsics of the image as stored",
        )
    for axis in ("fx", "fy"):
        problem = number_problem(getattr(intrinsics, axis), MAX_FOCAL_PX, positive=True)
        if problem:
            raise EpisodeError(path, f"{name}.{axis}", f"{problem} px")
    # A principal point more than one image size outside the image is no real camera's.
    for axis, size in (("cx", intrinsics.width), ("cy", intrinsics.height)):
        value = getattr(intrinsics, axis)
        if not -size <= value <= 2 * size:
            raise EpisodeError(
                path,
                f"{name}.{axis}",
                f"{value:g} px is far outside the {intrinsics.width}x{intrinsics.height} image",
            )


def intrinsics_from_doc(doc: Any, path: str | Path, name: str, expected: str) -> CameraIntrinsics:
    """``CameraIntrinsics(**doc)`` from JSON or a user's dict, its numbers checked first (no ``OverflowError``).

    ``expected`` says in the refusal which keys the caller wants.
    """
    if isinstance(doc, dict):
        for key in ("fx", "fy", "cx", "cy", "width", "height"):
            if key in doc:
                limit = MAX_FOCAL_PX if key in ("fx", "fy", "cx", "cy") else MAX_IMAGE_SIDE_PX
                problem = number_problem(doc[key], limit)
                if problem:
                    raise EpisodeError(path, f"{name}.{key}", problem)
    try:
        return CameraIntrinsics(**doc)
    except (TypeError, ValueError) as exc:
        raise EpisodeError(path, name, f"{exc}; expected {expected}, got {short_repr(doc, 200)}") from None


def check_pose(T: Any, path: str | Path, name: str) -> None:
    """Refuse ``T`` unless it is a rigid 4x4 transform of plain numbers within ``MAX_ABS_POSE_VALUE``."""
    problem = numeric_array_problem(T, (4, 4), MAX_ABS_POSE_VALUE)
    if problem:
        raise EpisodeError(path, name, f"must be a 4x4 matrix of numbers (metres): {problem}")
    problem = rigid_transform_problem(T)
    if problem:
        raise EpisodeError(
            path, name, f"is not a rigid 4x4 transform: {problem}; got {np.asarray(T).tolist()}"
        )


def _check_base_pose(pose: Any, path: str | Path, name: str) -> None:
    problem = numeric_array_problem(pose, (3,), MAX_ABS_POSE_VALUE)
    if problem:
        raise EpisodeError(
            path,
            name,
            f"must be 3 finite numbers [x m, y m, theta rad], got {short_repr(pose, 120)}: {problem}",
        )


@dataclass(frozen=True)
class Observation:
    """One remembered view: images as stored, the camera and the base pose when it was taken.

    ``rgb`` H x W x 3 uint8; ``depth`` H x W float32 z-depth metres; ``intrinsics`` of that size;
    ``T_world_cam`` 4x4 OpenCV camera pose in the world; ``base_pose`` ``(x, y, theta)`` metres and
    radians CCW from world x. (Frozen fields; the arrays themselves are not copied or locked.)
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray
    base_pose: tuple[float, float, float]

    def __post_init__(self) -> None:
        _check_rgb(self.rgb, "Observation", "rgb")
        _check_depth(self.depth, "Observation", "depth")
        _check_same_size(self.rgb.shape, self.depth.shape, "Observation", "depth")
        _check_intrinsics(self.intrinsics, self.rgb.shape, "Observation", "intrinsics")
        check_pose(self.T_world_cam, "Observation", "T_world_cam")
        _check_base_pose(self.base_pose, "Observation", "base_pose")
        object.__setattr__(self, "base_pose", tuple(float(v) for v in self.base_pose))
        object.__setattr__(self, "T_world_cam", np.asarray(self.T_world_cam, dtype=np.float64))

    @property
    def T_world_base(self) -> np.ndarray:
        """4x4 base pose in the world, from ``base_pose``."""
        return base_pose_to_matrix(*self.base_pose)

    @property
    def T_base_cam(self) -> np.ndarray:
        """4x4 OpenCV camera pose in this view's base frame."""
        return invert_pose(self.T_world_base) @ self.T_world_cam


@dataclass(frozen=True)
class Episode:
    """A task, the robot (a registry name or a robot file's path) and K observations oldest first;
    ``extras`` is free JSON."""

    task: Task
    robot: str
    observations: tuple[Observation, ...]
    episode_id: str = ""
    extras: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            get_robot(self.robot)
        except (UnknownRobotError, RobotFileError) as exc:
            raise EpisodeError("Episode", "robot", str(exc)) from None
        object.__setattr__(self, "observations", tuple(self.observations))
        if not self.observations or not all(isinstance(o, Observation) for o in self.observations):
            raise EpisodeError("Episode", "observations", "must be one or more Observation objects")
        if len(self.observations) > MAX_VIEWS:
            raise EpisodeError(
                "Episode", "observations", f"{len(self.observations)} views, over the limit of {MAX_VIEWS}"
            )
        problem = text_problem(self.episode_id, MAX_NAME_CHARS)
        if problem:
            raise EpisodeError("Episode", "episode_id", problem)

    @property
    def num_views(self) -> int:
        return len(self.observations)

    @property
    def robot_config(self):
        """The ``RobotConfig`` this episode was recorded with."""
        return get_robot(self.robot)


def save_episode(
    episode: Episode, directory: str | Path, *, depth_format: str = "npy", overwrite: bool = False
) -> Path:
    """Write ``episode`` to ``directory`` (created) and return it; ``episode.json`` is written last.

    ``depth_format="png"`` stores 16-bit millimetres (lossy to 0.5 mm, max 65.535 m, invalid -> 0).
    An existing episode there is refused unless ``overwrite``, which first removes its files.
    """
    if depth_format not in ("npy", "png"):
        raise ValueError(f"depth_format must be 'npy' or 'png', got {depth_format!r}")
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    old = [p for p in out.iterdir() if p.name == MANIFEST or _VIEW_FILE.fullmatch(p.name)]
    if old and not overwrite:
        raise FileExistsError(f"{out} already holds an episode ({old[0].name}); pass overwrite=True")
    try:
        extras = json.loads(json.dumps(episode.extras))
    except (TypeError, ValueError, RecursionError) as exc:
        raise EpisodeError(out / MANIFEST, "extras", f"must be JSON-serialisable: {exc}") from None
    views = [
        {
            "intrinsics": obs.intrinsics.to_dict(),
            "T_world_cam": obs.T_world_cam.tolist(),
            "base_pose": list(obs.base_pose),
        }
        for obs in episode.observations
    ]
    manifest = {
        "format_version": FORMAT_VERSION,
        "episode_id": episode.episode_id,
        "task": {
            "kind": episode.task.kind,
            "object_name": episode.task.object_name,
            "receptacle_name": episode.task.receptacle_name,
            "instruction": episode.task.instruction,
        },
        # a file robot is copied into the folder (robot/) and named relative to it
        "robot": copy_robot_file_into(episode.robot, out) if is_robot_file(episode.robot) else episode.robot,
        "num_views": episode.num_views,
        "views": views,
        "extras": extras,
    }
    text = json.dumps(manifest, indent=2)
    # Refused here, before any file is touched, what load_episode would refuse to read back.
    if json_depth(manifest) > MAX_JSON_DEPTH or len(text.encode()) > MAX_EPISODE_JSON_BYTES:
        raise EpisodeError(
            out / MANIFEST,
            "extras",
            f"makes {MANIFEST} {len(text.encode()):,} bytes nested {json_depth(manifest)} "
            f"deep; the limits are {MAX_EPISODE_JSON_BYTES:,} bytes and {MAX_JSON_DEPTH} levels",
        )
    for path in old:
        path.unlink()
    for k, obs in enumerate(episode.observations):
        Image.fromarray(obs.rgb).save(out / f"rgb_{k}.png")
        if depth_format == "npy":
            np.save(out / f"depth_{k}.npy", obs.depth, allow_pickle=False)
        else:
            mm = np.where(valid_depth_mask(obs.depth), np.round(obs.depth * 1000.0), 0.0)
            if mm.max() > 65535:
                raise EpisodeError(
                    out / f"depth_{k}.png", "depth", f"max {mm.max() / 1000:.2f} m exceeds 65.535 m"
                )
            Image.fromarray(mm.astype(np.uint16)).save(out / f"depth_{k}.png")
    (out / MANIFEST).write_text(text)
    return out


def load_episode(directory: str | Path, *, expected_views: int | None = None) -> Episode:
    """Read and validate an episode folder (see the module docstring); ``expected_views`` pins K."""
    root = Path(directory)
    if not root.is_dir():
        raise EpisodeError(root, "directory", "does not exist or is not a folder")
    mpath = root / MANIFEST
    if not mpath.is_file():
        raise EpisodeError(mpath, "file", f"missing; an episode folder needs {MANIFEST}")
    _check_inside(root, mpath)
    try:
        manifest = read_bounded_json(mpath, max_bytes=MAX_EPISODE_JSON_BYTES)
    except JsonLimitError as exc:
        raise EpisodeError(mpath, "file", str(exc)) from None
    if not isinstance(manifest, dict):
        raise EpisodeError(mpath, "file", f"must hold a JSON object, got {type(manifest).__name__}")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise EpisodeError(
            mpath,
            "format_version",
            f"{manifest.get('format_version')!r} is not supported; expected {FORMAT_VERSION}",
        )
    task_doc = manifest.get("task")
    if not isinstance(task_doc, dict):
        raise EpisodeError(
            mpath, "task", f"must be an object with kind, object_name, receptacle_name; got {task_doc!r}"
        )
    try:
        task = Task(
            **{k: task_doc.get(k, "") for k in ("kind", "object_name", "receptacle_name", "instruction")}
        )
    except EpisodeError as exc:
        raise EpisodeError(mpath, f"task.{exc.field}", exc.problem) from None
    robot = manifest.get("robot")
    try:
        if is_robot_file(robot):  # a robot file, relative to the folder and inside it
            robot = robot_file_in_episode(robot, root)
        get_robot(robot)
    except (UnknownRobotError, RobotFileError) as exc:
        raise EpisodeError(mpath, "robot", str(exc)) from None
    views, k_declared = manifest.get("views"), manifest.get("num_views")
    if isinstance(k_declared, bool) or not isinstance(k_declared, int) or not 1 <= k_declared <= MAX_VIEWS:
        raise EpisodeError(
            mpath, "num_views", f"must be an integer K from 1 to {MAX_VIEWS}, got {short_repr(k_declared)}"
        )
    if not isinstance(views, list) or len(views) != k_declared:
        got = len(views) if isinstance(views, list) else repr(views)
        raise EpisodeError(
            mpath, "views", f"K mismatch: num_views is {k_declared} but views has {got} entries"
        )
    if expected_views is not None and k_declared != expected_views:
        raise EpisodeError(
            mpath, "num_views", f"K mismatch: episode has {k_declared} views, expected {expected_views}"
        )
    for path in sorted(root.iterdir()):
        match = _VIEW_FILE.fullmatch(path.name)
        if match and int(match.group(2)) >= k_declared:
            raise EpisodeError(
                path, "file", f"K mismatch: view {match.group(2)} on disk but num_views is {k_declared}"
            )
    extras = manifest.get("extras", {})
    if not isinstance(extras, dict):
        raise EpisodeError(mpath, "extras", f"must be a JSON object, got {extras!r}")
    episode_id = manifest.get("episode_id", "")
    problem = text_problem(episode_id, MAX_NAME_CHARS)
    if problem:
        raise EpisodeError(mpath, "episode_id", problem)
    observations = tuple(_load_view(root, mpath, k, view) for k, view in enumerate(views))
    return Episode(task=task, robot=robot, observations=observations, episode_id=episode_id, extras=extras)


def _load_view(root: Path, mpath: Path, k: int, view: Any) -> Observation:
    """One view: its manifest entry, ``rgb_k.png`` and ``depth_k.npy`` / ``depth_k.png``, all checked."""
    if not isinstance(view, dict):
        raise EpisodeError(mpath, f"views[{k}]", f"must be an object, got {view!r}")
    intrinsics = intrinsics_from_doc(
        view.get("intrinsics"), mpath, f"views[{k}].intrinsics", "fx, fy, cx, cy, width, height"
    )
    T = view.get("T_world_cam")
    check_pose(T, mpath, f"views[{k}].T_world_cam")
    _check_base_pose(view.get("base_pose"), mpath, f"views[{k}].base_pose")
    rgb_path = root / f"rgb_{k}.png"
    if not rgb_path.is_file():
        raise EpisodeError(rgb_path, "file", f"missing; view {k} needs {rgb_path.name} (8-bit RGB)")
    _check_inside(root, rgb_path)
    rgb = _read_png(rgb_path, "rgb")  # mode RGB checked: H x W x 3 uint8
    npy_path, png_path = root / f"depth_{k}.npy", root / f"depth_{k}.png"
    if npy_path.is_file() and png_path.is_file():
        raise EpisodeError(npy_path, "file", f"both {npy_path.name} and {png_path.name} exist; keep one")
    if npy_path.is_file():
        depth_path = npy_path
        _check_inside(root, npy_path)
        depth = _read_npy(npy_path)
    elif png_path.is_file():
        depth_path = png_path
        _check_inside(root, png_path)
        raw = _read_png(png_path, "depth")
        if raw.dtype not in (np.uint16, np.int32) or raw.ndim != 2:
            raise EpisodeError(
                png_path,
                "depth",
                f"PNG is {raw.dtype} shape {raw.shape}; store 16-bit single-channel millimetres",
            )
        depth = (raw.astype(np.float32) / np.float32(1000.0)).astype(np.float32)
        valid = raw[raw > 0]
        if valid.size and float(np.median(valid)) < 50:
            raise EpisodeError(
                png_path,
                "depth",
                f"median {float(np.median(valid)):.0f} mm: looks like metres; store millimetres",
            )
    else:
        raise EpisodeError(
            npy_path, "file", f"missing; view {k} needs {npy_path.name} (metres) or {png_path.name} (mm)"
        )
    _check_depth(depth, depth_path, "depth")
    _check_same_size(rgb.shape, depth.shape, depth_path, "depth")
    _check_intrinsics(intrinsics, rgb.shape, mpath, f"views[{k}].intrinsics")
    return Observation(rgb, depth, intrinsics, np.asarray(T, dtype=np.float64), tuple(view["base_pose"]))


def _check_inside(root: Path, path: Path) -> None:
    """Refuse ``path`` when it resolves outside ``root`` (a symlink out of the episode folder)."""
    try:
        target, folder = path.resolve(), root.resolve()
    except (OSError, RuntimeError) as exc:  # a link loop
        raise EpisodeError(path, "file", f"cannot be resolved: {exc}") from None
    if not target.is_relative_to(folder):
        raise EpisodeError(
            path,
            "file",
            f"resolves to {target}, outside the episode folder {folder}; copy the file in instead",
        )


def _read_png(path: Path, name: str) -> np.ndarray:
    """Pixels of a PNG, after its signature and its header's size are checked (nothing decoded before)."""
    with path.open("rb") as handle:
        head = handle.read(24)
    problem, size = png_header_problem(head)
    if problem:  # no size: not a PNG at all; a size: a PNG too big to decode
        raise EpisodeError(path, "file" if size is None else name, problem)
    try:
        with Image.open(path, formats=["PNG"]) as image:
            if name == "rgb" and image.mode != "RGB":
                raise EpisodeError(path, name, f"PNG mode is {image.mode}; store 8-bit RGB")
            return np.array(image)
    except EpisodeError:
        raise
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        raise EpisodeError(path, "file", f"is not a readable PNG: {exc}") from None


def _read_npy(path: Path) -> np.ndarray:
    """A ``.npy`` array without pickle: header (dtype, shape) checked before the data is read."""
    with path.open("rb") as handle:
        try:
            version = np.lib.format.read_magic(handle)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(handle)
            elif version == (2, 0):
                shape, _, dtype = np.lib.format.read_array_header_2_0(handle)
            else:
                raise ValueError(f"npy format version {version} is not supported; save with numpy.save")
        except (ValueError, OSError, SyntaxError) as exc:
            raise EpisodeError(path, "file", f"is not a readable .npy array: {exc}") from None
        if dtype.hasobject:
            raise EpisodeError(
                path, "file", f"holds Python objects (dtype {dtype}), which need pickle; store float32 metres"
            )
        if len(shape) >= 2:
            check_image_size(shape, path, "depth")
        if int(np.prod(shape, dtype=np.int64)) > MAX_IMAGE_PIXELS:
            raise EpisodeError(path, "depth", f"shape {shape} holds more than {MAX_IMAGE_PIXELS:,} values")
        handle.seek(0)
        try:
            return np.load(handle, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise EpisodeError(path, "file", f"is not a readable .npy array: {exc}") from None
