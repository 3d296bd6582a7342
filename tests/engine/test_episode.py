"""Episode folders: save/load round trip, and every malformed folder naming its file and field."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from unilm_nav.engine.episode import (
    Episode,
    EpisodeError,
    Observation,
    Task,
    load_episode,
    save_episode,
)
from unilm_nav.engine.geometry import CameraIntrinsics, base_pose_to_matrix, pose_matrix
from unilm_nav.engine.robots import get_robot

W, H, K_VIEWS = 12, 16, 5  # portrait like Stretch's, tiny


def _episode() -> Episode:
    rng = np.random.default_rng(0)
    robot = get_robot("stretch")
    intrinsics = CameraIntrinsics.from_fovy(robot.camera.fovy, W, H)
    observations = []
    for k in range(K_VIEWS):
        base_pose = (0.5 * k, -0.2 * k, 0.3 * k - 0.6)
        depth = rng.uniform(0.5, 4.0, size=(H, W)).astype(np.float32)
        depth[0, 0], depth[1, 1] = 0.0, np.nan  # invalid pixels survive the round trip
        observations.append(
            Observation(
                rgb=rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8),
                depth=depth,
                intrinsics=intrinsics,
                T_world_cam=base_pose_to_matrix(*base_pose) @ robot.T_base_cam(),
                base_pose=base_pose,
            )
        )
    task = Task("place", "bottle", "table", "place the bottle on the table, in front of the monitor")
    return Episode(task, "stretch", tuple(observations), episode_id="ep-7", extras={"seed": 7})


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    return save_episode(_episode(), tmp_path_factory.mktemp("episodes") / "good")


@pytest.fixture
def copy(saved, tmp_path) -> Path:
    target = tmp_path / "ep"
    shutil.copytree(saved, target)
    return target


def _edit_json(folder: Path, edit) -> None:
    path = folder / "episode.json"
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


def test_round_trip_npy_is_exact(saved):
    original, loaded = _episode(), load_episode(saved, expected_views=K_VIEWS)
    assert loaded.task == original.task and loaded.robot == "stretch" and loaded.num_views == K_VIEWS
    assert loaded.episode_id == "ep-7" and loaded.extras == {"seed": 7}
    for a, b in zip(original.observations, loaded.observations):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth, b.depth)  # NaN == NaN here
        assert b.depth.dtype == np.float32 and a.intrinsics == b.intrinsics
        np.testing.assert_allclose(a.T_world_cam, b.T_world_cam, atol=1e-12)
        assert a.base_pose == pytest.approx(b.base_pose)


def test_round_trip_png_millimetres(tmp_path):
    original = _episode()
    loaded = load_episode(save_episode(original, tmp_path / "mm", depth_format="png"))
    for a, b in zip(original.observations, loaded.observations):
        valid = np.isfinite(a.depth) & (a.depth > 0)
        np.testing.assert_allclose(b.depth[valid], a.depth[valid], atol=0.0005 + 1e-6)
        assert np.all(b.depth[~valid] == 0)  # invalid is stored as 0 mm


def test_derived_poses(saved):
    obs = load_episode(saved).observations[3]
    np.testing.assert_allclose(obs.T_world_base, base_pose_to_matrix(*obs.base_pose))
    np.testing.assert_allclose(obs.T_base_cam, get_robot("stretch").T_base_cam(), atol=1e-12)


def test_save_refuses_to_overwrite_silently(saved):
    with pytest.raises(FileExistsError):
        save_episode(_episode(), saved)


def _rigid_but_scaled(doc):
    doc["views"][1]["T_world_cam"] = np.diag([2.0, 2.0, 2.0, 1.0]).tolist()


def _nan_pose(doc):
    doc["views"][2]["T_world_cam"][0][3] = float("nan")


def _reflection(doc):
    doc["views"][0]["T_world_cam"] = pose_matrix(np.diag([1.0, 1.0, -1.0]), [0, 0, 1]).tolist()


def _bad_last_row(doc):
    doc["views"][0]["T_world_cam"][3] = [0, 0, 1, 1]


def _write_depth(name, array):
    return lambda folder: np.save(folder / name, array)


def _replace_rgb(folder, array):
    Image.fromarray(array).save(folder / "rgb_1.png")


BAD_CASES = {
    # name: (how to break the copy, file named, field named, words in the problem)
    "missing rgb": (lambda f: (f / "rgb_2.png").unlink(), "rgb_2.png", "file", "missing"),
    "missing depth": (lambda f: (f / "depth_4.npy").unlink(), "depth_4.npy", "file", "missing"),
    "missing manifest": (lambda f: (f / "episode.json").unlink(), "episode.json", "file", "missing"),
    "not json": (lambda f: (f / "episode.json").write_text("{oops"), "episode.json", "file", "JSON"),
    "format version": (
        lambda f: _edit_json(f, lambda d: d.update(format_version=9)),
        "episode.json",
        "format_version",
        "9",
    ),
    "unknown robot": (
        lambda f: _edit_json(f, lambda d: d.update(robot="spot")),
        "episode.json",
        "robot",
        "valid names: b2z1, stretch",
    ),
    "unknown task kind": (
        lambda f: _edit_json(f, lambda d: d["task"].update(kind="push")),
        "episode.json",
        "task.kind",
        "'push'",
    ),
    "empty object": (
        lambda f: _edit_json(f, lambda d: d["task"].update(object_name="")),
        "episode.json",
        "task.object_name",
        "non-empty",
    ),
    "K mismatch in json": (
        lambda f: _edit_json(f, lambda d: d.update(num_views=4)),
        "episode.json",
        "views",
        "K mismatch",
    ),
    "extra view on disk": (
        lambda f: shutil.copy(f / "rgb_0.png", f / "rgb_5.png"),
        "rgb_5.png",
        "file",
        "K mismatch",
    ),
    "scaled pose": (
        lambda f: _edit_json(f, _rigid_but_scaled),
        "episode.json",
        "views[1].T_world_cam",
        "orthonormal",
    ),
    "nan pose": (lambda f: _edit_json(f, _nan_pose), "episode.json", "views[2].T_world_cam", "NaN"),
    "reflected pose": (lambda f: _edit_json(f, _reflection), "episode.json", "views[0].T_world_cam", "det"),
    "bad last row": (
        lambda f: _edit_json(f, _bad_last_row),
        "episode.json",
        "views[0].T_world_cam",
        "last row",
    ),
    "base pose length": (
        lambda f: _edit_json(f, lambda d: d["views"][3].update(base_pose=[1, 2])),
        "episode.json",
        "views[3].base_pose",
        "[1, 2]",
    ),
    "intrinsics size": (
        lambda f: _edit_json(f, lambda d: d["views"][0]["intrinsics"].update(width=H, height=W)),
        "episode.json",
        "views[0].intrinsics",
        "does not match",
    ),
    "intrinsics field": (
        lambda f: _edit_json(f, lambda d: d["views"][0]["intrinsics"].pop("fx")),
        "episode.json",
        "views[0].intrinsics",
        "fx",
    ),
    "millimetre npy": (
        _write_depth("depth_1.npy", np.full((H, W), 1500.0, np.float32)),
        "depth_1.npy",
        "depth",
        "looks like millimetres; store metres",
    ),
    "float64 depth": (_write_depth("depth_1.npy", np.ones((H, W))), "depth_1.npy", "depth", "float64"),
    "3d depth": (
        _write_depth("depth_1.npy", np.ones((H, W, 1), np.float32)),
        "depth_1.npy",
        "depth",
        "H x W",
    ),
    "all-invalid depth": (
        _write_depth("depth_1.npy", np.zeros((H, W), np.float32)),
        "depth_1.npy",
        "depth",
        "no valid",
    ),
    "negative depth": (
        _write_depth("depth_1.npy", -np.ones((H, W), np.float32)),
        "depth_1.npy",
        "depth",
        "negative",
    ),
    "size mismatch": (
        _write_depth("depth_1.npy", np.ones((H, W + 1), np.float32)),
        "depth_1.npy",
        "depth",
        "rgb is 12x16",
    ),
    "rgba image": (lambda f: _replace_rgb(f, np.zeros((H, W, 4), np.uint8)), "rgb_1.png", "rgb", "RGBA"),
    "grey image": (lambda f: _replace_rgb(f, np.zeros((H, W), np.uint8)), "rgb_1.png", "rgb", "mode is L"),
    "corrupt png": (lambda f: (f / "rgb_1.png").write_bytes(b"not a png"), "rgb_1.png", "file", "PNG"),
    "both depth files": (
        lambda f: Image.fromarray(np.ones((H, W), np.uint16)).save(f / "depth_0.png"),
        "depth_0.npy",
        "file",
        "keep one",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_episode_names_file_and_field(copy, case):
    breaker, file_name, field_name, words = BAD_CASES[case]
    breaker(copy)
    with pytest.raises(EpisodeError) as info:
        load_episode(copy)
    error = info.value
    assert Path(error.path).name == file_name, str(error)
    assert error.field == field_name, str(error)
    assert words in str(error)
    assert file_name in str(error) and field_name in str(error)


def test_depth_png_must_be_16_bit_millimetres(tmp_path):
    folder = save_episode(_episode(), tmp_path / "mm", depth_format="png")
    Image.fromarray(np.full((H, W), 2, np.uint8)).save(folder / "depth_0.png")
    with pytest.raises(EpisodeError, match=r"depth_0\.png: depth: .*16-bit"):
        load_episode(folder)
    Image.fromarray(np.full((H, W), 2, np.uint16)).save(folder / "depth_0.png")  # metres stored as integers
    with pytest.raises(EpisodeError, match="looks like metres; store millimetres"):
        load_episode(folder)


def test_expected_views_and_missing_folder(saved, tmp_path):
    with pytest.raises(EpisodeError, match="K mismatch: episode has 5 views, expected 3"):
        load_episode(saved, expected_views=3)
    with pytest.raises(EpisodeError, match="directory"):
        load_episode(tmp_path / "nowhere")


def test_in_memory_constructors_validate_too():
    good = _episode().observations[0]
    with pytest.raises(EpisodeError, match="Observation: depth: .*millimetres"):
        Observation(good.rgb, good.depth * 1000, good.intrinsics, good.T_world_cam, good.base_pose)
    with pytest.raises(EpisodeError, match="Observation: base_pose"):
        Observation(good.rgb, good.depth, good.intrinsics, good.T_world_cam, (0.0, math.nan, 0.0))
    with pytest.raises(EpisodeError, match="Task: kind"):
        Task("carry", "cup", "table")
    with pytest.raises(EpisodeError, match="Episode: robot: .*valid names"):
        Episode(Task("pick", "cup", "table"), "stretchy", (good,))
