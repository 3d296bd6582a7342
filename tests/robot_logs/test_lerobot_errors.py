"""Wrong keys, wrong shapes and broken datasets (copies of the LeRobot-written fixtures with one fault each) get
a typed error naming the dataset and the file, feature or flag, printed by ``unilm-nav lerobot to-episode`` as
one line with exit status 2, and no episode folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from unilm_nav.engine.cli import main
from unilm_nav.engine.robot_logs.lerobot_episode import LeRobotEpisodeConfig, read_lerobot_episode
from unilm_nav.engine.robot_logs.lerobot_errors import (
    DatasetFileError,
    DatasetFormatError,
    FeatureError,
    LeRobotError,
    VideoDecodeError,
)

from unilm_nav.errors import UserError

DATA = Path(__file__).resolve().parents[1] / "data" / "lerobot"
V21, V30 = DATA / "stretch_v2.1", DATA / "stretch_v3.0"
FX, FY, CX, CY, WIDTH, HEIGHT = json.loads((DATA / "expected.json").read_text())["views"][0]["intrinsics"]
V21_DATA = "data/chunk-000/episode_000001.parquet"
V30_DATA = "data/chunk-000/file-000.parquet"
V30_VIDEO = "videos/observation.images.head/chunk-000/file-000.mp4"
V21_BASE = {"stride": 2}
V30_BASE = {"depth_key": "observation.depth", "base_pose_key": "observation.base_pose"}


def _edit_info(**changes):
    def edit(dataset: Path) -> None:
        info = json.loads((dataset / "meta/info.json").read_text())
        for key, value in changes.items():
            if key.startswith("features."):
                info["features"][key.split(".", 1)[1]] = value
            else:
                info[key] = value
        (dataset / "meta/info.json").write_text(json.dumps(info))

    return edit


def _truncate(relative: str, keep: int | None = None):
    def edit(dataset: Path) -> None:
        data = (dataset / relative).read_bytes()
        (dataset / relative).write_bytes(data[: len(data) // 2 if keep is None else keep])

    return edit


def _delete(relative: str):
    return lambda dataset: (dataset / relative).unlink()


def _link_outside(relative: str, folder: str = "outside"):
    def edit(dataset: Path) -> None:
        outside = dataset.parent / folder / Path(relative).name
        outside.parent.mkdir(exist_ok=True)
        shutil.move(dataset / relative, outside)
        (dataset / relative).symlink_to(outside)

    return edit


def _replace_images(key: str, png: np.ndarray | None):
    """Episode 1's ``key`` cells in the v2.1 data file replaced by ``png`` encoded (or by bytes that are no image)."""

    def edit(dataset: Path) -> None:
        import cv2
        import pyarrow as pa
        import pyarrow.parquet as pq

        path = dataset / V21_DATA
        table = pq.read_table(path)
        data = (
            cv2.imencode(".png", png)[1].tobytes() if png is not None else b"\x89PNG\r\n\x1a\n" + b"\0" * 64
        )
        cells = pa.array(
            [{"bytes": data, "path": "frame.png"}] * table.num_rows, type=table.schema.field(key).type
        )
        pq.write_table(table.set_column(table.schema.get_field_index(key), key, cells), path)

    return edit


def _edit_episodes_jsonl(dataset: Path) -> None:
    path = dataset / "meta/episodes.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    rows[1]["length"] = 10
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


