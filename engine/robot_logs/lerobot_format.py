"""A LeRobot dataset folder: ``meta/info.json`` checked, its features, paths inside it, Parquet read from it.

The layouts ``LeRobotDataset`` writes (``codebase_version`` in ``meta/info.json``):

- v2.0 / v2.1: episodes in ``meta/episodes.jsonl`` (``episode_index``, ``tasks``, ``length`` a line); one Parquet
  file of rows per episode (``data_path``: ``data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet``);
  one video per episode and key from t = 0 (``video_path``).
- v3.0: episodes in ``meta/episodes/chunk-CCC/file-FFF.parquet``, a row each, naming its data file
  (``data/chunk_index``, ``data/file_index``) and per video key its video file and ``from_timestamp``; many episodes
  a data file (``data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet``), told apart by ``episode_index``;
  episodes back to back in a video file, frame t of an episode at ``from_timestamp + t``.

``episode_chunk`` is ``episode_index // chunks_size``. Paths are formatted from info.json's templates with only
those fields, then resolved and required to lie inside the dataset folder: a template with ``..``, an absolute
path or a symbolic link that leads out is refused, so nothing outside the folder is read. Parquet is read with
pyarrow, only the columns and rows asked for (``read_parquet``); ``lerobot_index`` finds an episode's files.
"""

from __future__ import annotations

import math
import string
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from ..input_limits import JsonLimitError, read_bounded_json
from .lerobot_errors import DatasetFileError, DatasetFormatError

SUPPORTED_VERSIONS = ("v2.0", "v2.1", "v3.0")
INFO_PATH = "meta/info.json"
MAX_INFO_JSON_BYTES = 4 << 20  # a robot with hundreds of named joints stays far below
NUMERIC_DTYPES = frozenset(
    "bool int8 int16 int32 int64 uint8 uint16 uint32 uint64 float16 float32 float64".split()
)
VISUAL_DTYPES = ("image", "video")
FRAME_COLUMNS = ("episode_index", "frame_index", "timestamp", "index")  # every LeRobot dataset has these
_TEMPLATE_FIELDS = {
    ("data_path", "v2"): {"episode_chunk", "episode_index"},
    ("data_path", "v3"): {"chunk_index", "file_index"},
    ("video_path", "v2"): {"episode_chunk", "episode_index", "video_key"},
    ("video_path", "v3"): {"video_key", "chunk_index", "file_index"},
}
_CHANNEL_NAMES = ("channel", "channels", "c", "rgb")


@dataclass(frozen=True)
class Feature:
    """One entry of info.json's ``features``: ``dtype`` (``image``, ``video``, ``string`` or a numpy dtype name),
    ``shape``, the optional ``names`` and, for a video, ``info`` (``video.codec``, ``video.height``, ...)."""

    name: str
    dtype: str
    shape: tuple[int, ...]
    names: Any = None
    info: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def describe(self) -> str:
        return f"{self.dtype} {list(self.shape)}"

    def image_hw(self) -> tuple[int, int] | None:
        """``(height, width)`` of an image or video feature: its video info, else its shape read through its names."""
        if "video.height" in self.info and "video.width" in self.info:
            return int(self.info["video.height"]), int(self.info["video.width"])
        if len(self.shape) == 2:
            return self.shape[0], self.shape[1]
        if len(self.shape) != 3:
            return None
        names = [str(n).lower() for n in self.names] if isinstance(self.names, (list, tuple)) else []
        channel_first = (names[0] in _CHANNEL_NAMES) if len(names) == 3 else (self.shape[0] in (1, 3, 4))
        return self.shape[1:] if channel_first else self.shape[:2]


