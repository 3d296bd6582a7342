"""The pose repair (``engine.pose_repair``, preset ``pose_repair``): exact geometry on a known map, the
pipeline, a fuzz. On real MuJoCo episodes, judged by the benchmark: tests/eval/test_pose_repair_on_benchmark.py."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from unilm_nav.engine.geometry import world_to_base
from unilm_nav.engine.geometry.frames import base_pose_to_matrix
from unilm_nav.engine.pose_check import OccupancyGrid, footprint_collides, pose_problems
from unilm_nav.engine.pose_repair import RepairConfig, repair_pose
from unilm_nav.engine.robots import get_robot

EMPTY = OccupancyGrid(np.zeros((80, 80), dtype=bool), (-2.0, -2.0), 0.05)
TARGET = np.array([1.0, 0.0, 0.75])


def _reach(robot, pose, target):
    return robot.reach_of(world_to_base(base_pose_to_matrix(*pose), target))


def _bearing(pose, target):
    return math.atan2(pose[1] - target[1], pose[0] - target[0])


@pytest.mark.parametrize("robot_name", ["stretch", "b2z1"])
def test_too_far_moves_in_along_the_models_bearing(robot_name):
    robot = get_robot(robot_name)
    far = (-0.9, 0.3, 0.0)  # ~1.9 m from the target: beyond either arm
    assert any("beyond its maximum reach" in p for p in pose_problems(robot, EMPTY, far, TARGET))
    result = repair_pose(robot, EMPTY, far, TARGET)
    assert result.repaired and result.turn_deg == 0.0 and result.fraction == 0.75
    assert _reach(robot, result.pose_world, TARGET) == pytest.approx(0.75 * robot.arm.max_reach, abs=1e-6)
    assert pose_problems(robot, EMPTY, result.pose_world, TARGET) == []
    # the arm's shoulder sits on the model's side of the target
    shoulder = base_pose_to_matrix(*result.pose_world) @ np.r_[robot.arm.shoulder, 1.0]
    assert math.cos(_bearing(shoulder, TARGET) - _bearing(far, TARGET)) > 0.99


def test_a_pose_that_passes_is_kept():
    robot = get_robot("stretch")
    good = repair_pose(robot, EMPTY, (-0.9, 0.3, 0.0), TARGET).pose_world
    again = repair_pose(robot, EMPTY, good, TARGET)
    assert (again.repaired, again.pose_world, again.problems) == (False, good, ())


def test_an_obstacle_on_the_models_side_turns_the_pose_around_the_target():
    robot = get_robot("stretch")
    first = repair_pose(robot, EMPTY, (-0.9, 0.0, 0.0), TARGET).pose_world
    occupied = np.zeros((80, 80), dtype=bool)
    row, col = EMPTY.cell_of(first[0], first[1])
    occupied[row - 6 : row + 7, col - 6 : col + 7] = (
        True  # a 65 cm block where the straight repair would stand
    )
    grid = OccupancyGrid(occupied, EMPTY.origin, EMPTY.resolution)
    result = repair_pose(robot, grid, (-0.9, 0.0, 0.0), TARGET)
    assert result.repaired and result.turn_deg != 0.0
    assert not footprint_collides(grid, result.pose_world, robot.footprint_length, robot.footprint_width, 0.1)
    assert _reach(robot, result.pose_world, TARGET) == pytest.approx(
        result.fraction * robot.arm.max_reach, abs=1e-6
    )


def test_nowhere_to_stand_keeps_the_models_pose_and_its_problems():
    robot = get_robot("stretch")
    walled = OccupancyGrid(np.ones((80, 80), dtype=bool), EMPTY.origin, EMPTY.resolution)
    result = repair_pose(robot, walled, (-0.9, 0.0, 0.0), TARGET)
    assert not result.repaired and result.pose_world == (-0.9, 0.0, 0.0)
    assert [p.split(" ")[1] for p in result.problems] == [
        "robot's",
        "target",
        "base",
    ]  # footprint, reach, disc


def test_clearance_beyond_a_depth_map_is_free_and_beyond_a_scene_map_is_not():
    """The repair's disc check reads the space past a depth-built map as free (the views stopped
    there); the planner's scene map counts it as occupied (the room ends there)."""
    from unilm_nav.engine.geometry.occupancy import clearance_map

    occupied = np.zeros((20, 20), dtype=bool)
    occupied[10, 10] = True
    grid = OccupancyGrid(occupied, (0.0, 0.0), 0.05)
    scene, depth = clearance_map(grid), clearance_map(grid, outside_occupied=False)
    assert (
        scene[0, 0] == pytest.approx(0.025) and scene[10, 10] == depth[10, 10] == 0.0
    )  # half a cell to the edge
    assert depth[0, 0] == pytest.approx(0.05 * (math.hypot(10, 10) - 0.5), abs=1e-3)  # to the one obstacle
    assert depth[10, 12] == scene[10, 12] == pytest.approx(0.075, abs=1e-6)


