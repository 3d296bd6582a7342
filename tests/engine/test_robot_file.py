"""Robots from a file (engine/robot_file.py): the shipped files, a user's robot through the pipeline
and IK, the episode's reference to a file robot, the refusals, and the prompt's camera description."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unilm_nav.engine import prompts
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.episode import EpisodeError, Observation, Task, load_episode, save_episode
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.geometry.ik import solve_position_ik
from unilm_nav.engine.geometry.serial_arm import forward_kinematics
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import get_preset
from unilm_nav.engine.robot_file import RobotFileError, load_robot_file
from unilm_nav.engine.robots import ROBOT_FILES, get_robot
from unilm_nav.engine.synthetic_episode import make_episode

GOLDEN = json.loads((Path(__file__).parent / "base_pose_prompts_v2.json").read_text())
Z1_LIMITS = (
    (-2.61799, 2.61799),
    (0.0, 2.96706),
    (-2.87979, 0.0),
    (-1.51844, 1.51844),
    (-1.3439, 1.3439),
    (-2.79253, 2.79253),
)
Z1_ORIGINS = ((0.0, 0.0, 0.0585), (0.0, 0.0, 0.045), (-0.35, 0.0, 0.0), (0.218, 0.0, 0.057), (0.07, 0.0, 0.0))
Z1_ORIGINS += ((0.0492, 0.0, 0.0),)
Z1_AXES = ((0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 0))


# --- the shipped robots: the files are the source, these are the values they must give ---------------


def test_stretch_file_gives_the_values_written_here():
    r = get_robot("stretch")
    assert (r.name, r.footprint_length, r.footprint_width, r.agent_radius, r.body_height) == (
        "stretch",
        0.34,
        0.33,
        0.3,
        0.25,
    )
    assert r.title.startswith("Hello Robot Stretch as in HomeRobot OVMM")
    c = r.camera
    assert (c.position, c.yaw, c.tilt, c.width, c.height) == ((0.0, 0.0, 1.31), 0.0, -math.pi / 6, 480, 640)
    assert c.fovy == 2.0 * math.atan(640 / 480 * math.tan(math.radians(42.0) / 2))
    a = r.arm
    assert (a.kind, a.mount_angle, a.shoulder, a.min_reach, a.max_reach, a.gripper_offset) == (
        "telescoping",
        -math.pi / 2,
        (0.0, -0.15, 0.0),
        0.235,
        0.52 + 0.235,
        0.235,
    )
    assert (a.lift_range, a.extension_range, a.serial, a.home_q) == ((0.0, 1.1), (0.0, 0.52), None, ())


def test_b2z1_file_gives_the_values_written_here():
    r = get_robot("b2z1")
    assert (r.name, r.footprint_length, r.footprint_width, r.agent_radius, r.body_height) == (
        "b2z1",
        1.10,
        0.45,
        0.6,
        0.60,
    )
    c = r.camera
    assert (c.position, c.yaw, c.tilt, c.width, c.height) == (
        (0.50, 0.0, 0.70),
        0.0,
        -math.radians(20.0),
        640,
        480,
    )
    assert c.fovy == 2.0 * math.atan(480 / 640 * math.tan(math.radians(69.0) / 2))
    a, s = r.arm, r.arm.serial
    assert (a.kind, a.mount_angle, a.min_reach, a.max_reach, a.gripper_offset) == (
        "serial",
        0.0,
        0.25,
        0.83,
        0.14,
    )
    assert a.shoulder == (0.2, 0.0, 0.6 + 0.0585 + 0.045)
    assert (a.lift_range, a.extension_range) == (None, None)
    assert a.home_q == (0.0, 0.785, -0.261, -0.523, 0.0, 0.0)
    assert (s.mount_xyz, s.mount_yaw, s.tool_offset) == ((0.20, 0.0, 0.60), 0.0, (0.14, 0.0, 0.0))
    assert s.joint_names == tuple(f"joint{i}" for i in range(1, 7))
    assert tuple((j.lower, j.upper) for j in s.joints) == Z1_LIMITS
    assert tuple(j.origin_xyz for j in s.joints) == Z1_ORIGINS
    assert tuple(j.axis for j in s.joints) == tuple(tuple(float(v) for v in ax) for ax in Z1_AXES)


@pytest.mark.parametrize("name", ["stretch", "b2z1"])
def test_registry_and_path_give_the_same_robot(name):
    assert (
        get_robot(name)
        == get_robot(ROBOT_FILES / f"{name}.toml")
        == load_robot_file(ROBOT_FILES / f"{name}.toml")
    )


# --- the prompt's camera: the episode's, and byte-identical for the standard robots' own camera -------


def _pose_prompt(robot_name: str, kind: str, view=None, robot=None) -> str:
    task = Task(
        kind, "cup", "table", "place the cup on the table, in front of the monitor" if kind == "place" else ""
    )
    robot = robot or get_robot(robot_name)
    return prompts.base_pose_prompt(task, robot, (1.2, -0.3, 0.8), get_format("base-pose"), view=view)


@pytest.mark.parametrize("key", sorted(GOLDEN))
def test_prompt_text_is_unchanged_for_benchmark_like_episodes(key):
    """Views taken by the robot's own camera (as the benchmark's are) give the PROMPT_VERSION 2 text."""
    robot_name, kind = key.split("/")
    episode = make_episode(robot_name, kind)
    assert prompts.PROMPT_VERSION == "2"
    assert _pose_prompt(robot_name, kind) == GOLDEN[key]
    for view in episode.observations:
        assert _pose_prompt(robot_name, kind, view) == GOLDEN[key]
    # calibration noise (2 mm, 2 mrad) does not change the text either
    obs = episode.observations[0]
    noisy = obs.T_world_cam.copy()
    noisy[:3, 3] += 0.002
    turn = 0.002
    noisy[:3, :3] = noisy[:3, :3] @ np.array(
        [[1, 0, 0], [0, math.cos(turn), -math.sin(turn)], [0, math.sin(turn), math.cos(turn)]]
    )
    view = Observation(obs.rgb, obs.depth, obs.intrinsics, noisy, obs.base_pose)
    assert _pose_prompt(robot_name, kind, view) == GOLDEN[key]


def test_prompt_describes_the_camera_the_view_has(tmp_path):
    """A Stretch episode whose frames come from a 640 x 480 camera 1.0 m up, tilted 10 deg down."""
    robot = get_robot("stretch")
    other = _write(
        tmp_path / "cam.toml",
        _doc("stretch", camera={"height_m": 1.0, "width_px": 640, "height_px": 480, "pitch_deg": -10.0}),
    )
    view = make_episode(str(other)).observations[2]
    text = _pose_prompt("stretch", "pick", view, robot)
    assert "Camera 1 m above the floor" in text and "image 640 x 480 px" in text
    assert "tilted 0.175 rad down" in text and "1.31 m" not in text and "480 x 640" not in text
    assert text == _pose_prompt("stretch", "pick", robot=get_robot(other)).replace(
        get_robot(other).title, robot.title
    )


# --- a user's robot from a file ---------------------------------------------------------------------


def _doc(base: str, camera: dict | None = None, arm: dict | None = None, **top) -> dict:
    """A robot file's contents: a shipped robot's, with some fields replaced."""
    import tomllib

    doc = tomllib.loads((ROBOT_FILES / f"{base}.toml").read_text())
    doc["name"] = "my_robot"
    doc["camera"].update(camera or {})
    doc["arm"].update(arm or {})
    doc.update(top)
    return doc


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):  # a TOML basic string: quote, backslash and control characters (DEL too) escaped
        return (
            '"'
            + "".join(f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F or c in '"\\' else c for c in v)
            + '"'
        )
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return repr(v)


def _write(path: Path, doc: dict) -> Path:
    """``doc`` as TOML (top-level scalars, then tables, then their sub-tables)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines, tables = [], []
    for key, value in doc.items():
        (tables if isinstance(value, dict) else lines).append((key, value))
    out = [f"{k} = {_toml_value(v)}" for k, v in lines]
    for name, table in tables:
        out.append(f"[{name}]")
        subs = [(k, v) for k, v in table.items() if isinstance(v, dict)]
        out += [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
        for k, v in subs:
            out.append(f"[{name}.{k}]")
            out += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    path.write_text("\n".join(out) + "\n")
    return path


def _replay(tmp_path, pose):
    path = tmp_path / "answers.jsonl"
    rows = [{"_meta": {"grammar": "qwen3-vl"}}] + [
        {"stage": "view_selection", "text": '{"ID": 3}'},
        {"stage": "affordance", "text": '[{"point_2d": [500, 600], "label": "cup"}]'},
        {"stage": "base_pose", "text": json.dumps(pose)},
    ]
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return create_backend("replay", BackendConfig(answers=str(path)))


def test_a_file_robot_runs_the_pipeline_from_a_saved_episode(tmp_path):
    """A telescoping robot of the user's own, in an episode folder: saved, loaded, run with recorded answers."""
    robot_path = _write(
        tmp_path / "mine" / "my_robot.toml",
        _doc(
            "stretch",
            camera={"height_m": 1.1, "x_m": 0.05},
            arm={"manipulation_direction_deg": 90.0, "shoulder_m": [0.0, 0.12, 0.0]},
        ),
    )
    episode = make_episode(str(robot_path), "pick")
    folder = save_episode(episode, tmp_path / "E")
    manifest = json.loads((folder / "episode.json").read_text())
    assert manifest["robot"] == "robot/my_robot.toml" and (folder / "robot" / "my_robot.toml").is_file()
    loaded = load_episode(folder)
    assert loaded.robot_config == get_robot(robot_path)
    assert loaded.robot_config.arm.mount_angle == math.pi / 2
    pose = {"x": 0.3, "y": -0.6, "theta": 0.2, "arm_reach": 0.5, "arm_lift": 0.9}
    backend = _replay(tmp_path, pose)
    result = Pipeline(backend, get_preset("default")).run(loaded)
    assert result.ok, result.failure
    base_pose_prompt = next(r.text for r in backend.calls if r.stage == "base_pose")
    assert "Camera 1.1 m above the floor at x = 0.05 m" in base_pose_prompt
    assert "The arm extends along 1.571 rad in the base frame" in base_pose_prompt
    # the heading turns the arm's side (+y, left) to the target
    target = np.asarray(result.target_base)
    heading = math.atan2(target[1] - pose["y"], target[0] - pose["x"]) - math.pi / 2
    assert result.local_pose[2] == pytest.approx(math.atan2(math.sin(heading), math.cos(heading)), abs=1e-9)


def test_a_serial_arm_from_the_users_urdf_solves_real_ik(tmp_path):
    """A Z1 with a longer upper arm (0.45 m), mounted 0.1 m higher, from the user's own URDF."""
    pin = pytest.importorskip("pinocchio")
    folder = tmp_path / "robot"
    (folder / "urdf").mkdir(parents=True)
    urdf = (ROBOT_FILES / "z1.urdf").read_text().replace('xyz="-0.35 0 0"', 'xyz="-0.45 0 0"')
    (folder / "urdf" / "arm.urdf").write_text(urdf)
    path = _write(
        folder / "arm_robot.toml",
        _doc("b2z1", arm={"urdf": "urdf/arm.urdf", "mount_m": [0.2, 0.0, 0.7], "max_reach_m": 0.93}),
    )
    robot = load_robot_file(path)
    serial = robot.arm.serial
    assert serial.joints[2].origin_xyz == (-0.45, 0.0, 0.0)
    assert robot.arm.shoulder == pytest.approx((0.2, 0.0, 0.8035))
    model = pin.buildModelFromUrdf(str(folder / "urdf" / "arm.urdf"))
    q = np.array([0.3, 0.9, -1.2, 0.4, -0.2, 0.5])
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    tip = data.oMi[model.njoints - 1].act(np.array(serial.tool_offset)) + np.array(serial.mount_xyz)
    assert forward_kinematics(serial, q) == pytest.approx(tip, abs=1e-12)
    target = robot.reach_point(0.75, height=0.9)
    solution = solve_position_ik(robot, target)
    assert solution.success, solution.message
    assert forward_kinematics(serial, solution.q[1:]) == pytest.approx(target, abs=0.005)
    assert np.all(np.array(solution.q[1:]) >= serial.lower) and np.all(
        np.array(solution.q[1:]) <= serial.upper
    )
    # the same robot, copied into an episode with its URDF, loads back equal
    episode = make_episode(str(path), "pick")
    saved = save_episode(episode, tmp_path / "E")
    assert (saved / "robot" / "urdf" / "arm.urdf").read_text() == urdf
    assert load_episode(saved).robot_config == robot


def test_joint_limit_overrides_narrow_the_urdfs_and_ik_keeps_to_them(tmp_path):
    """``[arm.joint_limits_rad]``: the two yaw joints (joint1 at the base, joint5 at the wrist) narrowed
    to [-0.2, 0.2] rad. A point the Z1 reaches with joint1 at 1 rad is then out of reach of the arm
    alone, the closest solution keeps to the new ranges, and the robot still reaches it by turning its
    base; a point within the ranges is solved as before; the rest of the robot is unchanged."""
    full = get_robot("b2z1")
    path = _serial_folder(tmp_path, joint_limits_rad={"joint1": [-0.2, 0.2], "joint5": [-0.2, 0.2]})
    robot = load_robot_file(path)
    serial = robot.arm.serial
    assert [(j.lower, j.upper) for j in serial.joints] == [
        (-0.2, 0.2),
        *Z1_LIMITS[1:4],
        (-0.2, 0.2),
        Z1_LIMITS[5],
    ]
    assert serial.joint_names == full.arm.serial.joint_names and robot.arm.shoulder == full.arm.shoulder
    turned = forward_kinematics(full.arm.serial, np.array([1.0, *full.arm.home_q[1:]]))
    assert solve_position_ik(full, turned).q[1] == pytest.approx(1.0, abs=1e-6)
    narrowed = solve_position_ik(robot, turned)
    assert not narrowed.success and narrowed.error_m > 0.05, narrowed
    q = np.array(narrowed.q[1:])  # narrowed.q[0] is base_yaw
    assert np.all(q >= serial.lower) and np.all(q <= serial.upper) and abs(q[0]) == pytest.approx(0.2)
    assert solve_position_ik(robot, turned, rotate_base=True).success
    ahead = forward_kinematics(full.arm.serial, np.array([0.1, *full.arm.home_q[1:]]))
    assert solve_position_ik(robot, ahead).success
    # an override may reach exactly the URDF's own limits: then nothing changes
    same = load_robot_file(_serial_folder(tmp_path, joint_limits_rad={"joint2": list(Z1_LIMITS[1])}))
    assert same.arm == full.arm


# --- refusals: typed, naming the file and the field ---------------------------------------------------


@pytest.mark.parametrize(
    "change, field, words",
    [
        ({"camera": {"heigth_m": 1.2}}, "camera.heigth_m", "did you mean 'height_m'"),
        ({"camera": {"height_m": "1.2"}}, "camera.height_m", "must be a number in m above the floor"),
        ({"camera": {"height_m": -1.0}}, "camera.height_m", "got -1"),
        ({"camera": {"pitch_deg": 120.0}}, "camera.pitch_deg", "from -90 to 90 degrees"),
        ({"camera": {"width_px": 640.5}}, "camera.width_px", "whole number of pixels"),
        ({"camera": {"vertical_fov_deg": 50.0}}, "camera.horizontal_fov_deg", "exactly one of"),
        ({"camera": {"horizontal_fov_deg": float("nan")}}, "camera.horizontal_fov_deg", "got nan"),
        ({"arm": {"kind": "telescopic"}}, "arm.kind", "did you mean 'telescoping'"),
        ({"arm": {"max_reach_m": 0.1}}, "arm.max_reach_m", "must exceed min_reach_m"),
        ({"arm": {"lift_range_m": [1.1, 0.0]}}, "arm.lift_range_m", "lower < upper"),
        ({"arm": {"shoulder_m": [0.0, 0.1]}}, "arm.shoulder_m", "list of 3 numbers"),
        ({"arm": {"urdf": "z1.urdf"}}, "arm.urdf", "is not a key of a telescoping arm"),
        (
            {"arm": {"joint_limits_rad": {"lift": [0.0, 1.0]}}},
            "arm.joint_limits_rad",
            "is not a key of a telescoping arm",
        ),
        ({"base": {"agent_radius_m": 0}}, "base.agent_radius_m", "over 0 up to"),
        ({"format_version": 2}, "format_version", "expected 1"),
        ({"name": "my robot!"}, "name", "letters, digits"),
        ({"colour": "red"}, "colour", "unknown key"),
    ],
)
def test_a_bad_field_is_named(tmp_path, change, field, words):
    doc = _doc("stretch")
    for key, value in change.items():
        if isinstance(value, dict):
            doc[key].update(value)
        else:
            doc[key] = value
    path = _write(tmp_path / "bad.toml", doc)
    with pytest.raises(RobotFileError) as info:
        load_robot_file(path)
    assert info.value.field == field and words in str(info.value)
    assert str(info.value).startswith(f"{path}: {field}: ")
    with pytest.raises(RobotFileError):  # the same through get_robot
        get_robot(str(path))


def _serial_folder(tmp_path, urdf_text=None, **arm) -> Path:
    folder = tmp_path / "r"
    folder.mkdir(exist_ok=True)
    (folder / "z1.urdf").write_text(urdf_text or (ROBOT_FILES / "z1.urdf").read_text())
    return _write(folder / "r.toml", _doc("b2z1", arm=arm))


@pytest.mark.parametrize(
    "arm, urdf_edit, words",
    [
        ({"urdf": "../z1.urdf"}, None, "must be a path inside the robot file's folder"),
        ({"urdf": "/etc/hosts"}, None, "must be a path inside the robot file's folder"),
        ({"urdf": "missing.urdf"}, None, "does not exist"),
        (
            {},
            (
                'rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0"',
                'rpy="0 0.3 0"/><axis xyz="0 1 0"/><limit lower="0"',
            ),
            "rotated origin",
        ),
        (
            {},
            ('type="revolute"><parent link="link05"', 'type="prismatic"><parent link="link05"'),
            "only revolute",
        ),
        ({}, ("<robot", "<robbot"), "is not a URDF Pinocchio can read"),
        ({"home_q_rad": [0.0, -0.5, 0.0, 0.0, 0.0, 0.0]}, None, "joint2 = -0.5 rad is outside its limits"),
        ({"home_q_rad": [0.0, 0.5]}, None, "list of 6 numbers"),
        ({"shoulder_joint": "joint9"}, None, "is not one of joint1"),
        ({"lift_range_m": [0.0, 1.0]}, None, "is not a key of a serial arm"),
        (
            {"joint_limits_rad": {"joint9": [0.0, 1.0]}},
            None,
            "arm.joint_limits_rad.joint9: is not a joint of the arm's URDF",
        ),
        (
            {"joint_limits_rad": {"joint2": [-0.5, 1.0]}},
            None,
            "arm.joint_limits_rad.joint2: [-0.5, 1] rad reaches outside the URDF's limits [0, 2.96706] rad; "
            "an override may only narrow them",
        ),
        (
            {"joint_limits_rad": {"joint1": [0.5, -0.5]}},
            None,
            "arm.joint_limits_rad.joint1: must be [lower, upper]",
        ),
        (
            {"joint_limits_rad": {"joint1": 0.5}},
            None,
            "arm.joint_limits_rad.joint1: must be a list of 2 numbers",
        ),
        (
            {"joint_limits_rad": {"joint1": [-0.5, "1"]}},
            None,
            "arm.joint_limits_rad.joint1[1]: must be a number",
        ),
        ({"joint_limits_rad": [-1.0, 1.0]}, None, "arm.joint_limits_rad: must be a table"),
        (
            {
                "joint_limits_rad": {"joint1": [-0.1, 0.1]},
                "home_q_rad": [0.3, 0.785, -0.261, -0.523, 0.0, 0.0],
            },
            None,
            "arm.home_q_rad: joint1 = 0.3 rad is outside its limits [-0.1, 0.1] rad",
        ),
    ],
)
def test_a_bad_serial_arm_is_named(tmp_path, arm, urdf_edit, words):
    text = (ROBOT_FILES / "z1.urdf").read_text()
    if urdf_edit:
        assert urdf_edit[0] in text
        text = text.replace(urdf_edit[0], urdf_edit[1], 1)
    (tmp_path / "z1.urdf").write_text(text)  # a URDF beside the folder, which must not be read
    path = _serial_folder(tmp_path, text, **arm)
    with pytest.raises(RobotFileError) as info:
        load_robot_file(path)
    assert words in str(info.value) and str(info.value).startswith(f"{path}: arm.")


def test_a_file_that_is_not_toml_is_named(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text("name = \n")
    with pytest.raises(RobotFileError, match=r"x\.toml: file: is not valid TOML"):
        load_robot_file(path)
    with pytest.raises(RobotFileError, match="does not exist"):
        get_robot(tmp_path / "none.toml")


def test_an_episode_robot_outside_its_folder_is_refused(tmp_path):
    folder = save_episode(make_episode("stretch"), tmp_path / "E")
    shutil.copyfile(ROBOT_FILES / "stretch.toml", tmp_path / "outside.toml")
    manifest = json.loads((folder / "episode.json").read_text())
    manifest["robot"] = "../outside.toml"
    (folder / "episode.json").write_text(json.dumps(manifest))
    with pytest.raises(EpisodeError, match=r"robot: .*must be a robot file inside the episode folder"):
        load_episode(folder)


_NUMERIC = [
    ("base", "footprint_length_m"),
    ("base", "agent_radius_m"),
    ("camera", "height_m"),
    ("camera", "pitch_deg"),
    ("camera", "width_px"),
    ("camera", "horizontal_fov_deg"),
    ("arm", "min_reach_m"),
    ("arm", "max_reach_m"),
    ("arm", "gripper_offset_m"),
    ("arm", "manipulation_direction_deg"),
]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    field=st.sampled_from(_NUMERIC),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(10**6), 10**6),
        st.booleans(),
        st.text(max_size=5),
        st.lists(st.floats(-5, 5), max_size=3),
    ),
)
def test_any_value_loads_or_names_its_field(tmp_path, field, value):
    """Whatever a numeric field holds, the loader gives a robot or a RobotFileError naming that field."""
    table, key = field
    doc = _doc("stretch")
    doc[table][key] = value
    path = _write(tmp_path / "h.toml", doc)
    try:
        robot = load_robot_file(path)
    except RobotFileError as exc:
        assert exc.field in (f"{table}.{key}", "arm.max_reach_m", "camera.horizontal_fov_deg"), exc
        assert str(exc).startswith(f"{path}: {exc.field}: ")
    else:
        assert robot.arm.min_reach < robot.arm.max_reach and robot.camera.height > 0
        assert 0 < robot.camera.fovy < math.pi
        robot.describe()
