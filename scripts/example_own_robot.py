"""Your own robot's RGB-D views in, a nav2 goal out: the public API end to end (docs/own_robot.md).

The views come as numpy arrays in one ``.npz`` file, oldest first (K views of H x W):

    rgb          K x H x W x 3 uint8, RGB order
    depth        K x H x W float metres, or uint16 millimetres (0 = no reading)
    K            3 x 3 (every view) or K x 3 x 3 camera matrices of these images, pixels
    T_world_cam  K x 4 x 4 OpenCV camera poses (x right, y down, z forward) in the world frame
    base_pose    K x 3 base poses (x m, y m, theta rad CCW from the world's x), REP-103 base frame
    stamps       K seconds (optional), the images' times

    python scripts/example_own_robot.py views.npz --task pick --object "red mug" --receptacle table
    python scripts/example_own_robot.py views.npz ... --preset zoom_snap_repair --backend transformers-pointer

It prints the goal as ``geometry_msgs/msg/PoseStamped`` YAML (``ros2 topic pub`` takes it) and,
with ``--json``, the goal and arm settings as JSON. Exit 0: a goal; 3: the episode failed (the
reason on stderr); 2: bad input, one line naming the array and what is wrong.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from unilm_nav import BackendError, CheckpointError, EpisodeError, Navigator, Task, View, make_episode


def views_from_npz(path: str) -> list[View]:
    """One ``View`` per image in the file; shapes are checked by ``make_episode``, not here."""
    try:
        arrays = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise EpisodeError(path, "file", f"is not a readable .npz: {error}") from None
    missing = [name for name in ("rgb", "depth", "K", "T_world_cam", "base_pose") if name not in arrays]
    if missing:
        raise EpisodeError(path, "file", f"lacks {', '.join(missing)}; it holds {', '.join(arrays.files)}")
    rgb, depth, K = arrays["rgb"], arrays["depth"], arrays["K"]
    count = len(rgb)
    per_view_K = K if K.ndim == 3 else np.broadcast_to(K, (count, 3, 3))
    stamps = arrays["stamps"] if "stamps" in arrays else [None] * count
    for name, array in (
        ("depth", depth),
        ("K", per_view_K),
        ("T_world_cam", arrays["T_world_cam"]),
        ("base_pose", arrays["base_pose"]),
        ("stamps", stamps),
    ):
        if len(array) != count:
            raise EpisodeError(path, name, f"has {len(array)} entries but rgb has {count} views")
    return [
        View(
            rgb=rgb[k],
            depth=depth[k],
            intrinsics=per_view_K[k],
            T_world_cam=arrays["T_world_cam"][k],
            base_pose=tuple(float(v) for v in arrays["base_pose"][k]),
            stamp=None if stamps[k] is None else float(stamps[k]),
        )
        for k in range(count)
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("views", help=".npz with rgb, depth, K, T_world_cam, base_pose (and stamps)")
    parser.add_argument("--task", choices=["pick", "place"], required=True)
    parser.add_argument("--object", required=True, help="the object, as you would name it to a person")
    parser.add_argument("--receptacle", required=True, help="where it is (pick) or goes (place)")
    parser.add_argument(
        "--instruction", default="", help='free text, e.g. "on the table, left of the laptop"'
    )
    parser.add_argument("--robot", default="stretch", help="a registered robot (unilm_nav.robot_names())")
    parser.add_argument(
        "--world-frame", default="map", help="the frame the poses are in (nav2's global frame)"
    )
    parser.add_argument("--model", help="checkpoint (default: the embedded model)")
    parser.add_argument(
        "--backend",
        default="transformers",
        help="transformers | vllm | replay | transformers-pointer (the embedded model's pointer head)",
    )
    parser.add_argument("--answers", help="recorded answers (replay backend)")
    parser.add_argument("--preset", default="default")
    parser.add_argument(
        "--json", action="store_true", help="print the goal and the arm settings as JSON instead"
    )
    args = parser.parse_args(argv)
    try:
        episode = make_episode(
            Task(args.task, args.object, args.receptacle, args.instruction),
            args.robot,
            views_from_npz(args.views),
            world_frame=args.world_frame,
        )
        navigator = Navigator.load(args.model, backend=args.backend, preset=args.preset, answers=args.answers)
    except (EpisodeError, BackendError, CheckpointError, KeyError) as error:  # bad input: one line, exit 2
        print(
            f"example_own_robot: {error.args[0] if isinstance(error, KeyError) else error}", file=sys.stderr
        )
        return 2
    with navigator:
        result = navigator.run(episode)
    goal = result.nav_goal()
    if goal is None:
        print(f"example_own_robot: no goal: {result.failed_stage}: {result.failure}", file=sys.stderr)
        return 3
    print(json.dumps(goal.to_dict()) if args.json else goal.to_ros_yaml(), end="" if not args.json else "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
