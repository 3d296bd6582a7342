"""Supervision records (``data_gen`` → ``finetune``): the contract both sides import.

One record per (episode, stage): the images exactly as the pipeline sends them (IDs drawn, red dot
drawn), the exact engine prompt, the answer text in the target grammar, the structured label as
JSON, and provenance (scene seed and index, generator and prompt versions). Stored with
``datasets`` (Parquet shards, images as a sequence of the ``Image`` feature).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

RECORD_STAGES = ("view_selection", "affordance", "base_pose")
SPLITS = ("train", "val", "test")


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


def row_images(row: dict[str, Any]) -> tuple[np.ndarray, ...]:
    """Images of a loaded row as uint8 RGB arrays (``datasets`` hands back PIL images)."""
    return tuple(np.asarray(image.convert("RGB"), dtype=np.uint8) for image in row["images"])


def split_of_scene(scene_index: int, fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)) -> str:
    """Deterministic split by scene index (all of a scene's records share one split)."""
    import hashlib

    digest = int(hashlib.sha256(f"scene-{scene_index}".encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    train, val, _ = fractions
    return "train" if digest < train else ("val" if digest < train + val else "test")
