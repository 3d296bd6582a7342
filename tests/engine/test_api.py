"""The public API on a real MuJoCo episode's arrays: the same result as the pipeline itself, the
refusals with their numbers, batches, and the example script (replay answers and the embedded model)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import get_preset

import unilm_nav
from unilm_nav import EpisodeError, Navigator, Stamp, Task, Tolerances, View, make_episode

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "scripts" / "example_own_robot.py"


@pytest.fixture(scope="module")
def mujoco_leg():
    from unilm_nav.eval.episodes import EpisodeSettings, regenerate
    from unilm_nav.eval.splits import get_split

    spec = next(s for s in get_split("smoke") if s.robot == "stretch" and s.kind == "pick")
    return regenerate(spec, EpisodeSettings(image_scale=0.5)).legs[0]


def _answers(path: Path, labels, copies: int = 1) -> str:
    """The labels as recorded model answers (qwen3-vl points), ``copies`` of each stage."""
    pose = labels.base_pose
    rows = [{"_meta": {"grammar": labels.point_format}}]
    for _ in range(copies):
        rows += [
            {"stage": "view_selection", "text": json.dumps({"ID": labels.view.best_view})},
            {"stage": "affordance", "text": labels.answer_text},
            {
                "stage": "base_pose",
                "text": json.dumps(
                    {
                        "x": pose.pose_local[0],
                        "y": pose.pose_local[1],
                        "arm_reach": pose.arm_reach,
                        "arm_lift": pose.arm_lift,
                    }
                ),
            },
        ]
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return str(path)


def _views(episode, **changes) -> list[View]:
    """The episode's arrays as a user holds them: K as a 3x3 matrix, poses as lists, stamps as (sec, nanosec)."""
    views = [
        View(
            o.rgb.copy(),
            o.depth.copy(),
            o.intrinsics.matrix,
            o.T_world_cam.copy(),
            list(o.base_pose),
            stamp=(1_700_000_000, 200_000_000 * k),
        )
        for k, o in enumerate(episode.observations)
    ]
    return [dataclasses.replace(v, **changes) for v in views]


def test_the_public_names_come_from_one_place():
    assert set(unilm_nav.__all__) >= {
        "Navigator",
        "View",
        "make_episode",
        "Task",
        "NavGoal",
        "PipelineResult",
    }
    assert unilm_nav.__all__ == sorted(unilm_nav._EXPORTS)
    assert all(getattr(unilm_nav, name) is not None for name in unilm_nav.__all__)
    with pytest.raises(AttributeError, match="public names: "):
        unilm_nav.Pipeline  # noqa: B018 - private by convention: not re-exported


def test_the_api_gives_the_pipelines_result_and_a_stamped_goal(tmp_path, mujoco_leg):
    source, labels = mujoco_leg.episode, mujoco_leg.labels
    episode = make_episode(source.task, "stretch", _views(source), world_frame="map", episode_id="leg")
    assert all(
        np.array_equal(a.depth, b.depth) and np.allclose(a.T_world_cam, b.T_world_cam)
        for a, b in zip(episode.observations, source.observations)
    )
    with Navigator.load(backend="replay", answers=_answers(tmp_path / "a.jsonl", labels)) as navigator:
        result = navigator.run(episode)
    direct = Pipeline(
        create_backend("replay", BackendConfig(answers=_answers(tmp_path / "b.jsonl", labels))),
        get_preset("default"),
    ).run(source)
    assert result.ok, result.failure
    for name in (
        "selected_view",
        "affordance_pixel",
        "target_base",
        "target_world",
        "local_pose",
        "world_pose",
        "arm_reach",
        "arm_lift",
    ):
        assert getattr(result, name) == getattr(direct, name), name
    assert result.world_pose == pytest.approx(labels.base_pose.pose_world, abs=1e-6)
    goal = result.nav_goal()
    assert (goal.frame_id, goal.stamp) == ("map", Stamp(1_700_000_000, 800_000_000))  # view 4, the newest
    assert (goal.x, goal.y, goal.yaw) == result.world_pose and goal.arm_reach == result.arm_reach
    assert result.to_dict()["nav_goal"] == goal.to_dict()


def test_millimetre_depth_gives_the_same_goal(tmp_path, mujoco_leg):
    source, labels = mujoco_leg.episode, mujoco_leg.labels
    views = [dataclasses.replace(v, depth=np.round(v.depth * 1000).astype(np.uint16)) for v in _views(source)]
    episode = make_episode(source.task, "stretch", views)
    assert np.abs(episode.observations[0].depth - source.observations[0].depth).max() <= 0.0005 + 1e-6
    result = Navigator.load(backend="replay", answers=_answers(tmp_path / "a.jsonl", labels)).run(episode)
    assert result.world_pose == pytest.approx(labels.base_pose.pose_world, abs=2e-3)
    assert result.nav_goal().frame_id == "map"