DEPTH_8BIT = np.full((HEIGHT, WIDTH), 200, np.uint8)
CASES = {
    # name: (dataset, fault, config changes, error type, what the message must name)
    "no such rgb feature": (
        V21,
        None,
        {"rgb_key": "observation.images.front"},
        FeatureError,
        [
            "--rgb-key observation.images.front: no such feature",
            "did you mean 'observation.images.head'",
            "head_h264",
        ],
    ),
    "no such depth feature": (
        V21,
        None,
        {"depth_key": "observation.images.depth"},
        FeatureError,
        ["--depth-key", "no such"],
    ),
    "no such base pose feature": (
        V21,
        None,
        {"base_pose_key": "observation.odom"},
        FeatureError,
        ["--base-pose-key"],
    ),
    "camera pose of 4 values": (
        V30,
        None,
        {**V30_BASE, "camera_pose_key": "observation.state"},
        FeatureError,
        [
            "--camera-pose-key observation.state",
            "gives 4 values a frame (float32 [4])",
            "16 (T_world_cam",
            "7 (x y z",
        ],
    ),
    "base pose of 16 values": (
        V30,
        None,
        {**V30_BASE, "base_pose_key": "observation.camera_pose"},
        FeatureError,
        ["--base-pose-key observation.camera_pose", "gives 16 values a frame", "KEY[start:stop]"],
    ),
    "a slice of 2": (
        V21,
        None,
        {**V21_BASE, "base_pose_key": "observation.state[0:2]"},
        FeatureError,
        ["gives 2 values a frame (float32 [7], [0:2])"],
    ),
    "joint states as a camera pose": (
        V21,
        None,
        {**V21_BASE, "camera_pose_key": "observation.state"},
        FeatureError,
        ["--camera-pose-key observation.state (frame 0)", "has norm 0.8", "not 1"],
    ),
    "a depth array as rgb": (
        V30,
        None,
        {**V30_BASE, "rgb_key": "observation.depth"},
        FeatureError,
        ["--rgb-key observation.depth", "is float32 [160, 120], not an image or video feature"],
    ),
    "colour as depth": (
        V21,
        None,
        {**V21_BASE, "depth_key": "observation.images.head"},
        FeatureError,
        ["observation.images.head (frame 0)", "3-channel uint8 pixels", "16-bit PNG of millimetres"],
    ),
    "video as depth": (
        V21,
        None,
        {"depth_key": "observation.images.head_h264"},
        FeatureError,
        ["--depth-key observation.images.head_h264", "is a video feature", "quantise depth"],
    ),
    "8-bit depth png": (
        V21,
        _replace_images("observation.images.head_depth", DEPTH_8BIT),
        V21_BASE,
        FeatureError,
        ["observation.images.head_depth (frame 0)", "1-channel uint8 pixels", "hold no millimetres"],
    ),
    "undecodable image bytes": (
        V21,
        _replace_images("observation.images.head", None),
        V21_BASE,
        FeatureError,
        ["observation.images.head (frame 0)", "truncated PNG"],
    ),
    "wxyz read as xyzw": (
        V21,
        None,
        {**V21_BASE, "quaternion_order": "wxyz"},
        LeRobotError,
        [
            "views[0].T_world_cam (views oldest first: frames [0, 2, 4, 6, 8] of episode 1)",
            "rad from where base_pose",
        ],
    ),
    "intrinsics of another resolution": (
        V21,
        None,
        {**V21_BASE, "intrinsics": "525,525,320,240"},
        LeRobotError,
        ["views[0].intrinsics", "intrinsics of another resolution"],
    ),
    "intrinsics neither numbers nor a file": (
        V21,
        None,
        {"intrinsics": "1,2,3"},
        LeRobotError,
        ["--intrinsics: '1,2,3' is neither fx,fy,cx,cy"],
    ),
    "no such episode (v2.1)": (
        V21,
        None,
        {"episode": 7},
        DatasetFormatError,
        ["--episode: 7 is not an episode", "0..1 (2)"],
    ),
    "no such episode (v3.0)": (
        V30,
        None,
        {**V30_BASE, "episode": 7},
        DatasetFormatError,
        ["7 is not an episode", "0..1 (2)"],
    ),
    "too few frames": (
        V21,
        None,
        {"views": 6, "stride": 2},
        LeRobotError,
        ["--episode 1: has 9 frames", "need 11"],
    ),
    "corrupt v2.1 parquet": (
        V21,
        _truncate(V21_DATA),
        {},
        DatasetFileError,
        [V21_DATA, "is not a readable Parquet file"],
    ),
    "corrupt v3.0 parquet": (
        V30,
        _truncate(V30_DATA, 100),
        V30_BASE,
        DatasetFileError,
        [V30_DATA, "not a readable Parquet"],
    ),
    "corrupt episodes parquet": (
        V30,
        _truncate("meta/episodes/chunk-000/file-000.parquet"),
        V30_BASE,
        DatasetFileError,
        ["meta/episodes/chunk-000/file-000.parquet", "not a readable Parquet"],
    ),
    "missing video": (
        V30,
        _delete(V30_VIDEO),
        V30_BASE,
        DatasetFileError,
        [V30_VIDEO, "is missing: the video of"],
    ),
    "truncated video": (
        V30,
        _truncate(V30_VIDEO, 2000),
        V30_BASE,
        VideoDecodeError,
        [V30_VIDEO, "codec av1"],
    ),
    "data file linked outside": (
        V21,
        _link_outside(V21_DATA),
        {},
        DatasetFileError,
        [V21_DATA, "outside the dataset folder"],
    ),
    "a Hugging Face cache snapshot": (
        V21,
        _link_outside(V21_DATA, "blobs"),
        {},
        DatasetFileError,
        [
            V21_DATA,
            "outside the dataset folder",
            "links its files into ../../blobs: download with --local-dir",
        ],
    ),
    "video linked outside": (
        V30,
        _link_outside(V30_VIDEO),
        V30_BASE,
        DatasetFileError,
        [V30_VIDEO, "outside the dataset"],
    ),
    "data_path out of the folder": (
        V21,
        _edit_info(data_path="../data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"),
        {},
        DatasetFileError,
        ["'../data/chunk-000/episode_000001.parquet' must be a relative path inside the dataset folder"],
    ),
    "data_path with another field": (
        V21,
        _edit_info(data_path="data/{secret}.parquet"),
        {},
        DatasetFormatError,
        ["meta/info.json: data_path", "using only ['episode_chunk', 'episode_index']"],
    ),
    "no info.json": (
        V21,
        _delete("meta/info.json"),
        {},
        DatasetFormatError,
        ["meta/info.json: is missing: not a LeRobot"],
    ),
    "codebase v1.6": (
        V21,
        _edit_info(codebase_version="v1.6"),
        {},
        DatasetFormatError,
        ["'v1.6' is not a layout", "v1"],
    ),
    "a shape the data does not have": (
        V30,
        _edit_info(
            **{"features.observation.camera_pose": {"dtype": "float64", "shape": [12], "names": None}}
        ),
        V30_BASE,
        DatasetFormatError,
        [V30_DATA, "holds 16 values a frame, but meta/info.json says shape [12]"],
    ),
    "a feature without its column": (
        V21,
        _edit_info(**{"features.observation.odom": {"dtype": "float32", "shape": [3], "names": None}}),
        {"base_pose_key": "observation.odom"},
        DatasetFormatError,
        [V21_DATA, "has no column 'observation.odom'"],
    ),
    "episodes metadata and rows disagree": (
        V21,
        _edit_episodes_jsonl,
        {},
        DatasetFormatError,
        ["holds 9 rows of episode 1, but the episodes metadata says 10 frames"],
    ),
}


