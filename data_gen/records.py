"""Supervision records (``data_gen`` → ``finetune``): the contract both sides import.

One record per (episode, stage): the images exactly as the pipeline sends them (IDs drawn, red dot
drawn), the exact engine prompt, the answer text in the target grammar, the structured label as
JSON, and provenance (scene seed and index, generator and prompt versions). Stored with
``datasets`` (Parquet shards, images as a sequence of the ``Image`` feature).

:func:`check_record_file` is what every reader asks of a Parquet file before ``datasets`` sees it:
the record schema (column names and Arrow types), and rows that are records (a known stage, at
least one image held as bytes, a non-blank answer); a refusal is a :class:`DataError` naming the file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from unilm_nav.errors import UserError

RECORD_STAGES = ("view_selection", "affordance", "base_pose")
SPLITS = ("train", "val", "test")


class DataError(UserError, ValueError):
    """A dataset folder, shard manifest or record file is missing, tampered with or holds rows that are not records."""


@dataclass(frozen=True)
class SupervisionRecord:
    """One training example. ``images`` are H x W x 3 uint8 RGB in prompt order."""

    stage: str
    images: tuple[np.ndarray, ...]
    prompt: str
    answer: str
    answer_format: str
    label: dict[str, Any]
    episode_id: str
    robot: str
    task_kind: str
    scene_family: str
    scene_seed: int
    scene_index: int
    generator_version: str
    prompt_version: str
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.stage not in RECORD_STAGES:
            raise ValueError(f"SupervisionRecord.stage must be one of {RECORD_STAGES}, got {self.stage!r}")
        if not self.images:
            raise ValueError("SupervisionRecord.images must hold at least one image")
        if not self.answer.strip():
            raise ValueError(f"SupervisionRecord.answer is empty for {self.episode_id}/{self.stage}")

    def to_row(self) -> dict[str, Any]:
        """A row for ``datasets``; images as PNG bytes (lossless, and byte-identical for equal pixels)."""
        return {
            "stage": self.stage,
            "images": [{"bytes": encode_png(image), "path": None} for image in self.images],
            "prompt": self.prompt,
            "answer": self.answer,
            "answer_format": self.answer_format,
            "label": json.dumps(self.label, sort_keys=True),
            "episode_id": self.episode_id,
            "robot": self.robot,
            "task_kind": self.task_kind,
            "scene_family": self.scene_family,
            "scene_seed": int(self.scene_seed),
            "scene_index": int(self.scene_index),
            "generator_version": self.generator_version,
            "prompt_version": self.prompt_version,
            "extra": json.dumps(self.extra, sort_keys=True),
        }


def encode_png(image: np.ndarray) -> bytes:
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buffer, format="PNG", compress_level=6)
    return buffer.getvalue()


def record_features():
    """The ``datasets.Features`` of a record table."""
    from datasets import Features, Image, Sequence, Value

    return Features(
        {
            "stage": Value("string"),
            "images": Sequence(Image()),
            "prompt": Value("string"),
            "answer": Value("string"),
            "answer_format": Value("string"),
            "label": Value("string"),
            "episode_id": Value("string"),
            "robot": Value("string"),
            "task_kind": Value("string"),
            "scene_family": Value("string"),
            "scene_seed": Value("int64"),
            "scene_index": Value("int64"),
            "generator_version": Value("string"),
            "prompt_version": Value("string"),
            "extra": Value("string"),
        }
    )


def record_schema() -> dict[str, str]:
    """Column name -> Arrow type of a record table, as text (what a shard manifest records)."""
    return {f.name: str(f.type) for f in record_features().arrow_schema}


def check_record_file(path: str | Path, rows: int | None = None) -> None:
    """Refuse a Parquet file that is not a record table (module docstring); ``rows`` pins its row count.

    Reads the footer (schema, row count) and then the ``stage``, ``answer``, ``images`` and
    ``episode_id`` columns; raises :class:`DataError` naming ``path``, the field and the first bad row.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    path = Path(path)
    try:
        metadata = pq.read_metadata(path)
        schema = metadata.schema.to_arrow_schema()
    except (OSError, pa.ArrowException) as exc:
        raise DataError(
            f"{path}: file: is not a readable Parquet file (truncated or not Parquet?): {exc}"
        ) from None
    want = record_features().arrow_schema
    missing, extra = sorted(set(want.names) - set(schema.names)), sorted(set(schema.names) - set(want.names))
    if missing or extra:
        raise DataError(
            f"{path}: schema: columns {schema.names} are not a record table's "
            f"(missing {missing}, unexpected {extra}); expected {want.names}"
        )
    for column in want:
        got = schema.field(column.name).type
        if not got.equals(column.type):
            raise DataError(f"{path}: schema: column {column.name!r} is {got}, expected {column.type}")
    if rows is not None and metadata.num_rows != rows:
        raise DataError(f"{path}: rows: holds {metadata.num_rows} rows but its manifest says {rows}")
    try:
        table = pq.read_table(path, columns=["stage", "answer", "images", "episode_id"])
    except (OSError, pa.ArrowException) as exc:
        raise DataError(f"{path}: file: cannot be read: {exc}") from None

    images = table["images"].combine_chunks()
    image_bytes = pc.struct_field(pc.list_flatten(images), "bytes")
    unbacked = pc.fill_null(pc.equal(pc.binary_length(image_bytes), 0), True)
    first_unbacked = pc.index(unbacked, True).as_py()
    checks = (
        (
            "stage",
            pc.invert(pc.is_in(table["stage"], value_set=pa.array(RECORD_STAGES))),
            lambda row: f"has stage {table['stage'][row].as_py()!r}, not one of {RECORD_STAGES}",
        ),
        ("answer", pc.equal(pc.utf8_trim_whitespace(table["answer"]), ""), lambda row: "has an empty answer"),
        ("images", pc.less(pc.list_value_length(images), 1), lambda row: "has no image"),
    )
    for field_name, bad, problem in checks:
        row = pc.index(pc.fill_null(bad, True), True).as_py()
        if row >= 0:
            raise DataError(
                f"{path}: {field_name}: row {row} (episode_id {table['episode_id'][row].as_py()!r}) "
                f"{problem(row)}"
            )
    if first_unbacked >= 0:
        row = pc.list_parent_indices(images)[first_unbacked].as_py()
        raise DataError(
            f"{path}: images: row {row} (episode_id {table['episode_id'][row].as_py()!r}) has an image "
            "without bytes (a path only, or empty); records carry their images as PNG bytes"
        )


def row_images(row: dict[str, Any]) -> tuple[np.ndarray, ...]:
    """Images of a loaded row as uint8 RGB arrays (``datasets`` hands back PIL images)."""
    return tuple(np.asarray(image.convert("RGB"), dtype=np.uint8) for image in row["images"])


def split_of_scene(scene_index: int, fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)) -> str:
    """Deterministic split by scene index (all of a scene's records share one split)."""
    import hashlib

    digest = int(hashlib.sha256(f"scene-{scene_index}".encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    train, val, _ = fractions
    return "train" if digest < train else ("val" if digest < train + val else "test")
