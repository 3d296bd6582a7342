"""Malformed bags (written by rosbags' writers with one fault each) get a typed error naming the topic or
frame, printed by ``unilm-nav bag to-episode`` as one line with exit status 2."""

from __future__ import annotations

import dataclasses

import pytest
from unilm_nav.engine.cli import main
from unilm_nav.engine.robot_logs.errors import (
    BagError,
    BagTopicError,
    CameraInfoError,
    ImageEncodingError,
    StampSyncError,
    TfLookupError,
)
from unilm_nav.engine.robot_logs.synthetic_bag import (
    COLOR_INFO_TOPIC,
    COMPRESSED_TOPIC,
    DEPTH_FRAME,
    DEPTH_TOPICS,
    NS,
    RGB_TOPIC,
)
from unilm_nav.engine.robot_logs.to_episode import BagEpisodeConfig, read_episode

from unilm_nav.errors import UserError

SHORT = {"dwell_frames": 3, "move_frames": 2, "tail_frames": 2}  # 24 frames a topic: quick to write
D16, D32 = DEPTH_TOPICS["16UC1"], DEPTH_TOPICS["32FC1"]

CASES = {
    # name: (BagSpec fields, config changes, error type, what the message must name)
    "no map->odom": (
        {"omit_tf": ("odom",)},
        {"world_frame": "map"},
        TfLookupError,
        ["frame 'map'", "is in no transform on /tf or /tf_static", "odom"],
    ),
    "no camera mount": (
        {"omit_tf": ("camera_link",)},
        {},
        TfLookupError,
        ["'map' hangs under 'map'", "'camera_color_optical_frame' under 'camera_link'"],
    ),
    "depth half a frame late": (
        {"depth_shift_s": 0.0125},
        {},
        StampSyncError,  # 16.5 +- 3.5 ms after the RGB
        [RGB_TOPIC, D16, "within 10 ms", "nearest 1", "--sync-tolerance"],
    ),
    "depth on another clock": ({"depth_shift_s": 3.0}, {}, StampSyncError, [RGB_TOPIC, D16, "nearest 2"]),
    "depth topic as rgb": (
        {},
        {"rgb_topic": D16},
        ImageEncodingError,
        [D16, "'16UC1' is not an RGB encoding", "--depth-topic"],
    ),
    "rgb topic as depth": (
        {},
        {"depth_topic": RGB_TOPIC},
        ImageEncodingError,
        [RGB_TOPIC, "'rgb8' is not a depth encoding", "--rgb-topic"],
    ),
    "jpeg as depth": (
        {"compressed_format": "jpeg"},
        {"depth_topic": COMPRESSED_TOPIC},
        ImageEncodingError,
        [COMPRESSED_TOPIC, "'rgb8; jpeg compressed bgr8' is not a depth format"],
    ),
    "no camera info": (
        {"camera_info": False},
        {},
        CameraInfoError,
        [COLOR_INFO_TOPIC, "no such topic", "CameraInfo topics: none"],
    ),
    "camera info of another size": (
        {"camera_info_size": (640, 480)},
        {},
        CameraInfoError,
        [COLOR_INFO_TOPIC, "640x480 image but the images are 240x320"],
    ),
    "depth not registered": (
        {"depth_frame": DEPTH_FRAME},
        {},
        BagTopicError,
        [D16, f"'{DEPTH_FRAME}', 0.015 m", "not registered"],
    ),
    "no such topic": (
        {},
        {"rgb_topic": "/camera/rgb/image_raw"},
        BagTopicError,
        ["/camera/rgb/image_raw", "no such topic", RGB_TOPIC, COMPRESSED_TOPIC],
    ),
    "odometry as rgb": ({}, {"rgb_topic": "/odom"}, BagTopicError, ["/odom", "is nav_msgs/msg/Odometry"]),
    "too few frames": ({}, {"stride": 10}, StampSyncError, ["24 synced RGB-D frames", "need 41"]),
    "before the first frame": (
        {},
        {"before": "0.1"},
        StampSyncError,
        ["0 synced RGB-D frames", "--before 0.1"],
    ),
}


def _args(cfg: BagEpisodeConfig) -> list[str]:
    args = [
        "bag",
        "to-episode",
        cfg.bag,
        "--rgb-topic",
        cfg.rgb_topic,
        "--depth-topic",
        cfg.depth_topic,
        "--camera-info-topic",
        cfg.camera_info_topic,
        "--out",
        cfg.out,
        "--object",
        cfg.object_name,
        "--receptacle",
        cfg.receptacle_name,
        "--stride",
        str(cfg.stride),
    ]
    for flag, value in (("--world-frame", cfg.world_frame), ("--before", cfg.before)):
        if value is not None:
            args += [flag, value]
    return args


