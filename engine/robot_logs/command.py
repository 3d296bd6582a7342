"""``unilm-nav bag info BAG`` and ``unilm-nav bag to-episode BAG ...``: a robot's bag to a standard episode
(and ``unilm-nav lerobot ...``, registered from ``lerobot_command.py``).

Cheap to import (rosbags, cv2 and numpy load inside the handlers), as ``engine/cli.py`` asks.
"""

from __future__ import annotations

import argparse
import json
import sys

from .defaults import DEFAULT_BASE_FRAME, SYNC_TOLERANCE_S, TF_NEAREST_TOLERANCE_S


def _info(args: argparse.Namespace) -> int:
    from .info import format_info, run_info

    info = run_info(args.bag)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def config_from_args(args: argparse.Namespace):
    from .to_episode import BagEpisodeConfig

    return BagEpisodeConfig(
        bag=args.bag,
        rgb_topic=args.rgb_topic,
        depth_topic=args.depth_topic,
        out=args.out,
        task=args.task,
        object_name=args.object,
        receptacle_name=args.receptacle,
        instruction=args.instruction,
        robot=args.robot,
        camera_info_topic=args.camera_info_topic,
        views=args.views,
        stride=args.stride,
        before=args.before,
        world_frame=args.world_frame,
        base_frame=args.base_frame,
        camera_frame=args.camera_frame,
        sync_tolerance_s=args.sync_tolerance_ms / 1000.0,
        tf_tolerance_s=args.tf_tolerance_ms / 1000.0,
        depth_format=args.depth_format,
        overwrite=args.overwrite,
        episode_id=args.episode_id,
    )


def _to_episode(args: argparse.Namespace) -> int:
    from .to_episode import run

    report = run(config_from_args(args))
    for warning in report.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(report.summary())
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    bag = subparsers.add_parser(
        "bag", help="read a robot's ROS 1 / ROS 2 (sqlite3, MCAP) bag (docs/own_robot.md)"
    )
    commands = bag.add_subparsers(dest="bag_command", required=True)
    info = commands.add_parser(
        "info", help="topics, types, counts, rates, image encodings and the tf tree of a bag"
    )
    info.add_argument("bag", help="a ROS 1 .bag file, a ROS 2 bag folder, or one .db3 / .mcap file")
    info.add_argument("--json", action="store_true", help="the summary as JSON")
    info.set_defaults(handler=_info)

    to = commands.add_parser(
        "to-episode", help="write K synced RGB-D frames of a bag, posed by its tf, as an episode"
    )
    to.add_argument("bag", help="a ROS 1 .bag file, a ROS 2 bag folder, or one .db3 / .mcap file")
    to.add_argument(
        "--rgb-topic",
        required=True,
        help="sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8) or CompressedImage (jpeg, png)",
    )
    to.add_argument(
        "--depth-topic",
        required=True,
        help="depth registered to the RGB image: Image 16UC1 (mm) / 32FC1 "
        "(m), or CompressedImage 'compressedDepth png'",
    )
    to.add_argument(
        "--camera-info-topic", help="sensor_msgs/CameraInfo (default: camera_info beside --rgb-topic)"
    )
    to.add_argument("--out", required=True, help="episode folder to write")
    to.add_argument("--views", type=int, default=5, help="K, the number of views (default 5)")
    to.add_argument(
        "--stride",
        type=int,
        default=1,
        help="take every N-th synced frame, counting back from the newest (default 1: consecutive)",
    )
    to.add_argument(
        "--before",
        help="only frames stamped at or before this: seconds from the bag's start (12.5) or "
        "an absolute stamp after @ (@1700000012.5); default the bag's end",
    )
    to.add_argument(
        "--world-frame", help="the frame poses are in and the goal is sent in (default: map, else odom)"
    )
    to.add_argument(
        "--base-frame", default=DEFAULT_BASE_FRAME, help=f"the base's frame (default {DEFAULT_BASE_FRAME})"
    )
    to.add_argument(
        "--camera-frame", help="the camera's optical frame (default: the RGB images' header.frame_id)"
    )
    to.add_argument("--task", default="pick", help="pick or place (default pick)")
    to.add_argument("--object", required=True, help='the object, as you would name it ("red mug")')
    to.add_argument("--receptacle", required=True, help="where it is or goes (table)")
    to.add_argument("--instruction", default="", help="optional free-text instruction")
    to.add_argument(
        "--robot", default="stretch", help="registered robot whose camera mount the tf must match"
    )
    to.add_argument(
        "--sync-tolerance-ms",
        type=float,
        default=SYNC_TOLERANCE_S * 1000,
        help=f"RGB-depth stamp pairing tolerance (default {SYNC_TOLERANCE_S * 1000:g} ms)",
    )
    to.add_argument(
        "--tf-tolerance-ms",
        type=float,
        default=TF_NEAREST_TOLERANCE_S * 1000,
        help="how far before the first / after the last tf sample a stamp may be "
        f"(default {TF_NEAREST_TOLERANCE_S * 1000:g} ms)",
    )
    to.add_argument(
        "--depth-format", default="npy", choices=["npy", "png"], help="npy: float metres; png: 16-bit mm"
    )
    to.add_argument("--episode-id", default="")
    to.add_argument("--overwrite", action="store_true", help="replace an episode already in --out")
    to.set_defaults(handler=_to_episode)

    from .lerobot_command import register as register_lerobot

    register_lerobot(subparsers)  # unilm-nav lerobot ...: the other robot-log reader, beside bag
