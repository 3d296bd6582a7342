"""Robot files on the data generator's command lines (issue 26): ``gen``, ``episode`` and
``data_gen.bench`` take a registered name or a robot file's path; the records of a file robot name its
copy inside the dataset folder and reload from there; refusals are one line with exit status 2.

Real MuJoCo scenes and real TOML files written in ``tmp_path``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from unilm_nav.data_gen.dataset_robot import (
    DatasetRobotError,
    gen_robot,
    load_dataset_robot,
    robot_reference,
)
from unilm_nav.engine.cli import main
from unilm_nav.engine.robots import ARM_KINDS, ROBOT_FILES, SerialArmKind, get_robot

pytest.importorskip("mujoco")
# the settings of the session's ``scene_records`` (tests/conftest.py), as command-line flags
TINY = ["--scenes", "3", "--seed", "7", "--shard-size", "2", "--image-scale", "0.2", "--no-progress"]


def _renamed_copy(folder: Path, shipped: str, name: str) -> Path:
    """A shipped robot file copied into ``folder`` under another robot name (and its URDF beside it)."""
    folder.mkdir(parents=True, exist_ok=True)
    text = (ROBOT_FILES / f"{shipped}.toml").read_text()
    assert f'name = "{shipped}"' in text
    path = folder / f"{name}.toml"
    path.write_text(text.replace(f'name = "{shipped}"', f'name = "{name}"'))
    if shipped == "b2z1":
        shutil.copyfile(ROBOT_FILES / "z1.urdf", folder / "z1.urdf")
    return path


def _table(out: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((out / "data").rglob("*.parquet"))
    assert files, f"no record files in {out}"
    return pa.concat_tables([pq.read_table(f) for f in files])


@pytest.fixture(scope="module")
def file_dataset(tmp_path_factory):
    """``unilm-nav gen --robot robots/my_stretch.toml``: stretch.toml copied, renamed ``my_stretch``."""
    root = tmp_path_factory.mktemp("robot_file_gen")
    robot = _renamed_copy(root / "robots", "stretch", "my_stretch")
    out = root / "out"
    assert main(["gen", "--out", str(out), "--robot", str(robot), *TINY]) == 0
    return robot, out


def test_a_copied_stretch_file_gives_stretchs_records_but_the_robot_column(file_dataset, scene_records):
    """Same bytes in every column but ``robot``: the robot name appears in no prompt, label or answer,
    so a robot file equal to stretch's labels exactly as ``--robot stretch``; ``robot`` names the copy."""
    robot, out = file_dataset
    by_file, by_name = _table(out), _table(Path(scene_records))
    assert by_file.num_rows == by_name.num_rows > 0
    assert set(by_name.column("robot").to_pylist()) == {"stretch"}
    assert set(by_file.column("robot").to_pylist()) == {"robot/my_stretch.toml"}
    assert by_file.drop(["robot"]).equals(by_name.drop(["robot"]))
    saved, reference = (json.loads((p / "config.json").read_text()) for p in (out, Path(scene_records)))
    assert saved["dataset"] == {**reference["dataset"], "robot": str(robot)}  # the flag, for a resume
    assert saved["robot"] == "robot/my_stretch.toml" and reference["robot"] == "stretch"
    assert saved["robot_config"] == {**reference["robot_config"], "name": "my_stretch"}
    assert json.loads((out / "dataset.json").read_text())["robot"] == "robot/my_stretch.toml"


def test_the_records_robot_reloads_from_inside_the_dataset_folder(file_dataset, tmp_path):
    robot, out = file_dataset
    assert (out / "robot" / "my_stretch.toml").read_bytes() == robot.read_bytes()
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    robot.unlink()  # the source is gone: the dataset holds its own copy
    try:
        for reference in set(_table(moved).column("robot").to_pylist()):
            loaded = load_dataset_robot(moved, reference)
            assert loaded.name == "my_stretch" and loaded.arm == get_robot("stretch").arm
    finally:
        robot.write_bytes((moved / "robot" / "my_stretch.toml").read_bytes())
    outside = tmp_path / "outside.toml"
    shutil.copyfile(ROBOT_FILES / "stretch.toml", outside)
    for bad in ("../outside.toml", str(outside)):
        with pytest.raises(DatasetRobotError, match="must be a robot file inside the dataset folder"):
            load_dataset_robot(moved, bad)
    assert load_dataset_robot(moved, "b2z1") == get_robot("b2z1")  # a registered name is its name