@pytest.mark.parametrize("case", list(CASES))
def test_a_malformed_bag_gets_a_typed_error_naming_it(tmp_path, write_bag, capsys, case):
    spec, changes, error, names = CASES[case]
    bag = write_bag("sqlite3", **SHORT, **spec)
    cfg = BagEpisodeConfig(
        **{
            "bag": str(bag.path),
            "rgb_topic": RGB_TOPIC,
            "depth_topic": D16,
            "camera_info_topic": COLOR_INFO_TOPIC,
            "out": str(tmp_path / "episode"),
            "object_name": "box",
            "receptacle_name": "cabinet",
            **changes,
        }
    )
    with pytest.raises(error) as caught:
        read_episode(cfg)
    message = str(caught.value)
    assert isinstance(caught.value, UserError) and message.startswith(f"{bag.path}: ")
    for name in names:
        assert name in message, (name, message)
    assert main(_args(cfg)) == 2
    err = capsys.readouterr().err
    assert err == f"unilm-nav bag: {message}\n"
    assert not (tmp_path / "episode").exists()


def test_without_map_the_default_world_is_odom(tmp_path, write_bag):
    bag = write_bag("mcap", **SHORT, omit_tf=("odom",))
    report = read_episode(
        BagEpisodeConfig(
            str(bag.path),
            RGB_TOPIC,
            D32,
            str(tmp_path / "e"),
            object_name="box",
            receptacle_name="cabinet",
            stride=bag.stride,
        )
    )
    assert report.world_frame == "odom" and report.episode.extras["world_frame"] == "odom"


def test_what_is_not_a_bag_is_refused_by_name(tmp_path, capsys):
    (tmp_path / "folder").mkdir()
    for path, text in (
        (tmp_path / "folder", "metadata.yaml: missing"),
        (tmp_path / "nothing.bag", "does not exist"),
    ):
        with pytest.raises(BagError, match=text):
            read_episode(
                BagEpisodeConfig(
                    str(path),
                    RGB_TOPIC,
                    D16,
                    str(tmp_path / "e"),
                    object_name="box",
                    receptacle_name="cabinet",
                )
            )
        assert main(["bag", "info", str(path)]) == 2
        assert text in capsys.readouterr().err
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\nnot a bag")
    with pytest.raises(BagError, match="cannot be read as a bag"):
        read_episode(
            BagEpisodeConfig(
                str(broken), RGB_TOPIC, D16, str(tmp_path / "e"), object_name="box", receptacle_name="cabinet"
            )
        )


def test_an_existing_episode_is_kept_unless_overwrite(tmp_path, robot_bags, capsys):
    bag = robot_bags["sqlite3"]
    args = [
        "bag",
        "to-episode",
        str(bag.path),
        "--rgb-topic",
        RGB_TOPIC,
        "--depth-topic",
        D32,
        "--out",
        str(tmp_path),
        "--object",
        "box",
        "--receptacle",
        "cabinet",
    ]
    assert main(args) == 0 and main(args) == 2
    assert "already holds an episode; pass --overwrite" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0
    assert main(args[:-4] + ["--task", "grab", "--object", "box", "--receptacle", "cabinet"]) == 2
    assert "'grab' is not a task kind" in capsys.readouterr().err


def test_relative_before_on_a_simulation_clock_says_to_give_a_stamp(tmp_path, write_bag):
    bag = write_bag(
        "sqlite3", **SHORT, start_sec=12, receive_offset_s=1.7e9
    )  # stamps in sim time, received in wall time
    cfg = BagEpisodeConfig(
        str(bag.path), RGB_TOPIC, D16, object_name="box", receptacle_name="cabinet", before="0.5"
    )
    with pytest.raises(
        StampSyncError,
        match=r"--before: 0.5 s counts from the bag's first receive time 1700000012.000 "
        r"s, but the images are stamped 12\.\d{3} s, on another clock",
    ):
        read_episode(cfg)
    stamp = bag.view_stamps_ns[-1]
    chosen = read_episode(
        dataclasses.replace(cfg, before=f"@{stamp // NS}.{stamp % NS:09d}", stride=bag.stride)
    )
    assert chosen.stamps_ns == bag.view_stamps_ns
