"""LeRobot datasets written by LeRobot itself (``tests/data/lerobot``: codebase v2.1 by lerobot 0.3.3, v3.0 by
lerobot 0.4.4, from a MuJoCo episode; ``make_fixtures.py`` says how) read back with ``unilm-nav lerobot
to-episode``: the same images, depth, intrinsics and poses, and the same replay pipeline result."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from unilm_nav.engine.cli import main
from unilm_nav.engine.episode import load_episode
from unilm_nav.engine.robot_logs.lerobot_episode import LeRobotEpisodeConfig, read_lerobot_episode

DATA = Path(__file__).resolve().parents[1] / "data" / "lerobot"
V21, V30 = DATA / "stretch_v2.1", DATA / "stretch_v3.0"
EXPECTED = json.loads((DATA / "expected.json").read_text())
ANSWERS = DATA / "answers.jsonl"
FX, FY, CX, CY, WIDTH, HEIGHT = EXPECTED["views"][0]["intrinsics"]
INTRINSICS = f"{FX!r},{FY!r},{CX!r},{CY!r}"
# A lossy video's frames against the lossless PNGs of the same views: mean absolute error per channel value
# (0-255). Measured on these 120 x 160 renders at LeRobot's settings (crf 30, yuv420p): AV1 2.2-3.8 per view,
# H.264 3.4-3.7; small images lose most to 4:2:0 chroma.
VIDEO_MEAN_ERROR = 5.0
RESULT_FIELDS = tuple(EXPECTED["result"])

# name: (dataset, to-episode flags, depth stored as, RGB lossless?)
CASES = {
    "v2.1 png rgb, 16-bit png depth, xyz+quaternion, state[0:3]": (
        V21,
        ["--rgb-key", "observation.images.head", "--depth-key", "observation.images.head_depth"]
        + ["--camera-pose-key", "observation.camera_pose", "--base-pose-key", "observation.state[0:3]"]
        + ["--stride", "2"],
        "mm",
        True,
    ),
    "v2.1 h264 video rgb": (
        V21,
        ["--rgb-key", "observation.images.head_h264", "--depth-key", "observation.images.head_depth"]
        + ["--camera-pose-key", "observation.camera_pose", "--base-pose-key", "observation.state[0:3]"]
        + ["--stride", "2"],
        "mm",
        False,
    ),
    "v3.0 av1 video rgb, float32 depth, 4x4 pose, base pose": (
        V30,
        ["--rgb-key", "observation.images.head", "--depth-key", "observation.depth"]
        + ["--camera-pose-key", "observation.camera_pose", "--base-pose-key", "observation.base_pose"],
        "m",
        False,
    ),
}


def to_episode(dataset: Path, out: Path, *flags: str, episode: int = 1) -> int:
    return main(
        ["lerobot", "to-episode", str(dataset), "--episode", str(episode), "--intrinsics", INTRINSICS]
        + ["--object", EXPECTED["task"]["object"], "--receptacle", EXPECTED["task"]["receptacle"]]
        + ["--out", str(out), *flags]
    )


def sha256(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


@pytest.fixture(scope="module")
def reference_rgb():
    """The five views' lossless RGB, read from the v2.1 PNGs and checked against the original renders."""
    cfg = LeRobotEpisodeConfig(
        str(V21),
        1,
        "observation.images.head",
        "observation.images.head_depth",
        INTRINSICS,
        "observation.state[0:3]",
        camera_pose_key="observation.camera_pose",
        object_name="box",
        receptacle_name="cabinet",
        stride=2,
    )
    rgbs = [obs.rgb for obs in read_lerobot_episode(cfg).episode.observations]
    assert [sha256(rgb) for rgb in rgbs] == [v["rgb_sha256"] for v in EXPECTED["views"]]
    return rgbs


