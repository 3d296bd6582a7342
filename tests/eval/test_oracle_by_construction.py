"""The oracle (the labels) succeeds on every labelled leg of a split, by construction: the labeller
keeps a base pose only if the scorer's own checks pass there (``data_gen.motion_check.LegChecks``:
the drive from the leg's start swept in MuJoCo, IK, the arm's motion from stow with the held object),
so an oracle failure means the labeller and the scorer have drifted apart. Run at the benchmark's
own settings (full resolution), over both robots and every task cell."""

from __future__ import annotations

import pytest
from unilm_nav.eval.baselines import get_baseline
from unilm_nav.eval.episodes import EpisodeSettings, EpisodeUnavailable, regenerate
from unilm_nav.eval.scoring import score_episode
from unilm_nav.eval.splits import get_split


def _oracle_failures(split: str) -> tuple[int, list]:
    oracle, legs, failures = get_baseline("oracle"), 0, []
    for spec in get_split(split):
        try:
            episode = regenerate(spec, EpisodeSettings())
        except EpisodeUnavailable:
            continue  # no labelled leg to hold the oracle to
        outcome = score_episode(episode, oracle.goals(list(episode.legs)), "oracle")
        legs += len(episode.legs)
        for record in outcome.legs:
            execution = record["execution"]
            checked = execution.get("drive_collisions", {}).get("steps", 0) and execution.get(
                "arm_collisions", {}
            ).get("steps", 0)
            if not record["success"] or not checked:
                failures.append((record["leg_id"], record["reason"], sorted(execution)))
    return legs, failures


def test_the_oracle_succeeds_on_every_smoke_leg_with_the_motions_checked():
    legs, failures = _oracle_failures("smoke")
    assert legs >= 10 and failures == []


@pytest.mark.slow
def test_the_oracle_succeeds_on_every_val_leg():
    legs, failures = _oracle_failures("val")
    assert legs >= 70 and failures == []
