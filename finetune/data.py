"""Read supervision records (``data_gen`` Parquet shards) for one split, and describe what was read.

``split_files`` is the one place that knows how a dataset directory is laid out: a ``data_gen``
dataset (``DIR/manifests/shard-*.json``, each written after its shard, so only complete shards are
read; ``data_gen.shards.record_files``), else every ``DIR/**/{split}*.parquet`` or
``DIR/**/{split}/*.parquet`` (hand-made or synthetic record sets). ``load_split`` returns a ``datasets.Dataset`` of record rows
(``data_gen.records.record_features``); ``data_manifest`` is saved beside every adapter so a tuned
model says exactly which files, stages and versions it was trained on.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path
from typing import Any

from unilm_nav.errors import UserError

DATA_GEN_MANIFESTS = "manifests"
DATA_GEN_SUMMARY = "dataset.json"


class DataError(UserError, ValueError):
    """A dataset directory is missing, empty for a split, or holds rows that are not records."""


def _summary(root: Path) -> dict | None:
    path = root / DATA_GEN_SUMMARY
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DataError(f"{path} is not valid JSON: {error}") from None


def split_files(data_dir: str | Path, split: str) -> list[Path]:
    """The Parquet shards of ``split`` under ``data_dir``, sorted (see the module docstring)."""
    root = Path(data_dir).expanduser()
    if not root.is_dir():
        raise DataError(f"dataset directory {root} does not exist")
    if (root / DATA_GEN_MANIFESTS).is_dir():
        from unilm_nav.data_gen.shards import record_files

        try:
            files = [Path(f) for f in record_files(root, split)]
        except (ValueError, KeyError, json.JSONDecodeError) as error:
            raise DataError(f"{root / DATA_GEN_MANIFESTS}: cannot list split {split!r}: {error}") from None
    else:
        files = sorted(set(root.glob(f"**/{split}*.parquet")) | set(root.glob(f"**/{split}/*.parquet")))
    missing = [f for f in files if not f.exists()]
    if missing:
        raise DataError(f"{root}: a shard manifest lists {missing[0]}, which does not exist")
    return sorted(files)


def load_split(data_dir: str | Path, split: str, max_records: int | None = None, required: bool = True):
    """The records of ``split`` as a ``datasets.Dataset``; ``None`` when absent and not ``required``."""
    import datasets
    from unilm_nav.data_gen.records import RECORD_STAGES, record_features

    files = split_files(data_dir, split)
    if not files:
        if not required:
            return None
        raise DataError(f"{data_dir}: no Parquet shards for split {split!r} (looked for {split}*.parquet)")
    dataset = datasets.Dataset.from_parquet([str(f) for f in files], features=record_features())
    missing = sorted(set(record_features()) - set(dataset.column_names))
    if missing:
        raise DataError(f"{files[0]}: rows lack record column(s) {missing}; is this a data_gen record shard?")
    bad = sorted(set(dataset.unique("stage")) - set(RECORD_STAGES))
    if bad:
        raise DataError(f"{data_dir} split {split!r}: unknown stage(s) {bad}; expected {RECORD_STAGES}")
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
            "files": [{"path": str(f.relative_to(root)), "bytes": f.stat().st_size, "sha256": _sha256(f)}
                      for f in files],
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
