"""The dataset on disk: shards of consecutive scenes, written atomically, manifest last.

Layout of ``OUT``::

    config.json                        the resolved DatasetConfig (+ versions), written first
    data/{split}/shard-AAAAAA-BBBBBB.parquet   records of scenes [A, B) in that split
    manifests/shard-AAAAAA-BBBBBB.json written after the shard's Parquet files: it exists => complete
    dataset.json                       totals over the complete shards (rewritten by every job)

Shard ``k`` holds scenes ``[k * shard_size, min((k + 1) * shard_size, scenes))``; every scene's
records go to the split ``records.split_of_scene(index)`` says, so no scene is in two splits. Each
file is written to a temporary name in the same folder and renamed into place, so a killed job
leaves either nothing or a whole file, never a torn one; a shard without its manifest is redone
from scratch on the next run (same seed, same bytes), so a resumed run has no gaps or duplicates.
Readers (``load_records``) only read shards whose manifest exists.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from .records import SPLITS, record_features, split_of_scene

CONFIG_FILE, DATASET_FILE = "config.json", "dataset.json"


@dataclass(frozen=True)
class Shard:
    number: int
    start: int
    stop: int

    @property
    def name(self) -> str:
        return f"shard-{self.start:06d}-{self.stop:06d}"

    def parquet(self, out: Path, split: str) -> Path:
        return Path(out) / "data" / split / f"{self.name}.parquet"

    def manifest(self, out: Path) -> Path:
        return Path(out) / "manifests" / f"{self.name}.json"


def plan_shards(scenes: int, shard_size: int) -> list[Shard]:
    """All shards of a dataset of ``scenes`` scenes."""
    return [
        Shard(k, start, min(start + shard_size, scenes))
        for k, start in enumerate(range(0, scenes, shard_size))
    ]


def shards_of_job(shards: list[Shard], i: int, n: int) -> list[Shard]:
    """The shards job ``i`` of ``n`` writes: those numbered ``i`` modulo ``n``."""
    return [s for s in shards if s.number % n == i]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def atomic_write_json(path: Path, value) -> None:
    atomic_write_bytes(path, (json.dumps(value, indent=2, sort_keys=True) + "\n").encode())


def is_complete(out: Path, shard: Shard) -> bool:
    path = shard.manifest(out)
    if not path.is_file():
        return False
    try:
        json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return False
    return True


def clear_partial(out: Path, shard: Shard) -> None:
    """Remove what an interrupted attempt at ``shard`` left: its Parquet files and any temporary file
    (of a Parquet file or of its manifest)."""
    folders = [Path(out) / "data" / split for split in SPLITS] + [Path(out) / "manifests"]
    for folder in folders:
        if folder.is_dir():
            for path in folder.iterdir():
                if path.name.startswith(f".{shard.name}") or (
                    folder.name != "manifests" and path.name.startswith(shard.name)
                ):
                    path.unlink()


@contextlib.contextmanager
def _quiet_datasets():
    """No per-file "Creating parquet" bars under the job's own progress bar."""
    from datasets.utils import logging as ds_logging

    enabled = ds_logging.is_progress_bar_enabled()
    ds_logging.disable_progress_bar()
    try:
        yield
    finally:
        if enabled:
            ds_logging.enable_progress_bar()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_shard(out: Path, shard: Shard, results, provenance: dict) -> dict:
    """Write the Parquet files of ``shard`` from its ``SceneResult``s (scene order), then its manifest;
    returns the manifest."""
    from datasets import Dataset

    by_split: dict[str, list[dict]] = {split: [] for split in SPLITS}
    rejected: dict[str, int] = {}
    episodes = 0
    for result in sorted(results, key=lambda r: r.index):
        by_split[split_of_scene(result.index)].extend(result.rows)
        episodes += result.episodes
        for task, reason in result.rejected:
            rejected[f"{task}:{reason}"] = rejected.get(f"{task}:{reason}", 0) + 1
    files = {}
    for split, rows in by_split.items():
        if not rows:
            continue
        path = shard.parquet(out, split)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        with _quiet_datasets():
            Dataset.from_list(rows, features=record_features()).to_parquet(str(tmp))
        os.replace(tmp, path)
        files[split] = {"path": str(path.relative_to(out)), "rows": len(rows), "sha256": _sha256(path)}
    manifest = {
        **provenance,
        "shard": shard.number,
        "scenes": [shard.start, shard.stop],
        "episodes": episodes,
        "records": sum(f["rows"] for f in files.values()),
        "rejected": dict(sorted(rejected.items())),
        "files": files,
    }
    atomic_write_json(shard.manifest(out), manifest)
    return manifest


def dataset_summary(out: Path, shards: list[Shard], provenance: dict) -> dict:
    """Totals over the complete shards, and whether every shard of the dataset is complete."""
    done = [json.loads(s.manifest(out).read_text()) for s in shards if is_complete(out, s)]
    splits = {split: sum(m["files"].get(split, {}).get("rows", 0) for m in done) for split in SPLITS}
    rejected: dict[str, int] = {}
    for m in done:
        for key, count in m["rejected"].items():
            rejected[key] = rejected.get(key, 0) + count
    return {
        **provenance,
        "complete": len(done) == len(shards),
        "shards_complete": len(done),
        "shards_total": len(shards),
        "episodes": sum(m["episodes"] for m in done),
        "records": sum(m["records"] for m in done),
        "records_per_split": splits,
        "rejected": dict(sorted(rejected.items())),
        "shards": [
            {"name": Shard(m["shard"], *m["scenes"]).name, "scenes": m["scenes"], "records": m["records"]}
            for m in done
        ],
    }


def record_files(directory: str | Path, split: str) -> list[str]:
    """Parquet files of ``split`` in complete shards (manifest present), sorted by scene range."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    out = Path(directory)
    files = []
    for manifest in sorted((out / "manifests").glob("shard-*.json")):
        entry = json.loads(manifest.read_text())["files"].get(split)
        if entry:
            files.append(str(out / entry["path"]))
    return files


def load_records(directory: str | Path, split: str = "train", cache_dir: str | None = None):
    """The ``split`` records of a dataset folder (or several: pass a list) as a ``datasets.Dataset``,
    through ``datasets.load_dataset("parquet", ...)``; empty (with the record features) if none."""
    from datasets import Dataset, load_dataset

    folders = directory if isinstance(directory, (list, tuple)) else [directory]
    files = [f for folder in folders for f in record_files(folder, split)]
    if not files:
        features = record_features()
        return Dataset.from_dict({name: [] for name in features}, features=features)
    return load_dataset(
        "parquet", data_files={split: files}, split=split, features=record_features(), cache_dir=cache_dir
    )
