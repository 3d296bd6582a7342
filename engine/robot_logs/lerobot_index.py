"""Where an episode of a LeRobot dataset is: its frame count and tasks, its data file, its video files.

v2.0 / v2.1 list episodes in ``meta/episodes.jsonl`` and name files by episode (``episode_chunk`` is
``episode_index // chunks_size``); v3.0 lists them in ``meta/episodes/chunk-*/file-*.parquet``, whose rows name
each episode's data file and, per video key, its video file and ``from_timestamp`` (``lerobot_format``'s
docstring has the layouts). Only the episodes metadata is read here, never a data or video file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .lerobot_errors import DatasetFormatError
from .lerobot_format import DatasetInfo, format_path, inside, read_parquet

V2_EPISODES_PATH = "meta/episodes.jsonl"
V3_EPISODES_DIR = "meta/episodes"
MAX_EPISODES_JSONL_BYTES = 64 << 20  # ~100 bytes an episode: hundreds of thousands of episodes


@dataclass(frozen=True)
class EpisodeEntry:
    """One episode: its index, frame count, LeRobot tasks and (from :func:`locate_episode`) its files."""

    index: int
    length: int
    tasks: tuple[str, ...]
    data_file: Path | None = None
    videos: dict[str, tuple[Path, float]] = field(default_factory=dict)  # key -> (file, from_timestamp s)


def _v2_entries(info: DatasetInfo) -> list[EpisodeEntry]:
    import json

    path = inside(info.root, V2_EPISODES_PATH, V2_EPISODES_PATH)
    if not path.is_file():
        raise DatasetFormatError(
            info.root, V2_EPISODES_PATH, f"is missing (a {info.version} dataset lists its episodes there)"
        )
    if path.stat().st_size > MAX_EPISODES_JSONL_BYTES:
        raise DatasetFormatError(
            info.root, V2_EPISODES_PATH, f"is over the limit of {MAX_EPISODES_JSONL_BYTES:,} bytes"
        )
    entries = []
    for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
            entry = EpisodeEntry(
                int(doc["episode_index"]), int(doc["length"]), tuple(map(str, doc.get("tasks", ())))
            )
        except (ValueError, KeyError, TypeError) as exc:
            raise DatasetFormatError(
                info.root,
                f"{V2_EPISODES_PATH}: line {number}",
                f"is not an episode record ({type(exc).__name__}: {exc})",
            ) from None
        entries.append(entry)
    return entries


def _v3_episode_files(info: DatasetInfo) -> list[Path]:
    folder = inside(info.root, V3_EPISODES_DIR, V3_EPISODES_DIR)
    files = sorted(folder.glob("chunk-*/file-*.parquet")) if folder.is_dir() else []
    if not files:
        raise DatasetFormatError(
            info.root,
            V3_EPISODES_DIR,
            "holds no chunk-*/file-*.parquet (a v3.0 dataset lists its episodes there)",
        )
    return [inside(info.root, f"{V3_EPISODES_DIR}/{p.parent.name}/{p.name}", V3_EPISODES_DIR) for p in files]


def list_episodes(info: DatasetInfo) -> list[EpisodeEntry]:
    """Every episode's index, frame count and tasks, from the episodes metadata (no data file is read)."""
    if info.layout == "v2":
        return _v2_entries(info)
    entries = []
    for path in _v3_episode_files(info):
        table = read_parquet(info, path, ["episode_index", "length", "tasks"])
        for row in table.to_pylist():
            entries.append(
                EpisodeEntry(int(row["episode_index"]), int(row["length"]), tuple(row["tasks"] or ()))
            )
    return entries


def _missing_episode(info: DatasetInfo, index: int, entries) -> DatasetFormatError:
    indices = sorted(e.index if isinstance(e, EpisodeEntry) else e for e in entries)
    have = f"episodes {indices[0]}..{indices[-1]} ({len(indices)})" if indices else "no episodes"
    return DatasetFormatError(
        info.root, "--episode", f"{index} is not an episode of this dataset; it has {have}"
    )


def locate_episode(info: DatasetInfo, index: int) -> EpisodeEntry:
    """Episode ``index`` with its data file and, per video feature, its video file and start time in it."""
    video_keys = [name for name, ft in info.features.items() if ft.dtype == "video"]
    if info.layout == "v2":
        entries = {e.index: e for e in _v2_entries(info)}
        if index not in entries:
            raise _missing_episode(info, index, entries)
        chunk = index // info.chunks_size
        data = format_path(info, "data_path", episode_chunk=chunk, episode_index=index)
        videos = {
            key: (
                format_path(info, "video_path", episode_chunk=chunk, video_key=key, episode_index=index),
                0.0,
            )
            for key in video_keys
        }
        entry = entries[index]
        return EpisodeEntry(entry.index, entry.length, entry.tasks, data, videos)
    columns = ["episode_index", "length", "tasks", "data/chunk_index", "data/file_index"]
    for key in video_keys:
        columns += [f"videos/{key}/chunk_index", f"videos/{key}/file_index", f"videos/{key}/from_timestamp"]
    seen: list[int] = []
    for path in _v3_episode_files(info):
        rows = read_parquet(info, path, columns, filters=[("episode_index", "==", index)]).to_pylist()
        if not rows:
            seen += read_parquet(info, path, ["episode_index"]).column(0).to_pylist()
            continue
        row = rows[0]
        data = format_path(
            info, "data_path", chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        videos = {}
        for key in video_keys:
            chunk, file, start = (
                row[f"videos/{key}/{c}"] for c in ("chunk_index", "file_index", "from_timestamp")
            )
            if None in (chunk, file, start):
                raise DatasetFormatError(
                    info.root, info.relative(path), f"episode {index} has no video file for {key}"
                )
            videos[key] = (
                format_path(info, "video_path", video_key=key, chunk_index=chunk, file_index=file),
                float(start),
            )
        return EpisodeEntry(index, int(row["length"]), tuple(row["tasks"] or ()), data, videos)
    raise _missing_episode(info, index, seen)
