"""Batches: a lazily encoded dataset, the collator, and a resumable plan of which records go together.

``BatchPlan`` decides the order of an epoch from ``(seed, epoch)`` alone: stage mixing weights as
repeat factors, a shuffle, then length grouping (sort within groups of ``group_size`` batches, shuffle
the batches) so a batch pads little. Because the order is a pure function, resuming needs only the
position ``(epoch, batches done)``, and every process of a distributed run computes the same plan and
takes its own share (``rank::world``). The collator right-pads (training) or left-pads (generation)
the token rows and concatenates the image patches in batch order, which is how the Qwen-VL classes
expect ``pixel_values`` (all patches of all images, flattened) and ``image_grid_thw`` (one row per image).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .samples import IGNORE_INDEX, SampleEncoder, record_text


class EncodedRecords:
    """``dataset[i]`` → the encoded sample of record ``i``; memoised when ``cache``."""

    def __init__(self, dataset, encoder: SampleEncoder, cache: bool = True):
        self.dataset, self.encoder, self.cache = dataset, encoder, cache
        self._cache: dict[int, dict] = {}

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> dict:
        if index in self._cache:
            return self._cache[index]
        sample = self.encoder.encode(record_text(self.dataset[int(index)]))
        if self.cache:
            self._cache[index] = sample
        return sample


def collate(
    samples: Sequence[dict], pad_token_id: int, padding_side: str = "right", aux_losses: Sequence = ()
) -> dict:
    """Pad token rows to the longest, concatenate image patches in sample order; each auxiliary
    loss (``finetune.aux_loss``) collates its own per-sample tensors."""
    import torch

    if padding_side not in ("right", "left"):
        raise ValueError(f"padding_side must be 'right' or 'left', got {padding_side!r}")
    length = max(int(s["input_ids"].shape[0]) for s in samples)
    fill = {"input_ids": pad_token_id, "attention_mask": 0, "labels": IGNORE_INDEX, "mm_token_type_ids": 0}
    batch = {}
    for key, value in fill.items():
        if key not in samples[0]:
            continue
        rows = torch.full((len(samples), length), value, dtype=samples[0][key].dtype)
        for i, sample in enumerate(samples):
            n = sample[key].shape[0]
            if padding_side == "right":
                rows[i, :n] = sample[key]
            else:
                rows[i, length - n :] = sample[key]
        batch[key] = rows
    if aux_losses:
        from .aux_loss import collate_targets

        batch.update(collate_targets(aux_losses, samples, length, padding_side))
    with_images = [s for s in samples if "pixel_values" in s]
    if with_images:
        batch["pixel_values"] = torch.cat([s["pixel_values"] for s in with_images], dim=0)
        batch["image_grid_thw"] = torch.cat([s["image_grid_thw"] for s in with_images], dim=0)
    return batch


class BatchPlan:
    """Deterministic, resumable epochs of batches (lists of record indices)."""

    def __init__(
        self,
        stages: Sequence[str],
        lengths: Sequence[int],
        batch_size: int,
        stage_weights: dict,
        seed: int = 0,
        group_size: int = 16,
        world_size: int = 1,
        rank: int = 0,
    ):
        if len(stages) != len(lengths):
            raise ValueError(f"BatchPlan: {len(stages)} stages but {len(lengths)} lengths")
        self.stages, self.lengths = list(stages), np.asarray(lengths)
        self.batch_size, self.seed, self.group_size = batch_size, seed, max(1, group_size)
        self.weights, self.world_size, self.rank = dict(stage_weights), world_size, rank
        if self.batches_per_epoch() < world_size:
            raise ValueError(
                f"BatchPlan: {self.batches_per_epoch()} batches per epoch cannot feed {world_size} "
                f"processes; use more records or a smaller batch size"
            )

    def _epoch_records(self, rng: np.random.Generator) -> np.ndarray:
        chosen = []
        for stage in sorted(set(self.stages)):
            members = np.array([i for i, s in enumerate(self.stages) if s == stage])
            count = round(self.weights.get(stage, 1.0) * len(members))
            whole, part = divmod(count, len(members))
            chosen += [members] * whole + [rng.permutation(members)[:part]]
        records = np.concatenate(chosen) if chosen else np.array([], dtype=int)
        return rng.permutation(records)

    def epoch_records_count(self) -> int:
        return sum(round(self.weights.get(s, 1.0) * self.stages.count(s)) for s in set(self.stages))

    def batches_per_epoch(self) -> int:
        """Global batches per epoch, a multiple of ``world_size`` (the remainder is dropped)."""
        total = math.ceil(self.epoch_records_count() / self.batch_size)
        return total - total % self.world_size

    def epoch(self, epoch: int) -> list[list[int]]:
        """All global batches of ``epoch``, in order (every process computes the same list)."""
        rng = np.random.default_rng([self.seed, epoch])
        records = self._epoch_records(rng)
        group = self.batch_size * self.group_size
        batches = []
        for start in range(0, len(records), group):
            chunk = records[start : start + group]
            chunk = chunk[np.argsort(-self.lengths[chunk], kind="stable")]
            batches += [
                chunk[i : i + self.batch_size].tolist() for i in range(0, len(chunk), self.batch_size)
            ]
        order = rng.permutation(len(batches))
        return [batches[i] for i in order][: self.batches_per_epoch()]

    def stream(self, epoch: int, batches_done: int):
        """Yield ``(epoch, global_batch_index, batch)`` for this process from a position, forever."""
        while True:
            batches = self.epoch(epoch)
            for index in range(batches_done, len(batches)):
                if index % self.world_size == self.rank:
                    yield epoch, index, batches[index]
            epoch, batches_done = epoch + 1, 0