def test_bad_input_is_refused_by_name():
    with pytest.raises(ValueError, match="RepairConfig.fractions"):
        RepairConfig(fractions=(0.0,))
    with pytest.raises(ValueError, match="finite pose and target"):
        repair_pose(get_robot("stretch"), EMPTY, (float("nan"), 0.0, 0.0), TARGET)


@hsettings(max_examples=40, deadline=None)
@given(
    x=st.floats(-1.9, 1.9),
    y=st.floats(-1.9, 1.9),
    theta=st.floats(-3.2, 3.2),
    robot_name=st.sampled_from(["stretch", "b2z1"]),
)
def test_fuzz_the_result_passes_the_checks_or_is_the_models_pose(x, y, theta, robot_name):
    robot = get_robot(robot_name)
    result = repair_pose(robot, EMPTY, (x, y, theta), TARGET)
    if result.repaired:
        assert pose_problems(robot, EMPTY, result.pose_world, TARGET, 0.1) == []
    else:
        assert result.pose_world == (x, y, theta)
    json.dumps(result.to_dict())


def test_pipeline_preset_repairs_a_pose_out_of_reach(tmp_path):
    """Through the real pipeline (recorded answers on the synthetic episode): ``pose_repair`` replaces
    an out-of-reach pose and records the model's; the default preset keeps it."""
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.pipeline import Pipeline
    from unilm_nav.engine.pipeline_config import get_preset
    from unilm_nav.engine.synthetic_episode import make_episode

    rows = [
        {"_meta": {"grammar": "qwen3-vl"}},
        {"stage": "view_selection", "text": '{"ID": 2}'},
        {"stage": "affordance", "text": '[{"point_2d": [500, 700], "label": "cup"}]'},
        {
            "stage": "base_pose",
            "text": json.dumps({"x": -1.5, "y": 0.0, "theta": 0.0, "arm_reach": 0.4, "arm_lift": 0.9}),
        },
    ]
    answers = tmp_path / "answers.jsonl"
    answers.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    results = {}
    for preset in ("default", "pose_repair"):
        backend = create_backend("replay", BackendConfig(answers=str(answers)))
        results[preset] = Pipeline(backend, get_preset(preset)).run(make_episode("stretch", "pick"))
        assert results[preset].ok, results[preset].failure
    robot = get_robot("stretch")
    target = np.asarray(results["default"].target_world)
    assert _reach(robot, results["default"].world_pose, target) > robot.arm.max_reach
    repaired = results["pose_repair"]
    assert _reach(robot, repaired.world_pose, target) == pytest.approx(0.75 * robot.arm.max_reach, abs=1e-6)
    assert repaired.arm_reach == pytest.approx(0.75 * robot.arm.max_reach, abs=1e-6)
    record = next(r for r in repaired.stages if r.name == "pose_repair")
    assert record.parsed["repaired"] and record.parsed["from"] == pytest.approx(
        list(results["default"].world_pose)
    )
    assert repaired.pose_problems == []
    saved = json.loads(results["pose_repair"].write_json(tmp_path / "result.json").read_text())
    assert next(r for r in saved["stages"] if r["name"] == "pose_repair")["parsed"] == json.loads(
        json.dumps(record.parsed)
    )
