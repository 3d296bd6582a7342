"""Video features of every codec a LeRobot dataset may carry, decoded by OpenCV: the v2.1 fixture's H.264 video
replaced by the same frames encoded as LeRobot encodes them (PyAV: ``libsvtav1``, its default, ``h264``,
``hevc``) and as other writers do (PyAV ``mpeg4`` and ``libvpx-vp9``, OpenCV's own ``mp4v``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from unilm_nav.engine.robot_logs.lerobot_episode import LeRobotEpisodeConfig, read_lerobot_episode

DATA = Path(__file__).resolve().parents[1] / "data" / "lerobot"
V21, V30 = DATA / "stretch_v2.1", DATA / "stretch_v3.0"
FX, FY, CX, CY, WIDTH, HEIGHT = json.loads((DATA / "expected.json").read_text())["views"][0]["intrinsics"]
VIDEO = "videos/chunk-000/observation.images.head_h264/episode_000001.mp4"
# Mean absolute error per channel value (0-255) of the five views against their PNGs, at the settings below.
# Measured on these 120 x 160 renders, per view: AV1 2.4-3.3, H.264 2.6-2.8, HEVC 2.6-3.2, MPEG-4 2.2-2.4,
# VP9 2.0-2.7.
MEAN_ERROR = 5.0
PYAV_CODECS = {  # encoder: (info.json's video.codec, options)
    "libsvtav1": ("av1", {"crf": "30", "preset": "12"}),
    "libx264": ("h264", {"crf": "23"}),
    "libx265": ("hevc", {"crf": "28", "x265-params": "log-level=none"}),
    "mpeg4": ("mpeg4", {"b": "1M"}),
    "libvpx-vp9": ("vp9", {"crf": "30", "b": "0"}),
}


def _config(dataset: Path, rgb_key: str, **changes) -> LeRobotEpisodeConfig:
    return LeRobotEpisodeConfig(
        **{
            "dataset": str(dataset),
            "episode": 1,
            "rgb_key": rgb_key,
            "depth_key": "observation.images.head_depth",
            "intrinsics": f"{FX!r},{FY!r},{CX!r},{CY!r}",
            "base_pose_key": "observation.state[0:3]",
            "camera_pose_key": "observation.camera_pose",
            "object_name": "box",
            "receptacle_name": "cabinet",
            **changes,
        }
    )


@pytest.fixture(scope="module")
def episode_frames():
    """All nine frames of episode 1 (views and inverted markers), lossless, from the v2.1 PNGs."""
    report = read_lerobot_episode(_config(V21, "observation.images.head", views=9))
    return [obs.rgb for obs in report.episode.observations]


def _with_video(tmp_path: Path, codec: str, write) -> Path:
    dataset = tmp_path / f"v2.1_{codec}"
    shutil.copytree(V21, dataset)
    (dataset / VIDEO).unlink()
    write(dataset / VIDEO)
    info = json.loads((dataset / "meta/info.json").read_text())
    info["features"]["observation.images.head_h264"]["info"]["video.codec"] = codec
    (dataset / "meta/info.json").write_text(json.dumps(info))
    return dataset


def _pyav_writer(frames, encoder: str, options: dict):
    import av

    def write(path: Path) -> None:
        with av.open(str(path), "w") as container:
            stream = container.add_stream(encoder, rate=10, options=options)
            stream.width, stream.height, stream.pix_fmt = WIDTH, HEIGHT, "yuv420p"
            for frame in frames:
                container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
            container.mux(stream.encode())

    return write


def _check(dataset: Path, frames) -> list[float]:
    report = read_lerobot_episode(_config(dataset, "observation.images.head_h264", stride=2))
    assert report.frame_indices == (0, 2, 4, 6, 8)
    errors = [
        float(np.abs(obs.rgb.astype(int) - frames[f]).mean())
        for obs, f in zip(report.episode.observations, report.frame_indices)
    ]
    inverted = [
        float(np.abs(obs.rgb.astype(int) - frames[f + 1]).mean())
        for obs, f in zip(report.episode.observations, report.frame_indices[:-1])
    ]
    assert max(errors) < MEAN_ERROR, errors
    assert min(inverted) > 50, inverted  # not the neighbouring frame
    return errors


@pytest.mark.parametrize("encoder", list(PYAV_CODECS))
def test_opencv_decodes_each_codec_written_by_pyav(tmp_path, episode_frames, encoder):
    pytest.importorskip("av")
    codec, options = PYAV_CODECS[encoder]
    import av

    try:
        av.codec.Codec(encoder, "w")
    except Exception:  # this PyAV build has no such encoder: nothing to decode
        pytest.skip(f"PyAV here has no {encoder} encoder")
    _check(_with_video(tmp_path, codec, _pyav_writer(episode_frames, encoder, options)), episode_frames)


def test_opencv_decodes_its_own_mp4v_writer(tmp_path, episode_frames):
    import cv2

    def write(path: Path) -> None:
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (WIDTH, HEIGHT))
        assert writer.isOpened()
        for frame in episode_frames:
            writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
        writer.release()

    _check(_with_video(tmp_path, "mpeg4", write), episode_frames)


def test_a_v3_episode_is_found_at_its_offset_in_a_shared_video():
    """v3.0 puts both episodes in one AV1 file; episode 0 starts at 0 s, episode 1 at its from_timestamp 0.2 s."""
    base = {"depth_key": "observation.depth", "base_pose_key": "observation.base_pose"}
    first = read_lerobot_episode(_config(V30, "observation.images.head", episode=0, views=2, **base))
    second = read_lerobot_episode(_config(V30, "observation.images.head", episode=1, views=2, **base))
    # episode 0 holds views 4, 3 of the leg; episode 1 views 0..4, so its frames 3, 4 are views 3, 4
    a, b = (obs.rgb.astype(int) for obs in first.episode.observations)
    c, d = (obs.rgb.astype(int) for obs in second.episode.observations)
    assert np.abs(a - d).mean() < MEAN_ERROR and np.abs(b - c).mean() < MEAN_ERROR
    assert np.abs(a - c).mean() > 10  # and not each other's
