"""The pipeline driven by recorded answers to exact numbers: pose, heading, world transform."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import PipelineConfig, get_preset
from unilm_nav.engine.robots import get_robot
from unilm_nav.engine.synthetic_episode import VIEW_YAW, expected_point_in_base, make_episode, view_base_pose

POSE = {"x": 0.5, "y": 0.8, "theta": 0.3, "arm_reach": 0.4, "arm_lift": 0.9}


def _replay(tmp_path, lines, grammar="qwen3-vl"):
    path = tmp_path / "answers.jsonl"
    rows = [{"_meta": {"grammar": grammar}}] + [{"stage": s, "text": t} for s, t in lines]
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return create_backend("replay", BackendConfig(answers=str(path)))


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _world(view: int, x: float, y: float, theta: float) -> tuple[float, float, float]:
    bx, by, yaw = view_base_pose(view)
    return (
        bx + math.cos(yaw) * x - math.sin(yaw) * y,
        by + math.sin(yaw) * x + math.cos(yaw) * y,
        _wrap(yaw + theta),
    )


@pytest.mark.parametrize("robot_name", ["stretch", "b2z1"])
@pytest.mark.parametrize("task_kind", ["pick", "place"])
def test_full_method_exact_numbers(tmp_path, robot_name, task_kind):
    robot = get_robot(robot_name)
    K = robot.intrinsics()
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 3}'),
            ("affordance", '[{"point_2d": [250, 750], "label": "cup"}]'),
            ("base_pose", json.dumps(POSE)),
        ],
    )
    result = Pipeline(backend, get_preset("default")).run(make_episode(robot_name, task_kind))
    assert result.ok, result.failure
    assert result.selected_view == 3
    u, v = 0.25 * K.width, 0.75 * K.height
    assert result.affordance_pixel == pytest.approx((u, v))
    target = expected_point_in_base(robot_name, u, v)
    assert result.target_base == pytest.approx(tuple(target), abs=1e-9)
    heading = _wrap(math.atan2(target[1] - 0.8, target[0] - 0.5) - robot.arm.mount_angle)
    assert result.local_pose == pytest.approx((0.5, 0.8, heading), abs=1e-9)
    assert result.world_pose == pytest.approx(_world(3, 0.5, 0.8, heading), abs=1e-9)
    assert (result.arm_reach, result.arm_lift) == (0.4, 0.9)
    bx, by, _ = view_base_pose(3)
    c, s = math.cos(VIEW_YAW), math.sin(VIEW_YAW)
    assert result.target_world[:2] == pytest.approx(
        (bx + c * target[0] - s * target[1], by + s * target[0] + c * target[1])
    )
    assert [st.name for st in result.stages] == ["view_selection", "affordance", "lifting", "base_pose"]
    assert all(st.status == "ok" and st.retries == 0 for st in result.stages)
    assert "place" in backend.calls[1].text if task_kind == "place" else "pick up" in backend.calls[1].text
    assert len(backend.calls[0].images) == 5 and len(backend.calls[2].images) == 1


def test_mllm_heading_uses_the_model_theta(tmp_path):
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 1}'),
            ("affordance", '[{"point_2d": [500, 500]}]'),
            ("base_pose", json.dumps(POSE)),
        ],
    )
    result = Pipeline(backend, get_preset("mllm_heading")).run(make_episode())
    assert result.local_pose == (0.5, 0.8, 0.3)
    assert result.world_pose == pytest.approx(_world(1, 0.5, 0.8, 0.3), abs=1e-9)


def test_no_last_mile_only_turns(tmp_path):
    backend = _replay(
        tmp_path, [("view_selection", '{"ID": 2}'), ("affordance", '[{"point_2d": [500, 500]}]')]
    )
    result = Pipeline(backend, get_preset("no_last_mile")).run(make_episode("b2z1"))
    target = expected_point_in_base("b2z1", 320.0, 240.0)
    assert result.local_pose == pytest.approx((0.0, 0.0, math.atan2(target[1], target[0])), abs=1e-9)
    assert result.stage("base_pose").status == "skipped"


def test_no_view_selection_uses_the_last_view(tmp_path):
    backend = _replay(
        tmp_path, [("affordance", '[{"point_2d": [500, 500]}]'), ("base_pose", json.dumps(POSE))]
    )
    result = Pipeline(backend, get_preset("no_view_selection")).run(make_episode())
    assert result.selected_view == 4 and result.stage("view_selection").status == "skipped"
    assert [c.stage for c in backend.calls] == ["affordance", "base_pose"]


def test_no_base_pose_reasoning_stands_on_the_floor_point(tmp_path):
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 0}'),
            ("affordance", '[{"point_2d": [500, 400]}]'),
            ("floor_point", '[{"point_2d": [500, 900]}]'),
        ],
    )
    result = Pipeline(backend, get_preset("no_base_pose_reasoning")).run(make_episode())
    floor = expected_point_in_base("stretch", 240.0, 576.0)
    target = expected_point_in_base("stretch", 240.0, 256.0)
    heading = _wrap(math.atan2(target[1] - floor[1], target[0] - floor[0]) + math.pi / 2)
    assert result.local_pose == pytest.approx((floor[0], floor[1], heading), abs=1e-9)


def test_merged_view_and_affordance_in_one_call(tmp_path):
    backend = _replay(
        tmp_path, [("merged", '{"ID": 1, "point_2d": [500, 250]}'), ("base_pose", json.dumps(POSE))]
    )
    result = Pipeline(backend, get_preset("merged_view_affordance")).run(make_episode())
    assert result.selected_view == 1 and result.affordance_pixel == pytest.approx((240.0, 160.0))
    assert [c.stage for c in backend.calls] == ["merged", "base_pose"] and len(backend.calls[0].images) == 5


def test_self_consistency_votes(tmp_path):
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 2}'),
            ("view_selection", '{"ID": 4}'),
            ("view_selection", '{"ID": 2}'),
            ("affordance", '[{"point_2d": [500, 500]}]'),
            ("affordance", '[{"point_2d": [510, 500]}]'),
            ("affordance", '[{"point_2d": [900, 100]}]'),
        ]
        + [("base_pose", json.dumps(POSE))] * 3,
    )
    config = PipelineConfig(name="sc3", self_consistency=3)
    result = Pipeline(backend, config).run(make_episode())
    assert result.selected_view == 2
    assert result.affordance_pixel == pytest.approx((0.51 * 480, 320.0))  # the medoid of the three points
    assert {c.sampling.temperature for c in backend.calls} == {0.7}


def test_verify_pose_reasks_with_the_problem_named(tmp_path):
    far = dict(POSE, x=-6.0, y=0.0)
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 4}'),
            ("affordance", '[{"point_2d": [500, 500]}]'),
            ("base_pose", json.dumps(far)),
            ("base_pose", json.dumps(POSE)),
        ],
    )
    result = Pipeline(backend, get_preset("verify_pose")).run(make_episode())
    assert result.ok and result.local_pose[:2] == (0.5, 0.8)
    assert "beyond its maximum reach" in backend.calls[-1].text
    assert [s.name for s in result.stages].count("base_pose") == 2


def test_bad_answers_are_retried_then_fail_typed(tmp_path):
    backend = _replay(
        tmp_path,
        [
            ("view_selection", "I am not sure."),
            ("view_selection", '{"ID": 9}'),
            ("view_selection", '{"ID": 3}'),
            ("affordance", "somewhere"),
            ("affordance", "left"),
            ("affordance", "[{]"),
        ],
    )
    result = Pipeline(backend, PipelineConfig(max_retries=2)).run(make_episode())
    view = result.stage("view_selection")
    assert view.status == "ok" and view.retries == 2 and result.selected_view == 3
    assert "could not be used" in backend.calls[1].text
    assert result.status == "failed" and result.failed_stage == "affordance"
    assert result.stage("affordance").retries == 2 and len(result.stage("affordance").raw_texts) == 3
    json.dumps(result.to_dict())


def test_invalid_depth_is_a_typed_lifting_failure(tmp_path):
    episode = make_episode(plane_depth=0.0 + 2.0)
    for obs in episode.observations:
        obs.depth[:] = np.nan
    backend = _replay(
        tmp_path, [("view_selection", '{"ID": 0}'), ("affordance", '[{"point_2d": [500, 500]}]')]
    )
    result = Pipeline(backend).run(episode)
    assert result.failed_stage == "lifting" and "depth" in result.failure.lower()


def _lift_episode(tmp_path, hole: int):
    """The default method on a synthetic episode (a 2 m plane) whose selected view has a square of
    ``hole`` px of NaN depth centred on the affordance pixel (240, 320); its ``result.json``."""
    episode = make_episode()
    if hole:
        top, left = 320 - hole // 2, 240 - hole // 2
        episode.observations[0].depth[top : top + hole, left : left + hole] = np.nan
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 0}'),
            ("affordance", '[{"point_2d": [500, 500]}]'),
            ("base_pose", json.dumps(POSE)),
        ],
    )
    result = Pipeline(backend).run(episode)
    written = json.loads(result.write_json(tmp_path / "result.json").read_text())
    return result, next(s for s in written["stages"] if s["name"] == "lifting")


def test_the_lifting_record_says_how_far_the_depth_window_widened(tmp_path):
    """result.json's lifting stage: the target, and the depth window it took (issue 24, item 5)."""
    result, lifting = _lift_episode(tmp_path, hole=0)
    assert result.ok and lifting["status"] == "ok"
    assert lifting["parsed"]["target_base"] == pytest.approx(list(result.target_base))
    assert lifting["parsed"]["depth_window_px"] == 5 and lifting["parsed"]["depth_valid_px"] == 25
    assert lifting["parsed"]["pixel_depth_valid"] is True and lifting["parsed"]["depth_hole_px"] == 0

    result, lifting = _lift_episode(tmp_path, hole=9)  # a hole in the plane: filled from its ring
    assert result.ok, result.failure
    assert result.target_base == pytest.approx(
        tuple(expected_point_in_base("stretch", 240.0, 320.0)), abs=1e-6
    )
    assert lifting["parsed"]["depth_window_px"] == 11 and lifting["parsed"]["pixel_depth_valid"] is False
    assert lifting["parsed"]["depth_hole_px"] == 81 and lifting["parsed"]["depth_valid_px"] == 40
    assert lifting["parsed"]["depth_m"] == pytest.approx(2.0)


