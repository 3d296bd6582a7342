"""A standard episode folder from one episode of a LeRobot dataset: K frames, their camera, their poses.

``run(cfg)`` opens the dataset (``lerobot_format``: info.json checked, every path kept inside the folder),
checks each named feature's dtype and shape before reading a row, reads the episode's light columns to choose
K frames (the newest at or before ``--before``, ``--stride`` apart), then reads only those frames' pixels
(``lerobot_frames``), turns them into ``View`` objects with the poses and intrinsics the user named
(``lerobot_poses``: LeRobot has none of its own) and writes the episode through ``make_episode`` (every check
of the public API, the camera-mount check included) and ``save_episode``, as ``bag to-episode`` does.

LeRobot's ``timestamp`` counts from the episode's start, not from an epoch, so the views carry no stamp and the
goal is stamped ``0, 0`` (tf2's "latest"); the frames' indices and times are kept in ``episode.json``'s extras.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .lerobot_errors import FeatureError, LeRobotError
from .lerobot_format import NUMERIC_DTYPES, DatasetInfo, Feature, open_dataset
from .lerobot_frames import decode_image, episode_rows, numeric_values, video_frames
from .lerobot_index import locate_episode
from .lerobot_poses import base_poses, camera_poses, parse_intrinsics, parse_key

TIMESTAMP_TOLERANCE_S = 1e-4  # LeRobot's own tolerance_s: float32 timestamps of frame k / fps


@dataclass(frozen=True)
class LeRobotEpisodeConfig:
    """``unilm-nav lerobot to-episode``: which dataset, episode and features, which K frames, the task, where.

    ``camera_pose_key`` ``None`` needs ``camera_from_mount``: ``T_world_cam`` is then the base pose times the
    robot's camera mount (a camera fixed on the base; the mount check then passes by construction).
    ``before``: seconds from the episode's start (its ``timestamp``); default its last frame.
    """

    dataset: str
    episode: int
    rgb_key: str
    depth_key: str
    intrinsics: str
    base_pose_key: str
    camera_pose_key: str | None = None
    camera_from_mount: bool = False
    quaternion_order: str = "xyzw"
    out: str = ""  # read_lerobot_episode does not need it
    task: str = "pick"
    object_name: str = ""
    receptacle_name: str = ""
    instruction: str = ""
    robot: str = "stretch"
    views: int = 5
    stride: int = 1
    before: float | None = None
    world_frame: str = "map"
    depth_format: str = "npy"
    overwrite: bool = False
    episode_id: str = ""


@dataclass(frozen=True)
class LeRobotEpisodeReport:
    """What :func:`run` wrote and from what: the folder, the episode, the chosen frames and their times."""

    out: Path | None  # None until written
    episode: object  # engine.episode.Episode
    version: str
    episode_index: int
    episode_frames: int
    frame_indices: tuple[int, ...]
    timestamps: tuple[float, ...]
    warnings: tuple[str, ...] = ()

    def summary(self) -> str:
        span = self.timestamps[-1] - self.timestamps[0]
        return (
            f"wrote {self.out or '(not written)'}: {len(self.frame_indices)} views over {span:.2f} s, frames "
            f"{list(self.frame_indices)} of episode {self.episode_index} ({self.episode_frames} frames, LeRobot {self.version})"
        )


def _feature(info: DatasetInfo, key: str, flag: str, kinds: str) -> Feature:
    if key in info.features:
        return info.features[key]
    import difflib

    fits = [
        name
        for name, ft in info.features.items()
        if (ft.dtype in ("image", "video")) == (kinds == "image")
        and name not in ("timestamp", "frame_index", "episode_index", "index", "task_index")
    ]
    near = difflib.get_close_matches(key, list(info.features), n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise FeatureError(
        info.root,
        f"{flag} {key}",
        f"no such feature{hint}; the {kinds} features: {', '.join(fits) or 'none'}",
    )


def _check_visual(info: DatasetInfo, ft: Feature, flag: str, depth: bool) -> None:
    if depth and ft.dtype == "video":
        raise FeatureError(
            info.root,
            f"{flag} {ft.name}",
            "is a video feature: video codecs quantise depth (and LeRobot's depth video is log-quantised to 12 bits); "
            "store depth as a 16-bit PNG image feature (millimetres) or a float32 array feature (metres)",
        )
    if not depth and ft.dtype not in ("image", "video"):
        raise FeatureError(
            info.root, f"{flag} {ft.name}", f"is {ft.describe()}, not an image or video feature"
        )
    if depth and ft.dtype != "image" and (ft.dtype not in NUMERIC_DTYPES or ft.dtype == "bool"):
        raise FeatureError(
            info.root,
            f"{flag} {ft.name}",
            f"is {ft.describe()}: depth is an image feature (16-bit PNG, mm) or a numeric array",
        )
    if depth and ft.dtype in NUMERIC_DTYPES and ft.dtype not in ("float16", "float32", "float64", "uint16"):
        raise FeatureError(
            info.root,
            f"{flag} {ft.name}",
            f"is {ft.describe()}: a depth array is float (metres) or uint16 (millimetres)",
        )


def _check_numeric(info: DatasetInfo, ft: Feature, flag: str) -> None:
    if ft.dtype not in NUMERIC_DTYPES or ft.dtype == "bool":
        raise FeatureError(info.root, f"{flag} {ft.name}", f"is {ft.describe()}, not a numeric feature")


def choose_frames(
    info: DatasetInfo, cfg: LeRobotEpisodeConfig, frame_index: np.ndarray, timestamps: np.ndarray
) -> np.ndarray:
    """Row numbers of the K frames: the ``views`` newest at or before ``before``, ``stride`` apart, oldest first."""
    rows = np.arange(len(timestamps))
    if cfg.before is not None:
        rows = rows[timestamps <= cfg.before + TIMESTAMP_TOLERANCE_S]
    chosen = rows[::-1][:: cfg.stride][: cfg.views][::-1]
    if len(chosen) < cfg.views:
        when = "" if cfg.before is None else f" at or before --before {cfg.before:g} s"
        raise LeRobotError(
            info.root,
            f"--episode {cfg.episode}",
            f"has {len(rows)} frames{when} ({len(timestamps)} in all, {timestamps[-1]:.2f} s at {info.fps:g} fps): "
            f"{cfg.views} views {cfg.stride} frames apart need {(cfg.views - 1) * cfg.stride + 1}",
        )
    return chosen


def _pixels(info: DatasetInfo, entry, ft: Feature, table, frames: list[int], times: list[float], depth: bool):
    """The chosen frames' pixels of an image, video or (depth) array feature; ``table`` holds their rows."""
    if ft.dtype == "video":
        path, start = entry.videos[ft.name]
        return video_frames(info, path, ft, [start + t for t in times], frames)
    if ft.dtype == "image":
        cells = table.column(ft.name).to_pylist()
        return [decode_image(info, cell, ft, frame, depth=depth) for cell, frame in zip(cells, frames)]
    values = numeric_values(info, table, ft, info.relative(entry.data_file))
    return [np.squeeze(v) for v in values]


