"""Validation: teacher-forced loss, and what the engine would actually answer on held-out records.

``answer_accuracy`` generates greedily through the engine's own backend code (``EngineView.generate``:
same prompt, resize, batching, stop tokens, decoding), parses each answer with the record's format,
and scores it against the record: an affordance hit is a predicted pixel within
``point_tolerance_px`` of the label pixel (in pixels of the stored image), a view hit the same view
ID, a base-pose hit ``(x, y)`` within ``pose_tolerance_m``. An answer that does not parse is a miss,
counted separately. The label pixel is the record's ``label["pixel"]`` when present, else the stored
answer parsed by the same format (they agree up to the format's rounding).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from .samples import label_of, record_text

PIXEL_KEYS = ("pixel", "affordance_pixel", "point", "uv")


def eval_loss(
    model, batches: Sequence[dict], accelerator, shuffle_images: bool = False, logits: str = "supervised"
) -> float | None:
    """Token-weighted mean loss over ``batches`` (this process's share), reduced over processes.

    ``logits`` is ``LoopConfig.loss_logits``: the same loss as training computes, the LM head only at
    supervised positions by default (``finetune.supervised_loss``).

    ``shuffle_images`` permutes the image patches across the batch (same shapes, scrambled content):
    a model that uses its images must do worse then; one whose loss does not change ignores them.
    """
    import torch

    from .aux_loss import without_targets
    from .supervised_loss import language_model_loss

    if not batches:
        return None
    total, tokens = torch.zeros((), device=accelerator.device), torch.zeros((), device=accelerator.device)
    was_training = model.training
    model.eval()
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for batch in batches:
            batch = without_targets(batch)
            if shuffle_images and "pixel_values" in batch:
                order = torch.randperm(batch["pixel_values"].shape[0], generator=generator)
                batch["pixel_values"] = batch["pixel_values"][order]
            batch = {k: v.to(accelerator.device) for k, v in batch.items()}
            with accelerator.autocast():
                _, loss = language_model_loss(model, batch, logits)
            n = (batch["labels"][:, 1:] != -100).sum()
            total += loss.float() * n
            tokens += n
    model.train(was_training)
    total, tokens = accelerator.reduce(total, "sum"), accelerator.reduce(tokens, "sum")
    return float(total / tokens) if tokens > 0 else None


def _label_pixel(row: dict[str, Any]) -> tuple[float, float] | None:
    label = label_of(row)
    for key in PIXEL_KEYS:
        value = label.get(key)
        if isinstance(value, (list, tuple)) and len(value) == 2:
            return float(value[0]), float(value[1])
    return None


def _score(row: dict[str, Any], generation, tolerances: tuple[float, float]) -> tuple[bool, bool]:
    """``(parsed, hit)`` for one generated answer."""
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.formats.types import ImageGeometry

    fmt = get_format(row["answer_format"])
    num_views = len(row["images"])
    geometry = None
    if generation.original_sizes:
        geometry = ImageGeometry.from_sizes(generation.original_sizes[0], generation.resized_sizes[0])
    predicted = fmt.try_parse(generation.text, geometry, num_views)
    if not predicted.ok:
        return False, False
    expected = fmt.parse(row["answer"], geometry, num_views)
    pixel_tol, pose_tol = tolerances
    if fmt.kind == "grounding":
        target = _label_pixel(row) or (expected.target_point().u, expected.target_point().v)
        point = predicted.value.target_point()
        return True, math.dist((point.u, point.v), target) <= pixel_tol
    if fmt.kind == "view-id":
        return True, predicted.value.view_id == expected.view_id
    return True, math.dist((predicted.value.x, predicted.value.y), (expected.x, expected.y)) <= pose_tol


def answer_accuracy(
    view,
    rows: Sequence[dict[str, Any]],
    max_new_tokens: int = 64,
    point_tolerance_px: float = 10.0,
    pose_tolerance_m: float = 0.1,
) -> dict[str, Any]:
    """Per-stage ``{"n", "parsed", "hits", "accuracy"}`` for ``rows``, generating with ``view``'s model."""
    import torch
    from unilm_nav.engine.types import Request, SamplingParams

    sampling = SamplingParams(max_new_tokens=max_new_tokens)
    requests = []
    for row in rows:
        record = record_text(row)
        requests.append(
            Request(
                text=record.prompt,
                images=tuple(record.images),
                stage=record.stage,
                sampling=sampling,
                request_id=record.record_id,
            )
        )
    model = view.model
    was_training = model.training
    model.eval()
    with torch.no_grad():
        generations = view.generate(requests) if requests else []
    model.train(was_training)
    stats: dict[str, dict[str, Any]] = {}
    for row, generation in zip(rows, generations):
        parsed, hit = _score(row, generation, (point_tolerance_px, pose_tolerance_m))
        entry = stats.setdefault(row["stage"], {"n": 0, "parsed": 0, "hits": 0})
        entry["n"] += 1
        entry["parsed"] += int(parsed)
        entry["hits"] += int(hit)
    for entry in stats.values():
        entry["accuracy"] = entry["hits"] / entry["n"]
    return stats


def merge_counts(parts: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Sum per-stage counts from several processes and recompute the accuracies."""
    merged: dict[str, dict[str, Any]] = {}
    for part in parts:
        for stage, entry in part.items():
            target = merged.setdefault(stage, {"n": 0, "parsed": 0, "hits": 0})
            for key in ("n", "parsed", "hits"):
                target[key] += entry[key]
    for entry in merged.values():
        entry["accuracy"] = entry["hits"] / entry["n"] if entry["n"] else 0.0
    return merged
