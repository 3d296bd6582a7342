"""The pose repair (``engine.pose_repair``) on real MuJoCo episodes, judged by the benchmark's own
feasibility check.
"""

from __future__ import annotations

import numpy as np
from unilm_nav.engine.pose_check import grid_from_depth
from unilm_nav.engine.pose_repair import repair_pose


def test_repaired_poses_pass_the_benchmarks_check(smoke_episodes, settings):
    """On real episodes (every smoke leg, both robots): the label pose pushed 0.6 m back is out of
    reach; the repair, from the depth views' map only, stands where the benchmark can drive to and
    reach from. Measured: 9 of the 10 legs; the tenth stands within the planner's 0.30 m of
    furniture no view showed (the map counts unseen cells as free)."""
    from unilm_nav.eval.attribution import pose_check
    from unilm_nav.eval.episodes import regenerate
    from unilm_nav.eval.goal import Goal
    from unilm_nav.eval.splits import get_split

    episodes = list(smoke_episodes.values()) + [
        regenerate(spec, settings) for spec in get_split("smoke") if spec.robot == "b2z1"
    ]
    outcomes = []
    for leg in [leg for episode in episodes for leg in episode.legs]:
        target = np.asarray(leg.labels.target_world)
        away = np.asarray(leg.labels.base_pose.pose_world[:2]) - target[:2]
        far_xy = target[:2] + away / np.linalg.norm(away) * (np.linalg.norm(away) + 0.6)
        far = (float(far_xy[0]), float(far_xy[1]), 0.0)
        assert pose_check(leg, Goal(target_world=tuple(target), pose_world=far))[0] is False
        grid = grid_from_depth([(o.depth, o.intrinsics, o.T_world_cam) for o in leg.episode.observations])
        result = repair_pose(leg.episode.robot_config, grid, far, target, start_xy=leg.start_pose[:2])
        assert result.repaired, (leg.leg_id, result.problems)
        outcomes.append(pose_check(leg, Goal(target_world=tuple(target), pose_world=result.pose_world)))
    assert len(outcomes) == 10
    assert sum(feasible for feasible, _ in outcomes) >= 9, outcomes
    assert all("closer than" in problem for feasible, problem in outcomes if not feasible)
