"""Everything a run reads, assembled once: splits, the sample encoder, lengths, the batch plan.

Kept apart from the loop so the benchmark and tests build exactly the data a run trains on.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from .batches import BatchPlan, EncodedRecords, collate
from .config import DataConfig, LoopConfig
from .data import data_manifest, load_split
from .samples import SampleEncoder, approximate_length
from .val_split import NO_VAL, HeldOut, hold_out_scenes, scene_keys


@dataclass
class RunData:
    """The train and (optional) val records, encoded lazily, with the plan that orders them.

    ``val_source`` says in one line where the val records came from (or that there are none, asked
    for); ``held_out`` is set when they were carved from train (``finetune.val_split``)."""

    train: Any
    val: Any | None
    train_samples: EncodedRecords
    val_samples: EncodedRecords | None
    plan: BatchPlan
    pad_token_id: int
    manifest: dict
    val_source: str = ""
    held_out: HeldOut | None = None
    aux_losses: tuple = ()  # finetune.aux_loss: collated beside the token rows

    def batches(
        self, epoch: int, batches_done: int, num_workers: int = 0
    ) -> Iterator[tuple[int, int, list, dict]]:
        """``(epoch, global index, record indices, collated batch)`` for this process, from a position."""
        import torch

        while True:
            plan = self.plan
            mine = [
                (i, b)
                for i, b in enumerate(plan.epoch(epoch))
                if i >= batches_done and i % plan.world_size == plan.rank
            ]
            if num_workers > 0 and mine:
                loader = torch.utils.data.DataLoader(
                    self.train_samples,
                    batch_sampler=[b for _, b in mine],
                    num_workers=num_workers,
                    collate_fn=functools.partial(
                        collate, pad_token_id=self.pad_token_id, aux_losses=self.aux_losses
                    ),
                )
                for (index, indices), batch in zip(mine, loader):
                    yield epoch, index, indices, batch
            else:
                for index, indices in mine:
                    yield (
                        epoch,
                        index,
                        indices,
                        collate(
                            [self.train_samples[i] for i in indices],
                            self.pad_token_id,
                            aux_losses=self.aux_losses,
                        ),
                    )
            epoch, batches_done = epoch + 1, 0

    def val_batches(
        self, batch_size: int, rank: int = 0, world_size: int = 1, limit: int | None = None
    ) -> list[dict]:
        """This process's share of the (first ``limit``) val records, in fixed order, collated."""
        if self.val_samples is None:
            return []
        count = len(self.val_samples) if limit is None else min(limit, len(self.val_samples))
        indices = list(range(rank, count, world_size))
        return [
            collate(
                [self.val_samples[i] for i in indices[s : s + batch_size]],
                self.pad_token_id,
                aux_losses=self.aux_losses,
            )
            for s in range(0, len(indices), batch_size)
        ]


def _raw_rows(dataset):
    """Rows with images left as PNG bytes, for cheap length estimates."""
    import datasets

    return dataset.cast_column("images", datasets.Sequence(datasets.Image(decode=False)))


def build_run_data(
    data_dir: str,
    data_cfg: DataConfig,
    loop: LoopConfig,
    view,
    rank: int = 0,
    world_size: int = 1,
    aux_losses=(),
) -> RunData:
    """``aux_losses`` (``TuneConfig.aux_losses``) add their targets to every sample and batch."""
    train = load_split(data_dir, data_cfg.train_split, data_cfg.max_records)
    val, held_out = None, None
    if data_cfg.val_split == NO_VAL:
        val_source = f"no evaluation (--val-split {NO_VAL})"
    else:
        val = load_split(data_dir, data_cfg.val_split, required=False)
        if val is None or len(val) == 0:
            train, val, held_out = hold_out_scenes(train, data_dir, data_cfg.val_split, data_cfg.train_split)
            val_source = held_out.describe()
        else:
            val_source = f"{len(val)} val records from split {data_cfg.val_split!r}"
    encoder = SampleEncoder(
        view, max_length=data_cfg.max_length, aux_losses=aux_losses, base_pose_label=data_cfg.base_pose_label
    )
    merge = getattr(view.processor.image_processor, "merge_size", 2)
    lengths = [
        approximate_length(row, view.tokenizer, view.checkpoint.arch, view.budget, merge)
        for row in _raw_rows(train)
    ]
    plan = BatchPlan(
        train["stage"],
        lengths,
        loop.batch_size,
        data_cfg.weights(),
        seed=loop.seed,
        group_size=data_cfg.group_size,
        world_size=world_size,
        rank=rank,
    )
    pad = view.tokenizer.pad_token_id
    if pad is None:
        pad = view.tokenizer.convert_tokens_to_ids("<|endoftext|>")
    splits = (
        {data_cfg.train_split: train} if held_out else {data_cfg.train_split: train, data_cfg.val_split: val}
    )
    manifest = data_manifest(data_dir, splits)
    if held_out is not None:
        manifest["val_held_out"] = {
            **held_out.to_dict(),
            "scenes_held_out": [list(key) for key in sorted(set(scene_keys(val)))],
        }
    return RunData(
        train=train,
        val=val,
        train_samples=EncodedRecords(train, encoder, cache=data_cfg.cache),
        val_samples=EncodedRecords(val, encoder, cache=True) if val is not None else None,
        plan=plan,
        pad_token_id=int(pad),
        manifest=manifest,
        val_source=val_source,
        held_out=held_out,
        aux_losses=tuple(aux_losses),
    )
