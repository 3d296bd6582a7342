"""``unilm-nav run ... --rerun FILE.rrd`` (engine/rerun_log.py): the recording is read back with rerun's
own reader (``rerun.chunk.RrdReader``) and every entity checked against the episode and result.json:
cameras, images, the depth points (re-projected into their view), target, goal arrow and footprint."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from unilm_nav.engine.cli import main
from unilm_nav.engine.episode import Episode, Observation, load_episode, save_episode
from unilm_nav.engine.rerun_log import DEPTH_STRIDE, GOAL_ARROW_M, SELECTED, VIEW
from unilm_nav.engine.robots import get_robot
from unilm_nav.engine.synthetic_episode import make_episode

pytest.importorskip("rerun")
ANSWERS = [
    {"_meta": {"grammar": "qwen3-vl"}},
    {"stage": "view_selection", "text": '{"ID": 3}'},
    {"stage": "affordance", "text": '[{"point_2d": [500, 600], "label": "cup"}]'},
    {"stage": "base_pose", "text": '{"x": 0.3, "y": -0.6, "theta": 0.2, "arm_reach": 0.5, "arm_lift": 0.9}'},
]


def _episode_folder(path):
    """The synthetic Stretch episode with a depth that varies over the image and has holes (0 and NaN),
    so the back-projected points are checked pixel by pixel, not on a plane."""
    episode = make_episode("stretch", "pick")
    views = []
    for k, obs in enumerate(episode.observations):
        h, w = obs.depth.shape
        v, u = np.mgrid[0:h, 0:w]
        depth = (1.5 + 0.001 * u + 0.0015 * v + 0.1 * k).astype(np.float32)
        depth[:, ::7] = 0.0
        depth[10:40, 100:180] = np.nan
        views.append(Observation(obs.rgb, depth, obs.intrinsics, obs.T_world_cam, obs.base_pose))
    episode = Episode(episode.task, episode.robot, tuple(views), episode_id="rerun-test")
    return save_episode(episode, path)


def _answers(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def _run(tmp_path, answers, name):
    folder = tmp_path / "E" if (tmp_path / "E").exists() else _episode_folder(tmp_path / "E")
    out, rrd = tmp_path / name, tmp_path / name / "run.rrd"
    argv = [
        "run",
        str(folder),
        "--backend",
        "replay",
        "--answers",
        str(_answers(tmp_path / f"{name}.jsonl", answers)),
    ]
    code = main([*argv, "--out", str(out), "--no-picture", "--quiet", "--rerun", str(rrd)])
    return code, load_episode(folder), json.loads((out / "result.json").read_text()), rrd


def _entities(rrd) -> dict[str, dict]:
    """entity path -> component column -> the logged value (instances as numpy arrays; image buffers
    as flat uint8 arrays), read with rerun's reader; every chunk of a run recording is static."""
    from rerun.chunk import RrdReader

    found: dict[str, dict] = {}
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/__properties":
            continue
        assert chunk.is_static and chunk.num_rows == 1, chunk.entity_path
        batch = chunk.to_record_batch()
        columns = {}
        for name in batch.schema.names:
            if name.startswith("rerun.controls"):
                continue
            cell = batch.column(name)[0]
            if name.endswith(":buffer"):
                columns[name] = cell.values[0].values.to_numpy(zero_copy_only=False)
            else:
                columns[name] = cell.as_py()
        found[chunk.entity_path.lstrip("/")] = columns
    return found


def _rgba(colour) -> int:
    return int.from_bytes(bytes([*colour, 255]), "big")


def _column_major(values, n=3) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(n, n).T


@pytest.fixture(scope="module")
def ok_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("rerun"), ANSWERS, "ok")


def test_the_recording_has_every_entity_of_the_run(ok_run):
    code, episode, result, rrd = ok_run
    assert code == 0 and result["status"] == "ok" and rrd.is_file()
    assert not rrd.with_name("run.rrd.tmp").exists()
    entities = _entities(rrd)
    views = [f"world/views/{k}" for k in range(episode.num_views)]
    expected = {"world", "run", "world/view_bases", "world/target", "world/goal/pose", "world/goal/footprint"}
    expected |= {f"world/points/{k}" for k in range(episode.num_views)}
    expected |= {*views, *(f"{v}/image" for v in views), *(f"{v}/image/rgb" for v in views)}
    expected |= {f"{v}/image/depth" for v in views} | {
        f"world/views/{result['selected_view']}/image/affordance"
    }
    assert set(entities) == expected
    assert entities["world"]["ViewCoordinates:xyz"] == [[3, 5, 1]]  # right-handed, z up (FLU axes)
    text = entities["run"]["TextDocument:text"][0]
    assert "status: ok" in text and f"selected view: {result['selected_view']}" in text