@dataclass(frozen=True)
class DatasetInfo:
    """``meta/info.json`` of the dataset at ``root`` (resolved), checked."""

    root: Path
    version: str
    fps: float
    robot_type: str | None
    total_episodes: int
    total_frames: int
    chunks_size: int
    data_path: str
    video_path: str | None
    features: dict[str, Feature]

    @property
    def layout(self) -> str:
        return "v3" if self.version.startswith("v3") else "v2"

    def relative(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()


def inside(root: Path, relative: str, where: str) -> Path:
    """``root / relative`` resolved, refused unless it stays inside ``root`` (no ``..``, absolute path or link out)."""
    rel = PurePosixPath(str(relative))
    if rel.is_absolute() or ".." in rel.parts:
        raise DatasetFileError(
            root, where, f"{str(relative)!r} must be a relative path inside the dataset folder"
        )
    resolved = root.joinpath(*rel.parts).resolve()
    if not resolved.is_relative_to(root):
        hint = (
            " (a Hugging Face cache snapshot links its files into ../../blobs: download with --local-dir instead)"
            if "blobs" in resolved.parts
            else ""
        )
        raise DatasetFileError(
            root,
            rel.as_posix(),
            f"resolves to {resolved}, outside the dataset folder (a symbolic link out?); nothing outside "
            f"the folder is read{hint}",
        )
    return resolved


def _check_feature(root: Path, name: str, doc: Any) -> Feature:
    where = f"meta/info.json: features.{name}"
    if not isinstance(doc, dict) or not isinstance(doc.get("dtype"), str):
        raise DatasetFormatError(root, where, f"must be an object with a 'dtype' string, got {str(doc)[:80]}")
    dtype, shape = doc["dtype"], doc.get("shape")
    if dtype not in NUMERIC_DTYPES and dtype not in (*VISUAL_DTYPES, "string"):
        raise DatasetFormatError(
            root, where, f"dtype {dtype!r} is not a LeRobot dtype (image, video, string, numbers)"
        )
    if (
        not isinstance(shape, list)
        or not shape
        or not all(isinstance(n, int) and not isinstance(n, bool) and 0 < n <= 1 << 24 for n in shape)
    ):
        raise DatasetFormatError(root, where, f"shape must be a list of positive sizes, got {shape!r}")
    info = doc.get("info") or doc.get("video_info") or {}
    return Feature(name, dtype, tuple(shape), doc.get("names"), info if isinstance(info, dict) else {})


def _check_template(root: Path, doc: dict, key: str, layout: str) -> str | None:
    template = doc.get(key)
    if template is None and key == "video_path":
        return None
    allowed = _TEMPLATE_FIELDS[(key, layout)]
    try:
        fields = (
            {f for _, f, _, _ in string.Formatter().parse(template) if f is not None}
            if isinstance(template, str)
            else None
        )
    except ValueError:
        fields = None
    if fields is None or not fields <= allowed:
        raise DatasetFormatError(
            root,
            f"meta/info.json: {key}",
            f"{template!r} must be a path template using only {sorted(allowed)}",
        )
    return template


def open_dataset(path: str | Path) -> DatasetInfo:
    """The checked ``meta/info.json`` of the dataset folder ``path``; every problem a :class:`LeRobotError`."""
    given = Path(path)
    if not given.is_dir():
        problem = "is a file" if given.exists() else "does not exist"
        raise DatasetFileError(
            given, "folder", f"{problem}; give a LeRobot dataset folder (the one holding meta/info.json)"
        )
    root = given.resolve()
    info_file = inside(root, INFO_PATH, INFO_PATH)
    if not info_file.is_file():
        below = sorted(p.parent.parent.name for p in root.glob("*/meta/info.json"))[:3]
        hint = f"; the datasets below it: {', '.join(below)}" if below else ""
        raise DatasetFormatError(root, INFO_PATH, f"is missing: not a LeRobot dataset folder{hint}")
    try:
        doc = read_bounded_json(info_file, max_bytes=MAX_INFO_JSON_BYTES)
    except JsonLimitError as exc:
        raise DatasetFormatError(root, INFO_PATH, str(exc)) from None
    if not isinstance(doc, dict):
        raise DatasetFormatError(root, INFO_PATH, f"must be a JSON object, got {type(doc).__name__}")
    version = doc.get("codebase_version")
    if version not in SUPPORTED_VERSIONS:
        hint = (
            " (LeRobot's v1 datasets: convert them to v2.1 with LeRobot first)"
            if str(version).startswith("v1")
            else ""
        )
        raise DatasetFormatError(
            root,
            f"{INFO_PATH}: codebase_version",
            f"{version!r} is not a layout this reader knows ({', '.join(SUPPORTED_VERSIONS)}){hint}",
        )
    layout = "v3" if version.startswith("v3") else "v2"
    fps = doc.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps < 10_000:
        raise DatasetFormatError(root, f"{INFO_PATH}: fps", f"must be a positive frame rate, got {fps!r}")
    features = doc.get("features")
    if not isinstance(features, dict) or not features:
        raise DatasetFormatError(root, f"{INFO_PATH}: features", "must be a non-empty object of features")
    checked = {name: _check_feature(root, name, ft) for name, ft in features.items()}
    missing = [name for name in FRAME_COLUMNS if name not in checked]
    if missing:
        raise DatasetFormatError(root, f"{INFO_PATH}: features", f"lacks LeRobot's frame features {missing}")
    video_path = _check_template(root, doc, "video_path", layout)
    videos = [name for name, ft in checked.items() if ft.dtype == "video"]
    if videos and video_path is None:
        raise DatasetFormatError(
            root, f"{INFO_PATH}: video_path", f"is missing, but {videos[0]} is a video feature"
        )
    counts = {
        key: doc.get(key, default)
        for key, default in (("total_episodes", 0), ("total_frames", 0), ("chunks_size", 1000))
    }
    for key, value in counts.items():
        if (
            isinstance(value, bool)
            or not isinstance(value, int)
            or value < (1 if key == "chunks_size" else 0)
        ):
            raise DatasetFormatError(root, f"{INFO_PATH}: {key}", f"must be a whole number, got {value!r}")
    robot_type = doc.get("robot_type")
    return DatasetInfo(
        root,
        version,
        float(fps),
        robot_type if isinstance(robot_type, str) else None,
        counts["total_episodes"],
        counts["total_frames"],
        counts["chunks_size"],
        _check_template(root, doc, "data_path", layout),
        video_path,
        checked,
    )


def format_path(info: DatasetInfo, template_key: str, **values: Any) -> Path:
    """The file ``info.data_path`` / ``info.video_path`` names for ``values``, resolved inside the folder."""
    relative = getattr(info, template_key).format(**values)
    return inside(info.root, relative, f"{INFO_PATH}: {template_key} -> {relative}")


def read_parquet(info: DatasetInfo, path: Path, columns: list[str], filters=None):
    """The ``columns`` of the Parquet file ``path`` (a pyarrow ``Table``), rows matching ``filters`` only."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rel = info.relative(path)
    if not path.is_file():
        raise DatasetFileError(
            info.root, rel, "is missing (meta/info.json and the episodes metadata name it)"
        )
    try:
        names = pq.read_schema(path).names
        absent = [c for c in columns if c not in names]
        if absent:
            raise DatasetFormatError(
                info.root,
                rel,
                f"has no column {absent[0]!r}, which the dataset's metadata lists; it has {names[:12]}",
            )
        return pq.read_table(path, columns=columns, filters=filters)
    except (pa.ArrowException, OSError) as exc:
        first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise DatasetFileError(info.root, rel, f"is not a readable Parquet file: {first}") from None
