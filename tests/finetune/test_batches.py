"""The batch plan: deterministic epochs, stage mixing, length grouping, sharding and resumable streams."""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest
from unilm_nav.finetune.batches import BatchPlan

STAGES = ["affordance"] * 12 + ["view_selection"] * 6 + ["base_pose"] * 6
LENGTHS = list(np.random.default_rng(0).integers(100, 2000, len(STAGES)))


def _plan(**kwargs) -> BatchPlan:
    args = {
        "stages": STAGES,
        "lengths": LENGTHS,
        "batch_size": 4,
        "stage_weights": {},
        "seed": 0,
        "group_size": 3,
    }
    args.update(kwargs)
    return BatchPlan(**args)


def test_epochs_are_a_pure_function_of_seed_and_epoch():
    assert _plan().epoch(3) == _plan().epoch(3)
    assert _plan().epoch(3) != _plan().epoch(4)
    assert _plan(seed=1).epoch(0) != _plan().epoch(0)
    assert sorted(itertools.chain(*_plan().epoch(0))) == list(range(len(STAGES))), (
        "weight 1: each record once"
    )


def test_stage_weights_are_repeat_factors():
    plan = _plan(stage_weights={"affordance": 0.5, "view_selection": 2.0, "base_pose": 0.0})
    counts = Counter(STAGES[i] for batch in plan.epoch(0) for i in batch)
    assert counts == {"affordance": 6, "view_selection": 12}
    assert plan.epoch_records_count() == 18


def test_length_grouping_pads_less_than_a_random_order():
    def padding(batches):
        return sum(len(b) * max(LENGTHS[i] for i in b) - sum(LENGTHS[i] for i in b) for b in batches)

    rng = np.random.default_rng(1)
    random_batches = [list(c) for c in np.array_split(rng.permutation(len(STAGES)), 6)]
    assert padding(_plan(group_size=6).epoch(0)) < 0.5 * padding(random_batches)


def test_processes_share_each_epoch_without_overlap():
    plans = [_plan(world_size=2, rank=r) for r in (0, 1)]
    streams = [list(itertools.islice(p.stream(0, 0), plans[0].batches_per_epoch() // 2)) for p in plans]
    seen = [i for stream in streams for _, _, batch in stream for i in batch]
    assert len(seen) == len(set(seen)) == len(STAGES)
    with pytest.raises(ValueError, match="cannot feed 64 processes"):
        _plan(world_size=64)


def test_a_stream_resumed_from_its_position_continues_identically():
    plan = _plan()
    straight = list(itertools.islice(plan.stream(0, 0), 20))
    epoch, index, _ = straight[8]
    resumed = list(itertools.islice(plan.stream(epoch, index + 1), 11))
    assert resumed == straight[9:]