def test_cameras_images_and_depth_are_the_episodes(ok_run):
    _, episode, result, rrd = ok_run
    entities = _entities(rrd)
    for k, obs in enumerate(episode.observations):
        view = entities[f"world/views/{k}"]
        np.testing.assert_allclose(view["Transform3D:translation"][0], obs.T_world_cam[:3, 3], atol=1e-6)
        np.testing.assert_allclose(
            _column_major(view["Transform3D:mat3x3"][0]), obs.T_world_cam[:3, :3], atol=1e-6
        )
        pinhole = entities[f"world/views/{k}/image"]
        K = obs.intrinsics
        want = np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1]])
        np.testing.assert_allclose(_column_major(pinhole["Pinhole:image_from_camera"][0]), want, rtol=1e-6)
        assert pinhole["Pinhole:resolution"][0] == [K.width, K.height]
        assert pinhole["Pinhole:camera_xyz"] == [[3, 2, 5]]  # RDF: OpenCV's optical axes
        chosen = k == result["selected_view"]
        assert pinhole["Pinhole:color"] == [_rgba(SELECTED if chosen else VIEW)]
        widths = [
            entities[f"world/views/{j}/image"]["Pinhole:line_width"][0] for j in range(episode.num_views)
        ]
        assert (pinhole["Pinhole:line_width"][0] == max(widths)) == chosen
        rgb = entities[f"world/views/{k}/image/rgb"]
        assert rgb["Image:format"][0]["width"] == K.width and rgb["Image:format"][0]["height"] == K.height
        np.testing.assert_array_equal(rgb["Image:buffer"], obs.rgb.reshape(-1))
        depth = entities[f"world/views/{k}/image/depth"]
        np.testing.assert_array_equal(depth["DepthImage:buffer"].view(np.float32), obs.depth.reshape(-1))
        assert depth["DepthImage:meter"] == [1.0]
    affordance = entities[f"world/views/{result['selected_view']}/image/affordance"]
    assert affordance["Points2D:positions"][0] == pytest.approx(result["affordance_pixel"], abs=1e-4)


def test_depth_points_lie_on_their_pixels_in_the_world(ok_run):
    """Each point, moved back into its camera and projected, lands on a stride-grid pixel at that
    pixel's depth, in that pixel's colour; every valid grid pixel gives one point, holes none."""
    _, episode, _, rrd = ok_run
    entities = _entities(rrd)
    for k, obs in enumerate(episode.observations):
        cloud = entities[f"world/points/{k}"]
        points = np.asarray(cloud["Points3D:positions"], dtype=np.float64)
        T, K = obs.T_world_cam, obs.intrinsics
        camera = (points - T[:3, 3]) @ T[:3, :3]
        u = K.fx * camera[:, 0] / camera[:, 2] + K.cx
        v = K.fy * camera[:, 1] / camera[:, 2] + K.cy
        ui, vi = np.round(u).astype(int), np.round(v).astype(int)
        assert np.abs(u - ui).max() < 0.01 and np.abs(v - vi).max() < 0.01
        assert np.all(ui % DEPTH_STRIDE == 0) and np.all(vi % DEPTH_STRIDE == 0)
        np.testing.assert_allclose(camera[:, 2], obs.depth[vi, ui], rtol=1e-5)
        grid = obs.depth[::DEPTH_STRIDE, ::DEPTH_STRIDE]
        assert len(points) == int((np.isfinite(grid) & (grid > 0)).sum()) < grid.size
        assert len({*zip(ui, vi)}) == len(points)
        colours = np.array(cloud["Points3D:colors"], dtype=np.uint32)
        rgb = obs.rgb[vi, ui].astype(np.uint32)
        np.testing.assert_array_equal(colours, (rgb[:, 0] << 24) | (rgb[:, 1] << 16) | (rgb[:, 2] << 8) | 255)