@pytest.mark.parametrize("case", list(CASES))
def test_the_dataset_gives_back_the_episode_and_its_pipeline_result(tmp_path, capsys, reference_rgb, case):
    dataset, flags, depth_unit, lossless = CASES[case]
    out = tmp_path / "episode"
    assert to_episode(dataset, out, *flags) == 0, capsys.readouterr().err
    assert f"wrote {out}: 5 views" in capsys.readouterr().out
    episode = load_episode(out)
    source = episode.extras["source"]
    assert source["frame_indices"] == ([0, 2, 4, 6, 8] if dataset == V21 else [0, 1, 2, 3, 4])
    assert source["lerobot_tasks"] == ["pick up the yellow cereal box from the cabinet"]
    assert "stamps" not in episode.extras and episode.extras["world_frame"] == "map"
    assert (episode.task.object_name, episode.robot) == (EXPECTED["task"]["object"], "stretch")
    for k, (got, want) in enumerate(zip(episode.observations, EXPECTED["views"])):
        if lossless:
            assert sha256(got.rgb) == want["rgb_sha256"], k
        else:
            error = np.abs(got.rgb.astype(int) - reference_rgb[k]).mean()
            assert 0 < error < VIDEO_MEAN_ERROR, (k, error)
        if depth_unit == "mm":  # exactly the millimetres stored
            assert sha256(np.round(got.depth * 1000).astype(np.uint16)) == want["depth_mm_uint16_sha256"], k
        else:
            assert sha256(got.depth.astype(np.float32)) == want["depth_m_float32_sha256"], k
        K = got.intrinsics
        assert [K.fx, K.fy, K.cx, K.cy, K.width, K.height] == want["intrinsics"], k
        assert np.abs(got.T_world_cam - np.asarray(want["T_world_cam"])).max() < 1e-6, k
        assert got.base_pose == pytest.approx(want["base_pose"], abs=1e-6), k

    run_out = tmp_path / "run"
    run = [
        "run",
        str(out),
        "--backend",
        "replay",
        "--answers",
        str(ANSWERS),
        "--out",
        str(run_out),
        "--no-picture",
    ]
    assert main(run) == 0
    result = json.loads((run_out / "result.json").read_text())
    assert result["status"] == "ok"
    tolerance = 2e-3 if depth_unit == "mm" else 1e-6  # millimetre depth moves the lifted point by < 1 mm
    for name in RESULT_FIELDS:
        assert result[name] == pytest.approx(EXPECTED["result"][name], abs=tolerance), name
    assert result["nav_goal"]["pose_stamped"]["header"] == {
        "stamp": {"sec": 0, "nanosec": 0},
        "frame_id": "map",
    }