def test_an_object_without_depth_is_a_failed_lifting_stage_not_the_background(tmp_path):
    """A 40 x 40 px object reading NaN (glass): the run fails at lifting with the reason, where it
    used to say ``ok`` with the target on the plane behind."""
    result, lifting = _lift_episode(tmp_path, hole=40)
    assert not result.ok and result.failed_stage == "lifting" and result.target_base is None
    assert "region of invalid depth" in result.failure and "(u=240.0, v=320.0)" in result.failure
    assert lifting["status"] == "failed" and lifting["error"] == result.failure
    assert lifting["parsed"]["reason"] == "invalid_region" and lifting["parsed"]["depth_window_px"] == 16
    assert (
        result.nav_goal() is None and json.loads((tmp_path / "result.json").read_text())["nav_goal"] is None
    )


def test_absolute_pixel_backend_maps_back_through_the_resized_size(tmp_path):
    backend = _replay(
        tmp_path,
        [("view_selection", '{"ID": 0}'), ("affordance", "[(238, 322)]"), ("base_pose", json.dumps(POSE))],
        grammar="robobrain2.0",
    )
    backend.arch = "qwen2_5_vl"
    result = Pipeline(backend).run(make_episode())
    # 480 x 640 is resized to 476 x 644 by Qwen2.5-VL's factor 28.
    assert result.affordance_pixel == pytest.approx((238 * 480 / 476, 322 * 640 / 644))