def read_lerobot_episode(cfg: LeRobotEpisodeConfig) -> LeRobotEpisodeReport:
    """Open the dataset, choose and check the K frames: the ``Episode`` in memory (``out`` is ``None``), for a
    caller that hands it to ``Navigator.run`` without a folder."""
    from ..api_inputs import View
    from ..episode import Task

    task = Task(cfg.task, cfg.object_name, cfg.receptacle_name, cfg.instruction)  # a bad task: refused first
    info = open_dataset(cfg.dataset)
    if cfg.views < 1 or cfg.stride < 1:
        raise LeRobotError(
            info.root, "--views/--stride", f"must be positive, got {cfg.views} views, stride {cfg.stride}"
        )
    if cfg.quaternion_order not in ("xyzw", "wxyz"):
        raise LeRobotError(
            info.root, "--quaternion-order", f"must be xyzw or wxyz, got {cfg.quaternion_order!r}"
        )
    if (cfg.camera_pose_key is None) != cfg.camera_from_mount:
        raise LeRobotError(
            info.root,
            "--camera-pose-key",
            "give the camera pose feature, or --camera-from-mount (not both, not neither)",
        )
    rgb = _feature(info, cfg.rgb_key, "--rgb-key", "image")
    depth = _feature(info, cfg.depth_key, "--depth-key", "image")
    _check_visual(info, rgb, "--rgb-key", depth=False)
    _check_visual(info, depth, "--depth-key", depth=True)
    pose_specs = {"--base-pose-key": parse_key(cfg.base_pose_key, "--base-pose-key", info.root)}
    if cfg.camera_pose_key is not None:
        pose_specs["--camera-pose-key"] = parse_key(cfg.camera_pose_key, "--camera-pose-key", info.root)
    pose_features = {flag: _feature(info, spec.key, flag, "numeric") for flag, spec in pose_specs.items()}
    for flag, ft in pose_features.items():
        _check_numeric(info, ft, flag)
    intrinsics = parse_intrinsics(cfg.intrinsics, info.root)
    entry = locate_episode(info, cfg.episode)

    light = episode_rows(info, entry, [ft.name for ft in pose_features.values()])
    frame_index, timestamps = (
        light.column("frame_index").to_numpy(),
        light.column("timestamp").to_numpy().astype(np.float64),
    )
    chosen = choose_frames(info, cfg, frame_index, timestamps)
    frames, times = [int(frame_index[r]) for r in chosen], [float(timestamps[r]) for r in chosen]
    rel = info.relative(entry.data_file)
    poses = {}
    for flag, spec in pose_specs.items():
        ft = pose_features[flag]
        values = spec.select(numeric_values(info, light, ft, rel)[chosen])
        described = ft.describe() + (
            f", [{'' if spec.start is None else spec.start}:{'' if spec.stop is None else spec.stop}]"
            if spec.text != spec.key
            else ""
        )
        poses[flag] = (
            base_poses(values, spec, described, info.root)
            if flag == "--base-pose-key"
            else camera_poses(values, spec, described, cfg.quaternion_order, info.root, frames)
        )
    chosen_index = [int(light.column("index")[int(r)].as_py()) for r in chosen]
    inline = [ft.name for ft in (rgb, depth) if ft.dtype != "video"]
    heavy = episode_rows(info, entry, inline, indices=chosen_index) if inline else None
    if heavy is not None and heavy.column("frame_index").to_pylist() != frames:
        raise LeRobotError(
            info.root,
            rel,
            f"the rows of index {chosen_index} are frames {heavy.column('frame_index').to_pylist()}, not {frames}",
        )
    rgbs = _pixels(info, entry, rgb, heavy, frames, times, depth=False)
    depths = _pixels(info, entry, depth, heavy, frames, times, depth=True)

    warnings = []
    if cfg.camera_from_mount:
        from ..geometry.frames import base_pose_to_matrix
        from ..robots import get_robot

        T_base_cam = get_robot(cfg.robot).T_base_cam()
        poses["--camera-pose-key"] = [
            base_pose_to_matrix(*pose) @ T_base_cam for pose in poses["--base-pose-key"]
        ]
        warnings.append(
            f"T_world_cam from the base pose and {cfg.robot}'s camera mount: right only for a camera fixed on the base"
        )
    views = [
        View(rgb_k, depth_k, intrinsics, T, base)
        for rgb_k, depth_k, T, base in zip(rgbs, depths, poses["--camera-pose-key"], poses["--base-pose-key"])
    ]
    episode = _episode(cfg, info, task, views, entry, frames, times)
    return LeRobotEpisodeReport(
        None, episode, info.version, entry.index, entry.length, tuple(frames), tuple(times), tuple(warnings)
    )


