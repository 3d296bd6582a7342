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
Readers (``load_records``, ``finetune.data.load_split``) only read shards whose manifest exists.

A manifest (``MANIFEST_VERSION`` 2) records each file's ``path`` (relative to ``OUT``), ``rows``
and ``sha256``, and the shard's ``record_schema`` (``records.record_schema``). Before a file is
read, :func:`verify_shard_file` checks that its path resolves inside ``OUT``, its bytes hash to
the manifest's sha256, the schema recorded is this version's, and the file itself holds that
many rows of that schema with record rows (``records.check_record_file``); any failure is a
``DataError`` naming the file. Version-1 manifests (no ``manifest_version``: written before the
schema was recorded, but with path, rows and sha256) are read with the same checks except the
recorded schema: the file's own schema is still checked against ``record_features``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from unilm_nav.engine.input_limits import JsonLimitError, read_bounded_json

from .records import SPLITS, DataError, check_record_file, record_features, record_schema, split_of_scene

CONFIG_FILE, DATASET_FILE = "config.json", "dataset.json"
MANIFEST_VERSION = 2
# A shard manifest lists at most three files and counts of rejected episodes: a few kB.
MAX_MANIFEST_BYTES = 1 << 20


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
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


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
        "manifest_version": MANIFEST_VERSION,
        "record_schema": record_schema(),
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


@dataclass(frozen=True)
class ShardFile:
    """One Parquet file a manifest lists, with what the manifest says of it (``schema`` ``None``: version 1)."""

    path: Path
    manifest: Path
    rows: int
    sha256: str
    schema: dict | None


def _manifest_entry(out: Path, manifest: Path, split: str) -> ShardFile | None:
    """The ``split`` file of one manifest, its fields and path checked (not the file's bytes)."""
    try:
        doc = read_bounded_json(manifest, max_bytes=MAX_MANIFEST_BYTES)
    except JsonLimitError as exc:
        raise DataError(f"{manifest}: file: {exc}") from None
    version = doc.get("manifest_version", 1) if isinstance(doc, dict) else None
    if version not in (1, MANIFEST_VERSION):
        raise DataError(
            f"{manifest}: manifest_version: {version!r} is not readable here (1 or {MANIFEST_VERSION}); "
            "a newer unilm-nav wrote it"
        )
    files = doc.get("files")
    if not isinstance(files, dict):
        raise DataError(f"{manifest}: files: must be an object of split -> file entry, got {str(files)[:80]}")
    entry = files.get(split)
    if not entry:
        return None
    where = f"{manifest}: files.{split}"
    if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
        raise DataError(
            f"{where}.path: must be a file path relative to the dataset folder, got {str(entry)[:80]}"
        )
    folder, path = out.resolve(), out / entry["path"]
    try:
        target = path.resolve()
    except (ValueError, OSError, RuntimeError) as exc:  # a NUL byte, a link loop
        raise DataError(f"{where}.path: {entry['path']!r} is not a usable file path: {exc}") from None
    if not target.is_relative_to(folder):
        raise DataError(
            f"{where}.path: {entry['path']!r} resolves to {target}, outside the dataset "
            f"folder {folder}; a manifest may only list files inside it"
        )
    if not path.is_file():
        raise DataError(f"{out}: a shard manifest lists {path}, which does not exist (manifest {manifest})")
    rows, sha256 = entry.get("rows"), entry.get("sha256")
    if isinstance(rows, bool) or not isinstance(rows, int) or rows < 0:
        raise DataError(f"{where}.rows: must be the file's row count, got {rows!r}")
    if not isinstance(sha256, str) or len(sha256) != 64:
        raise DataError(f"{where}.sha256: must be the file's 64-digit hex sha256, got {str(sha256)[:80]!r}")
    schema = doc.get("record_schema") if version == MANIFEST_VERSION else None
    if version == MANIFEST_VERSION and not isinstance(schema, dict):
        raise DataError(
            f"{manifest}: record_schema: must be an object of column -> type, got {str(schema)[:80]}"
        )
    return ShardFile(path, manifest, rows, sha256, schema)


def shard_files(directory: str | Path, split: str) -> list[ShardFile]:
    """The ``split`` files of complete shards (manifest present), sorted by scene range, paths checked.

    Raises ``DataError`` naming the manifest for an unreadable manifest, a path outside the folder or
    a listed file that does not exist; the bytes are checked by :func:`verify_shard_file`.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    out = Path(directory)
    files = []
    for manifest in sorted((out / "manifests").glob("shard-*.json")):
        shard = _manifest_entry(out, manifest, split)
        if shard is not None:
            files.append(shard)
    return files


def record_files(directory: str | Path, split: str) -> list[str]:
    """Parquet files of ``split`` in complete shards, each verified (:func:`verify_shard_file`) first."""
    shards = shard_files(directory, split)
    for shard in shards:
        verify_shard_file(shard)
    return [str(shard.path) for shard in shards]


def verify_shard_file(shard: ShardFile) -> None:
    """Refuse a shard file that does not match its manifest: sha256, schema, rows (module docstring)."""
    digest = _sha256(shard.path)
    if digest != shard.sha256:
        raise DataError(
            f"{shard.path}: sha256: is {digest}, but its manifest {shard.manifest.name} records "
            f"{shard.sha256}: the file was changed or replaced after the shard was written"
        )
    if shard.schema is not None and shard.schema != record_schema():
        changed = sorted(
            k
            for k in set(shard.schema) | set(record_schema())
            if shard.schema.get(k) != record_schema().get(k)
        )
        raise DataError(
            f"{shard.manifest}: record_schema: differs from this version's in {changed}; "
            "regenerate the dataset with this version of unilm-nav gen"
        )
    check_record_file(shard.path, rows=shard.rows)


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