def test_affordance_refinement_regrounds_in_the_new_view(tmp_path):
    from unilm_nav.engine.episode import Observation
    from unilm_nav.engine.geometry.frames import base_pose_to_matrix

    robot = get_robot("stretch")
    episode = make_episode()
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 2}'),
            ("affordance", '[{"point_2d": [500, 500]}]'),
            ("base_pose", json.dumps(POSE)),
            ("refinement", '[{"point_2d": [500, 250]}]'),
        ],
    )
    seen = []

    def reobserve(ep, pose):
        seen.append(pose)
        view = ep.observations[0]
        return Observation(
            rgb=view.rgb,
            depth=view.depth,
            intrinsics=view.intrinsics,
            T_world_cam=base_pose_to_matrix(*pose) @ robot.T_base_cam(),
            base_pose=pose,
        )

    result = Pipeline(backend, get_preset("affordance_refinement")).run(episode, reobserve=reobserve)
    assert seen == [result.world_pose] and result.stage("refinement").status == "ok"
    expected = base_pose_to_matrix(*result.world_pose) @ np.append(
        expected_point_in_base("stretch", 240.0, 160.0), 1
    )
    assert result.target_world == pytest.approx(tuple(expected[:3]), abs=1e-9)
    goal_target = expected_point_in_base("stretch", 240.0, 160.0)
    assert result.arm_reach == pytest.approx(robot.reach_of(goal_target))


