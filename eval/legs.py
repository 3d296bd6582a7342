"""``unilm-nav eval legs RUN...``: a run's legs counted by robot and leg kind, and its chained episodes.

Why: the report's rates are over episodes of every robot together, and a pick-and-place episode
hides its two legs. Where a method stands against another (why ``Overall`` is 0, say) is read from
these counts: per robot and leg kind, how many legs chose an acceptable view, hit the target, got a
feasible pose and succeeded; per robot, how many pick-and-place episodes got the pick leg done and
how many both. Everything comes from the run's ``predictions.jsonl``; nothing is re-run.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from unilm_nav.errors import UserError


class LegsError(UserError, ValueError):
    """A run folder without a readable ``predictions.jsonl``."""


@dataclass(frozen=True)
class LegCounts:
    """One robot × leg kind (``pick`` | ``place``) of a run."""

    robot: str
    kind: str
    legs: int
    view_ok: int
    hit: int
    pose_ok: int
    success: int


@dataclass(frozen=True)
class ChainCounts:
    """One robot's scored pick-and-place episodes: ``pick_done`` got the pick leg, ``both`` placed too."""

    robot: str
    episodes: int
    pick_done: int
    both: int


def _rows(run_dir) -> list[dict]:
    path = Path(run_dir) / "predictions.jsonl"
    if not path.is_file():
        raise LegsError(f"{path} is missing: give a run folder written by unilm-nav eval")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise LegsError(
                f"{path}, line {number}: not JSON (a torn last line is dropped by a resumed run)"
            ) from None
    return rows


def count_legs(run_dir) -> tuple[list[LegCounts], list[ChainCounts]]:
    """The counts of ``run_dir``; episodes that could not be generated (no legs) are left out."""
    rows = _rows(run_dir)
    legs: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        for leg in row.get("legs") or []:
            legs.setdefault((row["robot"], leg["kind"]), []).append(leg)
    per_leg = [
        LegCounts(
            robot,
            kind,
            len(items),
            *(
                sum(1 for leg in items if leg.get(key))
                for key in ("view_correct", "affordance_hit", "pose_feasible", "success")
            ),
        )
        for (robot, kind), items in sorted(legs.items())
    ]
    chains: dict[str, list[dict]] = {}
    for row in rows:
        if row.get("kind") == "pick_and_place" and row.get("legs"):
            chains.setdefault(row["robot"], []).append(row)
    per_chain = [
        ChainCounts(
            robot,
            len(items),
            sum(1 for r in items if r["legs"][0].get("success")),
            sum(1 for r in items if r.get("success")),
        )
        for robot, items in sorted(chains.items())
    ]
    return per_leg, per_chain


def legs_table(run_dirs) -> str:
    """Markdown: one block of rows per run."""
    lines = [
        "| run | robot | leg | legs | view ok | hit | pose ok | success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    chain_lines = [
        "| run | robot | pick-and-place episodes | pick leg done | both legs |",
        "|---|---|---|---|---|",
    ]
    for run_dir in run_dirs:
        name = Path(run_dir).name
        per_leg, per_chain = count_legs(run_dir)
        lines += [
            f"| {name} | {c.robot} | {c.kind} | {c.legs} | {c.view_ok} | {c.hit} | {c.pose_ok} | {c.success} |"
            for c in per_leg
        ]
        chain_lines += [
            f"| {name} | {c.robot} | {c.episodes} | {c.pick_done} | {c.both} |" for c in per_chain
        ]
    return "\n".join(lines) + "\n\n" + "\n".join(chain_lines) + "\n"


__all__ = ["ChainCounts", "LegCounts", "LegsError", "count_legs", "legs_table"]
