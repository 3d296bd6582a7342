"""``unilm-nav lerobot info DIR`` and ``unilm-nav lerobot to-episode DIR ...``: a LeRobot dataset's episode to a
standard episode folder. Registered by ``command.py`` beside ``unilm-nav bag``.

Cheap to import (pyarrow, cv2 and numpy load inside the handlers), as ``engine/cli.py`` asks.
"""

from __future__ import annotations

import argparse
import json
import sys

from ..cli_types import non_negative_float, non_negative_int, output_folder, positive_int


def _info(args: argparse.Namespace) -> int:
    from .lerobot_info import format_info, run_info

    summary = run_info(args.dataset)
    print(json.dumps(summary, indent=2) if args.json else format_info(summary))
    return 0


def config_from_args(args: argparse.Namespace):
    from .lerobot_episode import LeRobotEpisodeConfig

    return LeRobotEpisodeConfig(
        dataset=args.dataset,
        episode=args.episode,
        rgb_key=args.rgb_key,
        depth_key=args.depth_key,
        intrinsics=args.intrinsics,
        base_pose_key=args.base_pose_key,
        camera_pose_key=args.camera_pose_key,
        camera_from_mount=args.camera_from_mount,
        quaternion_order=args.quaternion_order,
        out=args.out,
        task=args.task,
        object_name=args.object,
        receptacle_name=args.receptacle,
        instruction=args.instruction,
        robot=args.robot,
        views=args.views,
        stride=args.stride,
        before=args.before,
        world_frame=args.world_frame,
        depth_format=args.depth_format,
        overwrite=args.overwrite,
        episode_id=args.episode_id,
    )


def _to_episode(args: argparse.Namespace) -> int:
    from .lerobot_episode import run

    report = run(config_from_args(args))
    for warning in report.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(report.summary())
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    lerobot = subparsers.add_parser(
        "lerobot", help="read an episode of a LeRobot dataset, v2.x or v3.0 (docs/own_robot.md)"
    )
    commands = lerobot.add_subparsers(dest="lerobot_command", required=True)
    info = commands.add_parser(
        "info", help="codebase version, fps, features (dtype, shape, codec) and episodes of a dataset"
    )
    info.add_argument("dataset", help="the dataset folder (holding meta/info.json)")
    info.add_argument("--json", action="store_true", help="the summary as JSON")
    info.set_defaults(handler=_info)

    to = commands.add_parser(
        "to-episode",
        help="write K frames of one episode, with the poses and intrinsics you name, as an episode",
    )
    to.add_argument("dataset", help="the dataset folder (holding meta/info.json)")
    to.add_argument("--episode", type=non_negative_int, required=True, help="the episode_index to read")
    to.add_argument("--rgb-key", required=True, help="an image or video feature (observation.images.head)")
    to.add_argument(
        "--depth-key",
        required=True,
        help="depth registered to the RGB: a 16-bit PNG image feature (mm) or a float32 array feature (m)",
    )
    to.add_argument(
        "--intrinsics",
        required=True,
        help="fx,fy,cx,cy in pixels of the images, or a JSON / YAML file (fx..cy, a CameraInfo's k, "
        "or a ROS calibration file)",
    )
    to.add_argument(
        "--base-pose-key",
        required=True,
        help="the base's x, y, theta in the world, 3 values a frame; KEY[a:b] takes values a..b-1 of a feature",
    )
    camera = to.add_mutually_exclusive_group(required=True)
    camera.add_argument(
        "--camera-pose-key",
        help="T_world_cam of the optical frame: 16 values (4x4 row-major) or 7 (x y z qx qy qz qw); KEY[a:b] too",
    )
    camera.add_argument(
        "--camera-from-mount",
        action="store_true",
        help="no camera pose feature: the base pose times --robot's camera mount (a camera fixed on the base)",
    )
    to.add_argument(
        "--quaternion-order",
        default="xyzw",
        choices=["xyzw", "wxyz"],
        help="of a 7-value camera pose (default xyzw)",
    )
    to.add_argument("--out", required=True, type=output_folder, help="episode folder to write")
    to.add_argument("--views", type=positive_int, default=5, help="K, the number of views (default 5)")
    to.add_argument(
        "--stride",
        type=positive_int,
        default=1,
        help="take every N-th frame, counting back from the newest (default 1: consecutive)",
    )
    to.add_argument(
        "--before",
        type=non_negative_float,
        help="only frames at or before this many seconds from the episode's start (default: its last frame)",
    )
    to.add_argument(
        "--world-frame",
        default="map",
        help="the frame the poses are in and the goal is sent in (default map)",
    )
    to.add_argument("--task", default="pick", help="pick or place (default pick)")
    to.add_argument("--object", required=True, help='the object, as you would name it ("red mug")')
    to.add_argument("--receptacle", required=True, help="where it is or goes (table)")
    to.add_argument("--instruction", default="", help="optional free-text instruction")
    to.add_argument(
        "--robot", default="stretch", help="robot name or .toml file whose camera mount the poses must match"
    )
    to.add_argument(
        "--depth-format", default="npy", choices=["npy", "png"], help="npy: float metres; png: 16-bit mm"
    )
    to.add_argument("--episode-id", default="")
    to.add_argument("--overwrite", action="store_true", help="replace an episode already in --out")
    to.set_defaults(handler=_to_episode)