def _episode(cfg: LeRobotEpisodeConfig, info: DatasetInfo, task, views, entry, frames, times):
    from ..api_inputs import make_episode
    from ..episode import EpisodeError

    try:
        episode = make_episode(task, cfg.robot, views, world_frame=cfg.world_frame, episode_id=cfg.episode_id)
    except EpisodeError as exc:
        raise LeRobotError(
            info.root,
            f"{exc.field} (views oldest first: frames {frames} of episode {entry.index})",
            exc.problem,
        ) from None
    source = {
        "lerobot_dataset": str(info.root),
        "codebase_version": info.version,
        "episode_index": entry.index,
        "frame_indices": frames,
        "timestamps_s": times,
        "lerobot_tasks": list(entry.tasks),
        "rgb_key": cfg.rgb_key,
        "depth_key": cfg.depth_key,
        "camera_pose_key": cfg.camera_pose_key if cfg.camera_pose_key is not None else "(camera mount)",
        "base_pose_key": cfg.base_pose_key,
        "intrinsics": cfg.intrinsics,
        "stride": cfg.stride,
        "before": cfg.before,
    }
    return dataclasses.replace(episode, extras={**episode.extras, "source": source})


def write_episode(cfg: LeRobotEpisodeConfig, report: LeRobotEpisodeReport) -> LeRobotEpisodeReport:
    """Save ``report``'s episode to ``cfg.out`` (``episode.json`` last); the report with ``out`` set."""
    from ..episode import save_episode

    out = Path(cfg.out)
    if not cfg.out:
        raise LeRobotError(cfg.dataset, "--out", "give the folder to write the episode to")
    if out.exists() and not out.is_dir():
        raise LeRobotError(out, "--out", "is a file; give a folder for the episode")
    try:
        saved = save_episode(report.episode, out, depth_format=cfg.depth_format, overwrite=cfg.overwrite)
    except FileExistsError:
        raise LeRobotError(out, "--out", "already holds an episode; pass --overwrite to replace it") from None
    return dataclasses.replace(report, out=saved)


def run(cfg: LeRobotEpisodeConfig) -> LeRobotEpisodeReport:
    """``unilm-nav lerobot to-episode``: :func:`read_lerobot_episode`, then :func:`write_episode` to ``cfg.out``."""
    return write_episode(cfg, read_lerobot_episode(cfg))