def test_lerobot_info_lists_versions_features_and_episodes(capsys):
    assert main(["lerobot", "info", str(V30), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["codebase_version"], info["fps"], info["robot_type"]) == ("v3.0", 10.0, "stretch")
    features = {f["name"]: f for f in info["features"]}
    assert (features["observation.images.head"]["dtype"], features["observation.images.head"]["codec"]) == (
        "video",
        "av1",
    )
    assert features["observation.depth"]["shape"] == [HEIGHT, WIDTH]
    assert features["observation.camera_pose"]["shape"] == [16]
    assert [(e["episode_index"], e["length"]) for e in info["episodes"]] == [(0, 2), (1, 5)]
    assert info["episodes"][1]["tasks"] == ["pick up the yellow cereal box from the cabinet"]
    assert main(["lerobot", "info", str(V21)]) == 0
    text = capsys.readouterr().out
    assert "LeRobot v2.1, 2 episodes, 12 frames at 10 fps, robot_type stretch" in text
    assert "observation.images.head_h264   video    160x120x3    --rgb-key (h264 video)" in text
    assert "values: base_x, base_y, base_theta, lift" in text
    assert "    1       9 frames      0.90 s  pick up the yellow cereal box" in text


def _config(**changes) -> LeRobotEpisodeConfig:
    fields = {
        "dataset": str(V21),
        "episode": 1,
        "rgb_key": "observation.images.head",
        "depth_key": "observation.images.head_depth",
        "intrinsics": INTRINSICS,
        "base_pose_key": "observation.state[0:3]",
        "camera_pose_key": "observation.camera_pose",
        "object_name": "box",
        "receptacle_name": "cabinet",
    }
    return LeRobotEpisodeConfig(**{**fields, **changes})


def test_stride_and_before_choose_the_frames():
    assert read_lerobot_episode(_config()).frame_indices == (4, 5, 6, 7, 8)  # the episode's last five
    assert read_lerobot_episode(_config(views=3, stride=2, before=0.45)).frame_indices == (0, 2, 4)
    report = read_lerobot_episode(_config(views=2, stride=3, before=0.7))
    assert report.frame_indices == (4, 7) and report.timestamps == pytest.approx((0.4, 0.7))


def test_camera_from_mount_poses_the_camera_on_the_base():
    from unilm_nav.engine.geometry.frames import base_pose_to_matrix
    from unilm_nav.engine.robots import get_robot

    report = read_lerobot_episode(
        _config(
            dataset=str(V30),
            depth_key="observation.depth",
            base_pose_key="observation.base_pose",
            camera_pose_key=None,
            camera_from_mount=True,
        )
    )
    assert "camera mount" in report.warnings[0]
    for obs, want in zip(report.episode.observations, EXPECTED["views"]):
        predicted = base_pose_to_matrix(*want["base_pose"]) @ get_robot("stretch").T_base_cam()
        assert np.abs(obs.T_world_cam - predicted).max() < 1e-9


def test_a_camera_info_file_gains_half_a_pixel(tmp_path):
    info = tmp_path / "camera_info.json"
    K = [FX, 0.0, CX - 0.5, 0.0, FY, CY - 0.5, 0.0, 0.0, 1.0]  # ROS convention: top-left pixel centre at 0
    info.write_text(json.dumps({"width": WIDTH, "height": HEIGHT, "k": K}))
    obs = read_lerobot_episode(_config(intrinsics=str(info), stride=2)).episode.observations[0]
    assert (obs.intrinsics.cx, obs.intrinsics.cy) == (CX, CY)
    calibration = tmp_path / "ost.yaml"
    calibration.write_text(
        f"image_width: {WIDTH}\nimage_height: {HEIGHT}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: {K}\n"
    )
    obs = read_lerobot_episode(_config(intrinsics=str(calibration), stride=2)).episode.observations[0]
    assert (obs.intrinsics.fx, obs.intrinsics.cx, obs.intrinsics.cy) == (FX, CX, CY)


def test_a_v2_0_dataset_reads_as_v2_1(tmp_path):
    dataset = tmp_path / "v2.0"
    shutil.copytree(V21, dataset)
    info = json.loads((dataset / "meta" / "info.json").read_text())
    (dataset / "meta" / "info.json").write_text(json.dumps({**info, "codebase_version": "v2.0"}))
    report = read_lerobot_episode(_config(dataset=str(dataset), stride=2))
    assert report.version == "v2.0" and report.frame_indices == (0, 2, 4, 6, 8)


@pytest.mark.slow
def test_the_fixture_is_todays_mujoco_episode(tmp_path):
    """The fixtures' expected.json against a fresh render of the leg they were written from, and the replay
    result on it: a failure here means the scene code changed, not the reader; rerun make_fixtures.py."""
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.pipeline import Pipeline
    from unilm_nav.engine.pipeline_config import get_preset
    from unilm_nav.eval.episodes import EpisodeSettings, regenerate
    from unilm_nav.eval.splits import get_split

    spec = next(s for s in get_split("smoke") if s.robot == "stretch" and s.kind == "pick")
    episode = regenerate(spec, EpisodeSettings(image_scale=0.25)).legs[0].episode
    for obs, want in zip(episode.observations, EXPECTED["views"], strict=True):
        assert sha256(obs.rgb) == want["rgb_sha256"]
        assert sha256(obs.depth.astype(np.float32)) == want["depth_m_float32_sha256"]
        assert np.abs(obs.T_world_cam - np.asarray(want["T_world_cam"])).max() < 1e-12
    direct = Pipeline(
        create_backend("replay", BackendConfig(answers=str(ANSWERS))), get_preset("default")
    ).run(episode)
    for name in RESULT_FIELDS:
        assert getattr(direct, name) == pytest.approx(EXPECTED["result"][name], abs=1e-9), name
