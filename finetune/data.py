"""Read supervision records (``data_gen`` Parquet shards) for one split, and describe what was read.

``split_files`` is the one place that knows how a dataset directory is laid out: a ``data_gen``
dataset (``DIR/manifests/shard-*.json``, each written after its shard, so only complete shards are
read; ``data_gen.shards.record_files``), else every ``DIR/**/{split}*.parquet`` or
``DIR/**/{split}/*.parquet`` (hand-made or synthetic record sets). ``load_split`` returns a ``datasets.Dataset`` of record rows
(``data_gen.records.record_features``); ``data_manifest`` is saved beside every adapter so a tuned
model says exactly which files, stages and versions it was trained on.

Every file is checked before ``datasets`` reads it, and refused with a ``DataError`` naming it: it
must resolve inside the dataset directory (no symlink or manifest path out of it); a ``data_gen``
shard must match its manifest (sha256, rows, schema: ``data_gen.shards.verify_shard_file``); and
every file must be a record table with record rows (``data_gen.records.check_record_file``).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from pathlib import Path
from typing import Any

from unilm_nav.data_gen.records import DataError
from unilm_nav.engine.input_limits import JsonLimitError, read_bounded_json

__all__ = ["DataError", "data_manifest", "load_split", "split_files"]

DATA_GEN_MANIFESTS = "manifests"
DATA_GEN_SUMMARY = "dataset.json"
MAX_SUMMARY_BYTES = 16 << 20  # dataset.json lists every shard: ~150 bytes each


def _summary(root: Path) -> dict | None:
    path = root / DATA_GEN_SUMMARY
    if not path.exists():
        return None
    try:
        return read_bounded_json(path, max_bytes=MAX_SUMMARY_BYTES)
    except JsonLimitError as error:
        raise DataError(f"{path}: file: {error}") from None


def _split_shards(root: Path, split: str) -> list:
    """``data_gen.shards.ShardFile``s of ``split`` (manifest layout) or plain paths (any other layout)."""
    if not root.is_dir():
        raise DataError(f"dataset directory {root} does not exist")
    if (root / DATA_GEN_MANIFESTS).is_dir():
        from unilm_nav.data_gen.shards import shard_files

        try:
            return shard_files(root, split)
        except DataError:
            raise
        except (ValueError, KeyError, TypeError) as error:
            raise DataError(f"{root / DATA_GEN_MANIFESTS}: cannot list split {split!r}: {error}") from None
    files = sorted(set(root.glob(f"**/{split}*.parquet")) | set(root.glob(f"**/{split}/*.parquet")))
    folder = root.resolve()
    for path in files:
        try:
            target = path.resolve()
        except (OSError, RuntimeError) as exc:  # a link loop
            raise DataError(f"{path}: file: cannot be resolved: {exc}") from None
        if not target.is_relative_to(folder):
            raise DataError(
                f"{path}: file: resolves to {target}, outside the dataset directory {folder}; "
                "copy the shard in instead of linking it"
            )
    return files


def split_files(data_dir: str | Path, split: str) -> list[Path]:
    """The Parquet shards of ``split`` under ``data_dir``, sorted, paths checked (module docstring)."""
    shards = _split_shards(Path(data_dir).expanduser(), split)
    return sorted(getattr(shard, "path", shard) for shard in shards)


def _verify(shard) -> None:
    """The checks a file passes before it is read: against its manifest if it has one, then as records."""
    from unilm_nav.data_gen.records import check_record_file
    from unilm_nav.data_gen.shards import ShardFile, verify_shard_file

    if isinstance(shard, ShardFile):
        verify_shard_file(shard)
    else:
        check_record_file(shard)


def load_split(data_dir: str | Path, split: str, max_records: int | None = None, required: bool = True):
    """The records of ``split`` as a ``datasets.Dataset``; ``None`` when absent and not ``required``."""
    import datasets
    from unilm_nav.data_gen.records import record_features

    shards = _split_shards(Path(data_dir).expanduser(), split)
    if not shards:
        if not required:
            return None
        raise DataError(f"{data_dir}: no Parquet shards for split {split!r} (looked for {split}*.parquet)")
    for shard in shards:
        _verify(shard)
    files = sorted(getattr(shard, "path", shard) for shard in shards)
    dataset = datasets.Dataset.from_parquet([str(f) for f in files], features=record_features())
    if max_records is not None and len(dataset) > max_records:
        dataset = dataset.select(range(max_records))
    return dataset


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def data_manifest(data_dir: str | Path, splits: dict[str, Any]) -> dict[str, Any]:
    """Files (size, sha256), row counts per stage, and generator/prompt versions for each split read."""
    root = Path(data_dir).expanduser()
    out: dict[str, Any] = {"data_dir": str(root.resolve()), "splits": {}}
    for split, dataset in splits.items():
        if dataset is None:
            continue
        files = split_files(root, split)
        out["splits"][split] = {
            "files": [
                {"path": str(f.relative_to(root)), "bytes": f.stat().st_size, "sha256": _sha256(f)}
                for f in files
            ],
            "records": len(dataset),
            "stages": dict(Counter(dataset["stage"])),
            "answer_formats": dict(Counter(dataset["answer_format"])),
            "generator_versions": sorted(set(dataset["generator_version"])),
            "prompt_versions": sorted(set(dataset["prompt_version"])),
        }
    summary = _summary(root)
    if summary is not None:
        out["data_gen_dataset"] = summary
    return out
