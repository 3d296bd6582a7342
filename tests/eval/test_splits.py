"""The benchmark splits: sizes, Overall's pick-and-place count on ``test``, and ``--episodes N`` drawing a
stratified subset (issue 29: ``--episodes 4`` used to be four Stretch episodes)."""

from __future__ import annotations

from collections import Counter

from hypothesis import given
from hypothesis import strategies as st
from unilm_nav.eval.splits import get_split, stratified_subset


def _cell(spec) -> tuple[str, str]:
    return spec.robot, spec.kind + ("-rel" if spec.relational else "")


def test_test_split_carries_240_pick_and_place_episodes():
    specs = get_split("test")
    kinds = Counter(spec.kind for spec in specs)
    assert len(specs) == 390 and kinds["pick_and_place"] == 240
    assert len({spec.key for spec in specs}) == len(specs)  # one slot each
    assert len({spec.index for spec in specs}) == len(specs)


def test_four_episodes_are_both_robots_on_two_cells():
    subset = stratified_subset(get_split("val"), 4)
    assert Counter(spec.robot for spec in subset) == {"stretch": 2, "b2z1": 2}
    assert Counter(_cell(s)[1] for s in subset) == {"pick": 2, "place": 2}


def test_sixteen_val_episodes_cover_every_cell_twice():
    subset = stratified_subset(get_split("val"), 16)
    assert set(Counter(_cell(s) for s in subset).values()) == {2}
    assert len(set(map(_cell, subset))) == 8


@given(split=st.sampled_from(["smoke", "val", "test"]), n=st.integers(1, 400))
def test_a_subset_has_n_distinct_specs_in_split_order_balanced_across_cells(split, n):
    specs = get_split(split)
    subset = stratified_subset(specs, n)
    assert len(subset) == min(n, len(specs))
    positions = [specs.index(spec) for spec in subset]
    assert positions == sorted(positions)
    counts = Counter(map(_cell, subset))
    available = Counter(map(_cell, specs))
    # no cell holds two more than another unless that other cell has run out
    for cell, count in counts.items():
        for other in available:
            if counts.get(other, 0) < available[other]:
                assert count <= counts.get(other, 0) + 1, (cell, other, counts)


def test_no_n_or_a_large_n_is_the_whole_split():
    specs = get_split("smoke")
    assert stratified_subset(specs, None) == specs
    assert stratified_subset(specs, 100) == specs
