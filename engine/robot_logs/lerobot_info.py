"""``unilm-nav lerobot info DIR``: what a LeRobot dataset holds, to choose the keys of ``lerobot to-episode``.

The codebase version, frame rate and counts from ``meta/info.json``; every feature with its dtype, shape and
(for a video) codec, and the flag it could serve or its value names; every episode's frame count, duration and LeRobot tasks from
the episodes metadata. No data or video file is read.
"""

from __future__ import annotations

from pathlib import Path

from .lerobot_format import FRAME_COLUMNS, Feature, open_dataset
from .lerobot_index import list_episodes

MAX_EPISODES_LISTED = 20  # in the text form; --json lists them all


def _notes(ft: Feature) -> str:
    """What a feature could serve as (images, depth arrays), else its value names, for choosing the keys."""
    if ft.dtype in ("image", "video"):
        channels = 1 if len(ft.shape) == 2 else min(ft.shape[0], ft.shape[-1])
        if ft.dtype == "video":
            codec = ft.info.get("video.codec", "codec unknown")
            if ft.info.get("video.is_depth_map"):
                return f"{codec} depth video (not read: store depth as a 16-bit PNG or float array)"
            return f"--rgb-key ({codec} video)" if channels == 3 else f"{codec} video of {channels} channels"
        return "--rgb-key" if channels == 3 else "--depth-key (16-bit PNG, mm)"
    if ft.name in FRAME_COLUMNS or ft.dtype == "string":
        return ""
    if len([n for n in ft.shape if n > 1]) == 2 and ft.dtype in ("float16", "float32", "float64", "uint16"):
        return "--depth-key (array: float m, uint16 mm)"
    names = ft.names if isinstance(ft.names, list) else []
    if isinstance(ft.names, dict):  # v2 datasets' {"motors": [...]}
        names = [n for group in ft.names.values() if isinstance(group, list) for n in group]
    text = ", ".join(map(str, names[:10])) + (", ..." if len(names) > 10 else "")
    return f"values: {text}" if text else ""


def run_info(dataset: str | Path) -> dict:
    """The dataset's summary as a JSON-ready dict (``format_info`` prints it)."""
    info = open_dataset(dataset)
    episodes = list_episodes(info)
    return {
        "dataset": str(info.root),
        "codebase_version": info.version,
        "robot_type": info.robot_type,
        "fps": info.fps,
        "total_episodes": info.total_episodes,
        "total_frames": info.total_frames,
        "features": [
            {
                "name": ft.name,
                "dtype": ft.dtype,
                "shape": list(ft.shape),
                "names": ft.names,
                **({"codec": ft.info.get("video.codec")} if ft.dtype == "video" else {}),
                "notes": _notes(ft),
            }
            for ft in info.features.values()
        ],
        "episodes": [
            {
                "episode_index": e.index,
                "length": e.length,
                "duration_s": round(e.length / info.fps, 3),
                "tasks": list(e.tasks),
            }
            for e in sorted(episodes, key=lambda e: e.index)
        ],
    }


def format_info(summary: dict) -> str:
    """Plain text of :func:`run_info`'s dict: a feature a line, then an episode a line."""
    head = (
        f"{summary['dataset']}: LeRobot {summary['codebase_version']}, {summary['total_episodes']} episodes, "
        f"{summary['total_frames']} frames at {summary['fps']:g} fps, robot_type {summary['robot_type']}"
    )
    lines = [head, "features:"]
    width = max(len(f["name"]) for f in summary["features"])
    for f in summary["features"]:
        shape = "x".join(map(str, f["shape"]))
        lines.append(f"  {f['name']:<{width}}  {f['dtype']:<8} {shape:<12} {f['notes']}".rstrip())
    lines.append("episodes:")
    for e in summary["episodes"][:MAX_EPISODES_LISTED]:
        tasks = "; ".join(e["tasks"])
        lines.append(
            f"  {e['episode_index']:>5}  {e['length']:>6} frames  {e['duration_s']:>8.2f} s  {tasks}"
        )
    more = len(summary["episodes"]) - MAX_EPISODES_LISTED
    if more > 0:
        lines.append(f"  ... and {more} more (--json lists them all)")
    return "\n".join(lines)
