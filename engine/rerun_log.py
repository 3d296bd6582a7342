"""A 3-D recording of one run for the rerun viewer: ``unilm-nav run EPISODE --rerun run.rrd``.

:func:`write_rerun_log` takes the episode and its ``PipelineResult`` and writes an ``.rrd`` file
(open it with ``rerun run.rrd``, from ``pip install 'unilm-nav[viz]'``). Everything is static (one
moment: the run), in the episode's world frame (metres, z up). The entities:

| entity | what |
| --- | --- |
| ``world`` | ``ViewCoordinates`` right-handed, z up |
| ``world/views/<k>`` | ``Transform3D``: view k's ``T_world_cam`` (OpenCV optical frame in the world) |
| ``world/views/<k>/image`` | ``Pinhole``: its intrinsics, OpenCV axes (RDF); the selected view's frustum red and thicker |
| ``world/views/<k>/image/rgb``, ``.../depth`` | the RGB image and the depth (metres, ``meter=1``) as stored |
| ``world/views/<k>/image/affordance`` | the selected view only: the affordance pixel (``Points2D``) |
| ``world/points/<k>`` | view k's depth back-projected into the world (every ``depth_stride``-th pixel, coloured by its RGB) |
| ``world/view_bases`` | where the base stood for each view (floor level); the selected one red |
| ``world/target`` | the lifted target point (``result.target_world``) |
| ``world/goal/pose`` | the goal base pose: an arrow from its origin (floor level) along its heading |
| ``world/goal/footprint`` | the robot's footprint rectangle at the goal (closed line on the floor) |
| ``run`` | a ``TextDocument``: status, selected view, pixel, goal, the failure if any |

A failed run writes what it has (the views, their points, the stages' outcome in ``run``). rerun is
imported only here and only when a recording is asked for (:func:`require_rerun`), so the engine does
not depend on it; a missing package is one line naming the extra.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from unilm_nav.errors import UserError

APPLICATION_ID = "unilm_nav"
DEPTH_STRIDE = 4  # every 4th pixel in each direction: 1/16 of the points, a few MB per 640 x 480 view
GOAL_ARROW_M = 0.5
SELECTED = (220, 30, 30)  # the colours of result.png's map (engine/map_drawing.py)
VIEW = (100, 100, 100)
TARGET = (220, 30, 30)
GOAL = (25, 90, 225)
SELECTED_LINE_WIDTH, VIEW_LINE_WIDTH = 0.012, 0.004  # scene units (metres) of the frustum lines


class RerunUnavailableError(UserError, ImportError):
    """``--rerun`` was given but rerun-sdk is not installed."""


def require_rerun():
    """The ``rerun`` module, or :class:`RerunUnavailableError` saying which extra to install."""
    try:
        import rerun
    except ImportError:
        raise RerunUnavailableError(
            "--rerun needs the rerun-sdk package, which is not installed: pip install 'unilm-nav[viz]'"
        ) from None
    return rerun


def rrd_path(text: str) -> str:
    """An argparse ``type=`` for ``--rerun``: a file ending in ``.rrd`` whose folder is not a file and
    that is not itself a folder (``cli_types``: a bad value is refused while parsing)."""
    import argparse

    from .cli_types import output_folder

    path = Path(text)
    if path.suffix != ".rrd":
        raise argparse.ArgumentTypeError(f"must be a file name ending in .rrd, got {text!r}")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
    output_folder(str(path.parent))
    return text


def depth_points_world(observation, stride: int = DEPTH_STRIDE) -> tuple[np.ndarray, np.ndarray]:
    """View ``observation``'s valid depth at every ``stride``-th pixel, back-projected into the world.

    Returns ``(points, colours)``: N x 3 float32 world metres (``T_world_cam`` applied to the OpenCV
    camera-frame points ``((u - cx) z / fx, (v - cy) z / fy, z)``) and N x 3 uint8 RGB of those pixels.
    Pixel ``(u, v)`` is the pixel's centre at integer coordinates, as ``project_point`` uses them.
    """
    from .geometry.depth import valid_depth_mask

    depth, k = observation.depth, observation.intrinsics
    vs, us = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[vs, us].astype(np.float64)
    keep = valid_depth_mask(z)
    us, vs, z = us[keep], vs[keep], z[keep]
    camera = np.stack([(us - k.cx) * z / k.fx, (vs - k.cy) * z / k.fy, z], axis=1)
    T = observation.T_world_cam
    world = camera @ T[:3, :3].T + T[:3, 3]
    return world.astype(np.float32), observation.rgb[vs, us]


def footprint_outline(robot, pose) -> np.ndarray:
    """The footprint rectangle of ``robot`` at base pose ``(x, y, theta)``: 5 x 3 world points on the
    floor (the first corner repeated to close it), front-left first, counter-clockwise."""
    x, y, theta = (float(v) for v in pose)
    c, s = math.cos(theta), math.sin(theta)
    half_l, half_w = robot.footprint_length / 2, robot.footprint_width / 2
    corners = [(half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w), (half_l, half_w)]
    return np.array([(x + c * a - s * b, y + s * a + c * b, 0.0) for a, b in corners])


def _summary(episode, result) -> str:
    lines = [
        f"episode {episode.episode_id}: {episode.robot} {episode.task.kind} "
        f"'{episode.task.object_name}' / '{episode.task.receptacle_name}', {episode.num_views} views",
        f"status: {result.status}" + (f" ({result.failed_stage}: {result.failure})" if not result.ok else ""),
        f"selected view: {result.selected_view}, affordance pixel: {result.affordance_pixel}",
        f"target_world: {result.target_world}",
        f"goal (x, y, theta) in {result.world_frame}: {result.world_pose}",
        f"arm_reach: {result.arm_reach}, arm_lift: {result.arm_lift}",
    ]
    return "\n".join(lines)


def write_rerun_log(episode, result, path: str | Path, *, depth_stride: int = DEPTH_STRIDE) -> Path:
    """Write the recording of ``result`` on ``episode`` to ``path`` (module docstring); returns it.

    Written to ``path.tmp`` and renamed when complete, so ``path`` is never a torn file.
    """
    rr = require_rerun()
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    selected = result.selected_view
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{episode.episode_id}-{result.preset}")
    rec.save(tmp)
    with rec:  # on exit the file's footer is written (rerun finalises file sinks there)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("run", rr.TextDocument(_summary(episode, result)), static=True)
        for k, obs in enumerate(episode.observations):
            chosen = k == selected
            view = f"world/views/{k}"
            T, K = obs.T_world_cam, obs.intrinsics
            rec.log(view, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
            rec.log(
                f"{view}/image",
                rr.Pinhole(
                    image_from_camera=np.array([[K.fx, 0.0, K.cx], [0.0, K.fy, K.cy], [0.0, 0.0, 1.0]]),
                    width=K.width,
                    height=K.height,
                    camera_xyz=rr.ViewCoordinates.RDF,  # OpenCV optical: x right, y down, z forward
                    color=SELECTED if chosen else VIEW,
                    line_width=SELECTED_LINE_WIDTH if chosen else VIEW_LINE_WIDTH,
                ),
                static=True,
            )
            rec.log(f"{view}/image/rgb", rr.Image(obs.rgb), static=True)
            rec.log(f"{view}/image/depth", rr.DepthImage(obs.depth, meter=1.0), static=True)
            if chosen and result.affordance_pixel is not None:
                rec.log(
                    f"{view}/image/affordance",
                    rr.Points2D([result.affordance_pixel], colors=[TARGET], radii=4.0),
                    static=True,
                )
            points, colours = depth_points_world(obs, depth_stride)
            rec.log(f"world/points/{k}", rr.Points3D(points, colors=colours, radii=0.01), static=True)
        bases = np.array([(o.base_pose[0], o.base_pose[1], 0.0) for o in episode.observations])
        colours = [SELECTED if k == selected else VIEW for k in range(episode.num_views)]
        labels = [str(k) for k in range(episode.num_views)]
        rec.log(
            "world/view_bases", rr.Points3D(bases, colors=colours, radii=0.04, labels=labels), static=True
        )
        if result.target_world is not None:
            rec.log(
                "world/target",
                rr.Points3D([result.target_world], colors=[TARGET], radii=0.04, labels=["target"]),
                static=True,
            )
        if result.world_pose is not None:
            x, y, theta = (float(v) for v in result.world_pose)
            heading = GOAL_ARROW_M * np.array([math.cos(theta), math.sin(theta), 0.0])
            rec.log(
                "world/goal/pose",
                rr.Arrows3D(origins=[[x, y, 0.0]], vectors=[heading], colors=[GOAL], labels=["goal"]),
                static=True,
            )
            outline = footprint_outline(episode.robot_config, result.world_pose)
            rec.log("world/goal/footprint", rr.LineStrips3D([outline], colors=[GOAL]), static=True)
    rec.disconnect()
    tmp.replace(path)
    return path


__all__ = [
    "RerunUnavailableError",
    "depth_points_world",
    "footprint_outline",
    "require_rerun",
    "write_rerun_log",
]