def test_affordance_zoom_regrounds_on_the_enlarged_crop(tmp_path):
    robot = get_robot("stretch")
    K = robot.intrinsics()
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 1}'),
            ("affordance", '[{"point_2d": [500, 500]}]'),
            ("affordance_zoom", '[{"point_2d": [750, 250]}]'),
            ("base_pose", json.dumps(POSE)),
        ],
    )
    result = Pipeline(backend, get_preset("affordance_zoom")).run(make_episode())
    assert result.ok, result.failure
    # the 2x window around the centre is [W/4, 3W/4) x [H/4, 3H/4); (0.75, 0.25) of it maps back here
    u, v = K.width / 4 + 0.75 * K.width / 2, K.height / 4 + 0.25 * K.height / 2
    assert result.affordance_pixel == pytest.approx((u, v))
    assert result.target_base == pytest.approx(tuple(expected_point_in_base("stretch", u, v)), abs=1e-9)
    zoom_call = backend.calls[2]
    assert zoom_call.stage == "affordance_zoom" and zoom_call.images[0].shape[:2] == (K.height, K.width)
    assert [st.name for st in result.stages] == [
        "view_selection",
        "affordance",
        "affordance_zoom",
        "lifting",
        "base_pose",
    ]


def test_an_unusable_zoom_answer_keeps_the_first_point(tmp_path):
    backend = _replay(
        tmp_path,
        [
            ("view_selection", '{"ID": 1}'),
            ("affordance", '[{"point_2d": [500, 500]}]'),
            ("affordance_zoom", "no"),
            ("affordance_zoom", "no"),
            ("affordance_zoom", "no"),
            ("base_pose", json.dumps(POSE)),
        ],
    )
    result = Pipeline(backend, get_preset("affordance_zoom")).run(make_episode())
    K = get_robot("stretch").intrinsics()
    assert result.ok and result.affordance_pixel == pytest.approx((K.width / 2, K.height / 2))
    assert result.stage("affordance_zoom").status == "failed"


def test_affordance_zoom_pick_zooms_pick_legs_only(tmp_path):
    """The ``affordance_zoom_pick`` preset: a pick leg is grounded a second time, a place leg is not
    (its first point stands, and no zoom call is made); an unknown task kind is refused."""
    answers = [
        ("view_selection", '{"ID": 1}'),
        ("affordance", '[{"point_2d": [500, 500]}]'),
        ("affordance_zoom", '[{"point_2d": [750, 250]}]'),
        ("base_pose", json.dumps(POSE)),
    ]
    preset = get_preset("affordance_zoom_pick")
    (tmp_path / "pick").mkdir(), (tmp_path / "place").mkdir()
    pick = Pipeline(_replay(tmp_path / "pick", answers), preset).run(make_episode(task_kind="pick"))
    assert pick.ok and "affordance_zoom" in [st.name for st in pick.stages]
    backend = _replay(tmp_path / "place", [a for a in answers if a[0] != "affordance_zoom"])
    place = Pipeline(backend, preset).run(make_episode(task_kind="place"))
    assert place.ok, place.failure
    assert [st.name for st in place.stages] == ["view_selection", "affordance", "lifting", "base_pose"]
    K = get_robot("stretch").intrinsics()
    assert place.affordance_pixel == pytest.approx((K.width / 2, K.height / 2))
    assert all(call.stage != "affordance_zoom" for call in backend.calls)
    with pytest.raises(ValueError, match="affordance_zoom_tasks"):
        PipelineConfig(affordance_zoom=2.0, affordance_zoom_tasks=("push",))


@pytest.mark.parametrize("zoom", [0.5, float("nan")])
def test_a_zoom_below_one_is_refused(zoom):
    with pytest.raises(ValueError, match="affordance_zoom"):
        PipelineConfig(affordance_zoom=zoom)