def _config(dataset: Path, out: Path, **changes) -> LeRobotEpisodeConfig:
    fields = {
        "dataset": str(dataset),
        "episode": 1,
        "rgb_key": "observation.images.head",
        "depth_key": "observation.images.head_depth",
        "intrinsics": f"{FX!r},{FY!r},{CX!r},{CY!r}",
        "base_pose_key": "observation.state[0:3]",
        "camera_pose_key": "observation.camera_pose",
        "object_name": "box",
        "receptacle_name": "cabinet",
        "out": str(out),
    }
    return LeRobotEpisodeConfig(**{**fields, **changes})


def _args(cfg: LeRobotEpisodeConfig) -> list[str]:
    args = ["lerobot", "to-episode", cfg.dataset, "--episode", str(cfg.episode), "--out", cfg.out]
    for flag, value in (
        ("--rgb-key", cfg.rgb_key),
        ("--depth-key", cfg.depth_key),
        ("--intrinsics", cfg.intrinsics),
        ("--base-pose-key", cfg.base_pose_key),
        ("--camera-pose-key", cfg.camera_pose_key),
        ("--quaternion-order", cfg.quaternion_order),
        ("--views", cfg.views),
        ("--stride", cfg.stride),
        ("--object", cfg.object_name),
        ("--receptacle", cfg.receptacle_name),
    ):
        args += [flag, str(value)]
    return args


@pytest.mark.parametrize("case", list(CASES))
def test_a_wrong_key_or_broken_dataset_gets_a_typed_error_naming_it(tmp_path, capsys, case):
    source, fault, changes, error, names = CASES[case]
    dataset = tmp_path / source.name
    shutil.copytree(source, dataset)
    if fault is not None:
        fault(dataset)
    cfg = _config(dataset, tmp_path / "episode", **changes)
    with pytest.raises(error) as caught:
        read_lerobot_episode(cfg)
    message = str(caught.value)
    assert isinstance(caught.value, UserError) and "\n" not in message
    assert message.startswith(f"{dataset.resolve()}: "), message
    for name in names:
        assert name in message, (name, message)
    assert main(_args(cfg)) == 2
    assert capsys.readouterr().err == f"unilm-nav lerobot: {message}\n"
    assert not (tmp_path / "episode").exists()


def test_a_folder_that_is_not_there_or_not_a_dataset(tmp_path, capsys):
    assert main(["lerobot", "info", str(tmp_path / "nothing")]) == 2
    assert capsys.readouterr().err == (
        f"unilm-nav lerobot: {tmp_path / 'nothing'}: folder: does not exist; give a LeRobot dataset folder "
        "(the one holding meta/info.json)\n"
    )
    shutil.copytree(V30, tmp_path / "datasets" / "stretch")
    assert main(["lerobot", "info", str(tmp_path / "datasets")]) == 2
    assert "not a LeRobot dataset folder; the datasets below it: stretch" in capsys.readouterr().err


def test_camera_pose_key_and_camera_from_mount_exclude_each_other(tmp_path):
    with pytest.raises(LeRobotError, match="not both, not neither"):
        read_lerobot_episode(_config(V21, tmp_path / "e", camera_from_mount=True))