def test_target_goal_and_footprint_are_result_jsons(ok_run):
    _, episode, result, rrd = ok_run
    entities = _entities(rrd)
    assert entities["world/target"]["Points3D:positions"][0] == pytest.approx(
        result["target_world"], abs=1e-6
    )
    x, y, theta = result["world_pose"]
    arrow = entities["world/goal/pose"]
    assert arrow["Arrows3D:origins"][0] == pytest.approx([x, y, 0.0], abs=1e-6)
    vector = np.asarray(arrow["Arrows3D:vectors"][0])
    assert math.atan2(vector[1], vector[0]) == pytest.approx(theta, abs=1e-6)
    assert np.linalg.norm(vector) == pytest.approx(GOAL_ARROW_M) and vector[2] == 0
    [strip] = entities["world/goal/footprint"]["LineStrips3D:strips"]
    corners = np.asarray(strip)
    robot = get_robot("stretch")
    assert corners.shape == (5, 3) and np.allclose(corners[0], corners[-1]) and np.all(corners[:, 2] == 0)
    assert corners[:4, :2].mean(axis=0) == pytest.approx([x, y], abs=1e-6)
    edges = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    assert edges == pytest.approx([robot.footprint_length, robot.footprint_width] * 2, abs=1e-6)
    front = (corners[0] + corners[3]) / 2 - [x, y, 0]
    assert math.atan2(front[1], front[0]) == pytest.approx(theta, abs=1e-6)
    bases = entities["world/view_bases"]
    expected = [[*o.base_pose[:2], 0.0] for o in episode.observations]
    assert np.asarray(bases["Points3D:positions"]) == pytest.approx(np.asarray(expected), abs=1e-6)
    chosen = [c == _rgba(SELECTED) for c in bases["Points3D:colors"]]
    assert chosen == [k == result["selected_view"] for k in range(episode.num_views)]


def test_a_failed_run_records_its_views_and_why(tmp_path):
    garbage = [{"stage": "affordance", "text": "I cannot see a cup"}] * 6
    code, episode, result, rrd = _run(tmp_path, [*ANSWERS[:2], *garbage, ANSWERS[3]], "failed")
    assert code == 3 and result["status"] == "failed" and result["target_world"] is None
    entities = _entities(rrd)
    assert "world/target" not in entities and "world/goal/pose" not in entities
    assert {f"world/points/{k}" for k in range(episode.num_views)} <= set(entities)
    assert f"status: failed ({result['failed_stage']}: " in entities["run"]["TextDocument:text"][0]


def test_without_rerun_installed_the_flag_is_one_line_before_the_run(tmp_path, monkeypatch, capsys):
    folder = _episode_folder(tmp_path / "E")
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now fails, as if not installed
    argv = [
        "run",
        str(folder),
        "--backend",
        "replay",
        "--answers",
        str(_answers(tmp_path / "a.jsonl", ANSWERS)),
    ]
    assert main([*argv, "--out", str(tmp_path / "out"), "--quiet", "--rerun", str(tmp_path / "r.rrd")]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line == (
        "unilm-nav run: --rerun needs the rerun-sdk package, which is not installed: pip install 'unilm-nav[viz]'"
    )
    assert not (tmp_path / "out").exists() and not (tmp_path / "r.rrd").exists()


@pytest.mark.parametrize("value, words", [("run.txt", "ending in .rrd"), ("folder.rrd", "is a folder")])
def test_a_bad_rerun_path_is_refused_while_parsing(tmp_path, capsys, monkeypatch, value, words):
    (tmp_path / "folder.rrd").mkdir()
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        main(["run", "E", "--backend", "replay", "--answers", "a.jsonl", "--rerun", value])
    assert info.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("unilm-nav run: error: argument --rerun:") and words in last


def test_parsing_the_command_line_does_not_import_rerun():
    code = "import sys; from unilm_nav.engine.cli import build_parser; build_parser(); print('rerun' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "False", result.stderr


def test_the_rerun_command_line_verifies_the_file(ok_run):
    """rerun's own ``rerun rrd verify`` (the viewer's loader, installed with rerun-sdk) reads it without error."""
    import shutil
    from pathlib import Path

    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is None:
        pytest.skip("the rerun command line is not on PATH")
    result = subprocess.run(
        [rerun, "rrd", "verify", str(ok_run[3])], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0 and "verified without error" in result.stdout + result.stderr, result.stderr
