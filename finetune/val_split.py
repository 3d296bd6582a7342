"""The val records of a run when the data has none: whole scenes held out of the train split.

Why: a small ``gen`` (4 scenes) can put no scene in val, and a run without val records used to skip
evaluation without a word: no eval loss, no answer accuracy, nothing to tell an overfit from a fit.
Now a missing or empty val split is carved from train, and the run prints how (``HeldOut.describe``):

- whole scenes (``scene_family``, ``scene_seed``, ``scene_index``), so no view of a val scene is in
  train: about ``HOLD_OUT_FRACTION`` of them, at least one, chosen evenly over the sorted scenes
  (no randomness: the same data always gives the same split, so ``--resume`` sees the same run);
- a train split of a single scene cannot lend one, and is refused (``DataError``, one line, exit 2)
  naming the two ways on: more scenes, or ``--val-split`` (another split, or ``none`` to train
  without evaluation on purpose).
"""

from __future__ import annotations

from dataclasses import dataclass

from unilm_nav.data_gen.records import DataError

HOLD_OUT_FRACTION = 0.1
NO_VAL = "none"  # ``--val-split none``: evaluate nothing, said at the start


@dataclass(frozen=True)
class HeldOut:
    """What was carved: scenes and records moved from train to val, out of how many."""

    val_split: str
    from_split: str
    scenes: int
    records: int
    of_scenes: int
    of_records: int

    def describe(self) -> str:
        return (
            f"split {self.val_split!r} has no records: holding out {self.records} of {self.of_records} "
            f"{self.from_split!r} records ({self.scenes} of {self.of_scenes} scenes) as val"
        )

    def to_dict(self) -> dict:
        return {
            "val_split": self.val_split,
            "from_split": self.from_split,
            "scenes": self.scenes,
            "records": self.records,
            "of_scenes": self.of_scenes,
            "of_records": self.of_records,
        }


def scene_keys(train) -> list[tuple[str, int, int]]:
    """One key per record: the scene it was rendered from."""
    return list(zip(train["scene_family"], train["scene_seed"], train["scene_index"]))


def hold_out_scenes(train, data_dir: str, val_split: str, train_split: str):
    """``(train, val, HeldOut)`` with about ``HOLD_OUT_FRACTION`` of train's scenes moved to val."""
    keys = scene_keys(train)
    scenes = sorted(set(keys))
    if len(scenes) < 2:
        raise DataError(
            f"{data_dir}: split {val_split!r} has no records and split {train_split!r} holds "
            f"{len(scenes)} scene, too few to hold one out for evaluation: generate more scenes "
            f"(unilm-nav gen --scenes 10), pass --val-split SPLIT to evaluate on another split, "
            f"or --val-split {NO_VAL} to train without evaluation"
        )
    count = min(len(scenes) - 1, max(1, round(HOLD_OUT_FRACTION * len(scenes))))
    step = len(scenes) / count
    chosen = {scenes[int(i * step + step / 2)] for i in range(count)}  # evenly spread, deterministic
    val_rows = [i for i, key in enumerate(keys) if key in chosen]
    train_rows = [i for i, key in enumerate(keys) if key not in chosen]
    note = HeldOut(val_split, train_split, count, len(val_rows), len(scenes), len(keys))
    return train.select(train_rows), train.select(val_rows), note