def test_a_batch_keeps_order_frames_and_stamps(tmp_path, mujoco_leg):
    source, labels = mujoco_leg.episode, mujoco_leg.labels
    first = make_episode(source.task, "stretch", _views(source), episode_id="a")
    second = make_episode(
        source.task, "stretch", _views(source, stamp=None), world_frame="odom", episode_id="b"
    )
    navigator = Navigator.load(backend="replay", answers=_answers(tmp_path / "a.jsonl", labels, copies=2))
    results = navigator.run_batch([first, second])
    assert [r.episode_id for r in results] == ["a", "b"]
    assert results[0].world_pose == results[1].world_pose
    assert results[0].nav_goal().frame_id == "map" and results[1].nav_goal().frame_id == "odom"
    assert results[1].nav_goal().stamp == Stamp(0, 0)  # no stamps: tf2's "latest"
    with pytest.raises(EpisodeError, match=r"episodes\[1\]"):
        navigator.run_batch([first, "not an episode"])


def _translated(T, offset):
    T = np.array(T, dtype=np.float64)
    T[:3, 3] += offset
    return T


def _rotated_about_z(T, angle):
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    return R @ np.array(T, dtype=np.float64)


# (what is changed in view 2, the field named, text the refusal must carry)
REFUSALS = [
    (lambda v: {"rgb": v.rgb.astype(np.float32)}, "views[2].rgb", "uint8"),
    (lambda v: {"rgb": np.dstack([v.rgb, v.rgb[..., :1]])}, "views[2].rgb", "drop the alpha"),
    (lambda v: {"depth": v.depth * 1000}, "views[2].depth", "millimetres"),
    (lambda v: {"depth": v.depth.astype(np.uint16)}, "views[2].depth", "looks like metres"),
    (lambda v: {"depth": v.depth.astype(np.int32)}, "views[2].depth", "dtype int32"),
    (lambda v: {"depth": v.depth[:, :-1]}, "views[2].depth", "but the rgb is 240x320"),
    (lambda v: {"depth": -v.depth}, "views[2].depth", "negative"),
    (lambda v: {"intrinsics": np.where(np.eye(3) == 1, np.nan, v.intrinsics)}, "views[2].intrinsics", "NaN"),
    (
        lambda v: {"intrinsics": v.intrinsics * np.array([[2], [2], [1]])},
        "views[2].intrinsics",
        "another resolution",
    ),
    (
        lambda v: {
            "intrinsics": {"fx": 300.0, "fy": 300.0, "cx": 240.0, "cy": 320.0, "width": 480, "height": 640}
        },
        "views[2].intrinsics",
        "does not match the image 240x320",
    ),
    (
        lambda v: {"intrinsics": v.intrinsics + np.array([[0, 3.0, 0], [0, 0, 0], [0, 0, 0]])},
        "views[2].intrinsics",
        "no skew",
    ),
    (
        lambda v: {"T_world_cam": np.where(np.eye(4) == 1, np.inf, v.T_world_cam)},
        "views[2].T_world_cam",
        "NaN or inf",
    ),
    (
        lambda v: {"T_world_cam": np.diag([1.0, 1.0, 2.0, 1.0]) @ v.T_world_cam},
        "views[2].T_world_cam",
        "not orthonormal",
    ),
    (
        lambda v: {"T_world_cam": _translated(v.T_world_cam, (50.0, 0.0, 0.0))},
        "views[2].T_world_cam",
        "is 50.000 m",
    ),
    (
        lambda v: {"T_world_cam": _translated(v.T_world_cam, (0.0, 0.0, 0.2))},
        "views[2].T_world_cam",
        "z +0.200",
    ),
    (
        lambda v: {"base_pose": [v.base_pose[0], v.base_pose[1], v.base_pose[2] + 0.5]},
        "views[2].T_world_cam",
        "0.500 rad",
    ),
    (
        lambda v: {"base_pose": [v.base_pose[0], float("nan"), v.base_pose[2]]},
        "views[2].base_pose",
        "3 finite numbers",
    ),
    (
        lambda v: {"stamp": 1.0},
        "views[2].stamp",
        "before view 1's 1700000000.200000000 s; views go oldest first",
    ),
    (lambda v: {"stamp": float("inf")}, "views[2].stamp", "finite seconds"),
]


@pytest.mark.parametrize("change, field, text", REFUSALS)
def test_bad_arrays_are_refused_naming_the_view_field_and_numbers(mujoco_leg, change, field, text):
    views = _views(mujoco_leg.episode)
    views[2] = dataclasses.replace(views[2], **change(views[2]))
    with pytest.raises(EpisodeError) as error:
        make_episode(mujoco_leg.episode.task, "stretch", views)
    assert error.value.field == field and text in error.value.problem, str(error.value)