def test_resume_needs_the_same_robot_file(file_dataset, capsys):
    robot, out = file_dataset
    assert main(["gen", "--out", str(out), "--robot", str(robot), *TINY]) == 0  # complete: nothing to do
    assert "0 shards written, 2 already complete" in capsys.readouterr().out
    original = robot.read_text()
    try:
        robot.write_text(original.replace("max_reach_m = 0.755", "max_reach_m = 0.7"))
        assert main(["gen", "--out", str(out), "--robot", str(robot), *TINY]) == 2
        line = capsys.readouterr().err.strip()
        assert line.startswith(f"unilm-nav gen: {out / 'robot' / 'my_stretch.toml'}: differs from {robot}")
        assert len(line.splitlines()) == 1
    finally:
        robot.write_text(original)


def test_an_episode_of_a_serial_file_robot_carries_it_and_reruns(tmp_path):
    """``unilm-nav episode --robot my_z1.toml``: the folder holds the robot and its URDF, loads back
    equal, and its oracle answers run through the pipeline to a goal."""
    from unilm_nav.engine.episode import load_episode

    robot = _renamed_copy(tmp_path / "robots", "b2z1", "my_z1")
    out = tmp_path / "E"
    assert main(["episode", "--out", str(out), "--robot", str(robot), "--image-scale", "0.2"]) == 0
    manifest = json.loads((out / "episode.json").read_text())
    assert manifest["robot"] == "robot/my_z1.toml"
    assert (out / "robot" / "z1.urdf").read_bytes() == (ROBOT_FILES / "z1.urdf").read_bytes()
    episode = load_episode(out)
    assert episode.robot_config == get_robot(robot) and episode.robot_config.name == "my_z1"
    answers = [json.loads(line) for line in (out / "answers.jsonl").read_text().splitlines()]
    assert "my_z1" not in json.dumps(answers)  # the answers do not depend on the robot's name
    run = tmp_path / "run"
    argv = ["run", str(out), "--backend", "replay", "--answers", str(out / "answers.jsonl")]
    assert main([*argv, "--out", str(run), "--no-picture", "--quiet"]) == 0
    assert json.loads((run / "result.json").read_text())["status"] == "ok"


# --- refusals: one line, exit 2, nothing written -------------------------------------------------------


def _bad_file(tmp_path: Path) -> Path:
    path = _renamed_copy(tmp_path / "robots", "stretch", "bad")
    path.write_text(path.read_text().replace("height_m = 1.31", "height_m = 1.31\nheigth_m = 1.31"))
    return path


@pytest.mark.parametrize("command", ["gen", "episode"])
@pytest.mark.parametrize("robot", ["stretc", "bad-file"])
def test_an_unknown_name_or_a_bad_file_is_one_line_and_exit_2(tmp_path, capsys, command, robot):
    value = str(_bad_file(tmp_path)) if robot == "bad-file" else robot
    extra = ["--scenes", "1"] if command == "gen" else ["--index", "0"]
    assert main([command, "--out", str(tmp_path / "d"), "--robot", value, *extra]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    if robot == "bad-file":
        assert lines[0].startswith(
            f"unilm-nav {command}: {value}: camera.heigth_m: unknown key; did you mean 'height_m'? Known keys"
        )
    else:
        assert lines[0] == (
            f"unilm-nav {command}: unknown robot 'stretc'; valid names: b2z1, stretch. Did you mean 'stretch'?"
        )
    assert not (tmp_path / "d").exists()


def test_the_console_script_refuses_a_bad_file_without_a_traceback(tmp_path):
    """As a user runs it: a fresh interpreter, the ``unilm-nav`` entry point."""
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    bad = _bad_file(tmp_path)
    result = subprocess.run(
        [sys.executable, "-m", "unilm_nav.engine.cli", "gen", "--out", str(tmp_path / "d"), "--scenes", "1"]
        + ["--robot", str(bad)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    [line] = result.stderr.strip().splitlines()
    assert line.startswith(f"unilm-nav gen: {bad}: camera.heigth_m: unknown key; did you mean 'height_m'?")


def test_the_benchmark_refuses_a_bad_robot_in_one_line(tmp_path, capsys):
    from unilm_nav.data_gen import bench

    for value, words in (("stretc", "unknown robot 'stretc'"), (str(_bad_file(tmp_path)), "camera.heigth_m")):
        with pytest.raises(SystemExit) as info:
            bench.main(["--robot", value, "--scenes", "1"])
        assert info.value.code == 2
        [line] = capsys.readouterr().err.strip().splitlines()
        assert line.startswith("python -m unilm_nav.data_gen.bench: ") and words in line
    assert bench.BenchConfig(scenes=1, robot=str(_renamed_copy(tmp_path / "ok", "b2z1", "z"))).robot


def test_an_arm_kind_gen_cannot_label_is_refused_by_name(tmp_path, monkeypatch, capsys):
    """Every kind the loader takes today is one gen labels; a kind added to the engine without the
    generator's robot model, motions and labelling is refused before any work, naming the kinds."""
    monkeypatch.setitem(ARM_KINDS, "delta", SerialArmKind())  # an engine that knows one kind more
    robot = _renamed_copy(tmp_path / "robots", "b2z1", "delta_bot")
    robot.write_text(robot.read_text().replace('kind = "serial"', 'kind = "delta"'))
    assert get_robot(robot).arm.kind == "delta"  # the engine loads it ...
    with pytest.raises(DatasetRobotError) as info:  # ... gen does not
        gen_robot(robot)
    message = (
        f"{robot}: arm.kind: a 'delta' arm cannot be generated for: "
        "unilm-nav gen supports the arm kinds telescoping, serial"
    )
    assert str(info.value).startswith(message)
    for command, extra in (("gen", ["--scenes", "1"]), ("episode", ["--index", "0"])):
        assert main([command, "--out", str(tmp_path / "d"), "--robot", str(robot), *extra]) == 2
        [line] = capsys.readouterr().err.strip().splitlines()
        assert line.startswith(f"unilm-nav {command}: {message}")
    assert not (tmp_path / "d").exists()


def test_robot_reference_is_the_name_or_the_copy_in_robot():
    assert robot_reference("stretch") == "stretch"
    assert robot_reference("/somewhere/robots/mine.toml") == "robot/mine.toml"
    assert robot_reference(Path("mine.TOML")) == "robot/mine.TOML"


def test_joint_limit_overrides_reach_the_mujoco_robot_model(tmp_path):
    """The generator's MuJoCo arm (the one arm clearance and the motion checks pose) has the file's
    narrowed ranges, in radians whatever the compiler's angle unit; other joints keep the URDF's."""
    import mujoco
    from unilm_nav.data_gen.robot_model import add_robot

    path = _renamed_copy(tmp_path / "r", "b2z1", "narrow")
    path.write_text(
        path.read_text() + "\n[arm.joint_limits_rad]\njoint1 = [-0.2, 0.2]\njoint3 = [-2.0, -0.1]\n"
    )
    robot, urdf = gen_robot(path), get_robot("b2z1")
    for degree in (True, False):
        spec = mujoco.MjSpec()
        spec.compiler.degree = degree
        names = add_robot(spec, robot)
        model = spec.compile()
        ranges = [tuple(model.joint(names.arm_joints[j.name][0]).range) for j in robot.arm.serial.joints]
        expected = [(j.lower, j.upper) for j in urdf.arm.serial.joints]
        expected[0], expected[2] = (-0.2, 0.2), (-2.0, -0.1)
        np.testing.assert_allclose(ranges, expected, atol=1e-12)