def test_the_mount_check_states_its_tolerance_and_can_be_widened(mujoco_leg):
    views = _views(mujoco_leg.episode)
    views[0] = dataclasses.replace(views[0], T_world_cam=_translated(views[0].T_world_cam, (0.0, 0.08, 0.0)))
    make_episode(mujoco_leg.episode.task, "stretch", views)  # 8 cm: inside the default 0.10 m
    views[0] = dataclasses.replace(views[0], T_world_cam=_rotated_about_z(views[0].T_world_cam, 0.0))
    views[1] = dataclasses.replace(views[1], T_world_cam=_translated(views[1].T_world_cam, (0.3, 0.0, 0.0)))
    with pytest.raises(EpisodeError, match=r"tolerance 0.1 m, 0.15 rad"):
        make_episode(mujoco_leg.episode.task, "stretch", views)
    make_episode(mujoco_leg.episode.task, "stretch", views, tolerances=Tolerances(camera_position_m=0.5))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"robot": "strech"}, "robot"),
        ({"world_frame": "/map"}, "world_frame"),
        ({"views": []}, "views"),
        ({"task": "pick the mug"}, "task"),
    ],
)
def test_bad_episode_arguments_are_refused(mujoco_leg, kwargs, field):
    arguments = {
        "task": mujoco_leg.episode.task,
        "robot": "stretch",
        "views": _views(mujoco_leg.episode),
        **kwargs,
    }
    with pytest.raises(EpisodeError) as error:
        make_episode(**arguments)
    assert error.value.field == field
    if field == "robot":
        assert "Did you mean 'stretch'" in str(error.value)


def test_a_missing_stamp_is_refused(mujoco_leg):
    views = _views(mujoco_leg.episode)
    views[1] = dataclasses.replace(views[1], stamp=None)
    with pytest.raises(EpisodeError, match="view 1 has none"):
        make_episode(mujoco_leg.episode.task, "stretch", views)


# -- the example script ---------------------------------------------------------------------------
def _npz(path: Path, episode, depth_mm: bool = False) -> Path:
    obs = episode.observations
    depth = np.stack([o.depth for o in obs])
    np.savez(
        path,
        rgb=np.stack([o.rgb for o in obs]),
        depth=np.round(depth * 1000).astype(np.uint16) if depth_mm else depth,
        K=obs[0].intrinsics.matrix,
        T_world_cam=np.stack([o.T_world_cam for o in obs]),
        base_pose=np.array([o.base_pose for o in obs]),
        stamps=12.0 + 0.5 * np.arange(len(obs)),
    )
    return path


def _example(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, timeout=300, cwd=ROOT
    )


def test_the_example_script_sends_the_labelled_goal(tmp_path, mujoco_leg):
    task: Task = mujoco_leg.episode.task
    views = _npz(tmp_path / "views.npz", mujoco_leg.episode, depth_mm=True)
    run = _example(
        str(views),
        "--task",
        task.kind,
        "--object",
        task.object_name,
        "--receptacle",
        task.receptacle_name,
        "--backend",
        "replay",
        "--answers",
        _answers(tmp_path / "a.jsonl", mujoco_leg.labels),
        "--json",
    )
    assert run.returncode == 0, run.stderr
    goal = json.loads(run.stdout)
    header, pose = goal["pose_stamped"]["header"], goal["pose_stamped"]["pose"]
    assert header == {"stamp": {"sec": 14, "nanosec": 0}, "frame_id": "map"}
    label = mujoco_leg.labels.base_pose
    assert (pose["position"]["x"], pose["position"]["y"]) == pytest.approx(label.pose_world[:2], abs=2e-3)
    assert goal["arm_lift"] == pytest.approx(label.arm_lift)


def test_the_example_script_runs_the_embedded_model(tmp_path, mujoco_leg):
    """The real default checkpoint (transformers, CPU) on the real arrays: a goal in the map frame."""
    import yaml

    task = mujoco_leg.episode.task
    views = _npz(tmp_path / "views.npz", mujoco_leg.episode)
    run = _example(
        str(views),
        "--task",
        task.kind,
        "--object",
        task.object_name,
        "--receptacle",
        task.receptacle_name,
        "--preset",
        "zoom_snap_repair",
        "--backend",
        "transformers-pointer",
    )
    assert run.returncode in (0, 3), run.stderr
    if run.returncode == 0:
        message = yaml.safe_load(run.stdout)
        assert message["header"]["frame_id"] == "map" and message["header"]["stamp"] == {
            "sec": 14,
            "nanosec": 0,
        }
        q = message["pose"]["orientation"]
        assert math.isclose(q["z"] ** 2 + q["w"] ** 2, 1.0) and q["x"] == q["y"] == 0.0
    else:
        assert run.stdout == "" and run.stderr.startswith("example_own_robot: no goal: ")


def test_the_example_script_refuses_bad_input_in_one_line(tmp_path, mujoco_leg):
    path = tmp_path / "bad.npz"
    np.savez(path, rgb=np.zeros((2, 4, 4, 3), np.uint8))
    run = _example(str(path), "--task", "pick", "--object", "mug", "--receptacle", "table")
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.strip().count("\n") == 0 and "lacks depth, K, T_world_cam, base_pose" in run.stderr
    views = _npz(tmp_path / "views.npz", mujoco_leg.episode)
    run = _example(
        str(views),
        "--task",
        "pick",
        "--object",
        "mug",
        "--receptacle",
        "table",
        "--robot",
        "b2z1",
        "--backend",
        "replay",
        "--answers",
        str(tmp_path / "none.jsonl"),
    )
    assert run.returncode == 2 and "views[0]" in run.stderr and "b2z1's camera mount" in run.stderr
