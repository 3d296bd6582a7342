"""``unilm-nav gen`` and ``unilm-nav episode``: argument parsing only; each handler builds a frozen
config and calls a ``run(cfg)`` (``gen.run``, ``episode_command.run``). Cheap to import.

``--robot`` takes a registered name or a robot file's path. It is checked when the handler builds the
config, before anything is written or built (``dataset_robot.gen_robot``), rather than by an argparse
``type=``: a refusal is then the loader's or the registry's one line (the console script prints a
``UserError`` so), not argparse's usage block above it.
"""

from __future__ import annotations

import argparse

from unilm_nav.engine.cli_types import non_negative_int, output_folder, positive_int

from unilm_nav.errors import UserError

ROBOT_HELP = (
    "a registered robot (stretch, b2z1) or a robot file's path (my_robot.toml, docs/own_robot.md); checked "
    "before any work: an unknown name, a bad file or an arm kind gen cannot label is one line, exit 2"
)
FORMAT_CHOICES = ("qwen3-vl", "robobrain2.5", "pixels", "normalized", "qwen2.5-vl", "robobrain2.0")


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard must look like i/n (e.g. 3/16), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise argparse.ArgumentTypeError(f"--shard i/n needs 0 <= i < n, got {text!r}")
    return i, n


def _tasks(text: str) -> tuple[str, ...]:
    tasks = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in tasks if t not in ("pick", "place")]
    if bad or not tasks:
        raise argparse.ArgumentTypeError(f"--tasks takes pick and/or place, comma separated; got {text!r}")
    return tasks


MIN_IMAGE_SCALE = 0.1
"""Below this the robot camera's images are a few dozen pixels across and every target is too small to
label (at 1e-9 ``gen`` rendered 8-pixel images and wrote 0 records with exit status 0)."""


class NothingLabelledError(UserError, RuntimeError):
    """A ``gen`` job that wrote shards but labelled no episode in them: a dataset of 0 records."""


def _scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not MIN_IMAGE_SCALE <= value <= 1:  # also refuses NaN
        raise argparse.ArgumentTypeError(f"must be in [{MIN_IMAGE_SCALE}, 1], got {text!r}")
    return value


def gen_config(args: argparse.Namespace):
    from .config import DatasetConfig, GenConfig
    from .episodes import RenderConfig
    from .labelling import LabelConfig

    dataset = DatasetConfig(
        scenes=args.scenes,
        seed=args.seed,
        robot=args.robot,
        point_format=args.format,
        tasks=args.tasks,
        families=tuple(args.families.split(",")) if args.families else (),
        shard_size=args.shard_size,
        render=RenderConfig(image_scale=args.image_scale),
        labels=LabelConfig(arm_clearance=None) if args.no_arm_check else LabelConfig(),
    )
    return GenConfig(
        dataset=dataset,
        out=args.out,
        shard=args.shard,
        workers=args.workers,
        preview=args.preview,
        progress=not args.no_progress,
    )


def _gen(args: argparse.Namespace) -> int:
    from .gen import run

    report = run(gen_config(args))
    if args.preview:
        print(f"preview -> {args.out}/preview.png")
        return 0
    summary = report.summary
    if not report.records and not sum(summary.get("records_per_split", {}).values()):
        raise NothingLabelledError(
            f"--out {args.out}: the dataset has no records: no episode of its {args.scenes} scenes labelled "
            f"(rejected {report.rejected or 'in an earlier run'}); at --image-scale {args.image_scale}, are the "
            "targets too small?"
        )
    print(
        f"{report.shards_written} shards written, {report.shards_skipped} already complete; "
        f"{report.records} records from {report.episodes} episodes in {report.wall_seconds:.1f} s; "
        f"rejected {report.rejected or 'none'}; dataset {summary['shards_complete']}/{summary['shards_total']} "
        f"shards, {summary['records_per_split']}"
    )
    return 0


def _episode(args: argparse.Namespace) -> int:
    from .episode_command import EpisodeCommandConfig, run
    from .labels.errors import LabelError

    cfg = EpisodeCommandConfig(
        out=args.out,
        seed=args.seed,
        robot=args.robot,
        task=args.task,
        index=args.index,
        family=args.family,
        image_scale=args.image_scale,
        point_format=args.format,
    )
    try:
        run(cfg)
    except LabelError as error:
        print(f"no episode could be labelled: {error}")
        return 2
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    gen = subparsers.add_parser("gen", help="generate labelled supervision records (Parquet shards)")
    gen.add_argument(
        "--out",
        type=output_folder,
        required=True,
        help="dataset folder (created; rerun the same command to resume)",
    )
    gen.add_argument("--scenes", type=positive_int, required=True, help="number of scenes (indices 0..N-1)")
    gen.add_argument("--seed", type=non_negative_int, default=0, help="base seed of the scene indices")
    gen.add_argument("--robot", default="stretch", help=ROBOT_HELP)
    gen.add_argument("--workers", type=positive_int, default=1, help="worker processes on this machine")
    gen.add_argument(
        "--format",
        default="qwen3-vl",
        choices=FORMAT_CHOICES,
        help="affordance answer format (pixels = absolute pixels of the resized image, Qwen2.5-VL)",
    )
    gen.add_argument("--tasks", type=_tasks, default=("pick", "place"), help="pick,place (default both)")
    gen.add_argument("--families", default="", help="scene families, comma separated (default all)")
    gen.add_argument(
        "--shard", type=_shard, default=(0, 1), help="i/n: write only shards numbered i modulo n"
    )
    gen.add_argument("--shard-size", type=positive_int, default=16, help="scenes per shard")
    gen.add_argument(
        "--image-scale",
        type=_scale,
        default=1.0,
        help=f"render images this much smaller, {MIN_IMAGE_SCALE} to 1 (tests)",
    )
    gen.add_argument(
        "--preview", action="store_true", help="write OUT/preview.png of the first scenes and stop"
    )
    gen.add_argument(
        "--no-arm-check",
        action="store_true",
        help="label base poses without the arm-scene collision check (label version 1 behaviour)",
    )
    gen.add_argument("--no-progress", action="store_true")
    gen.set_defaults(handler=_gen)

    episode = subparsers.add_parser("episode", help="write one generated episode folder with its labels")
    episode.add_argument("--out", type=output_folder, required=True)
    episode.add_argument("--seed", type=non_negative_int, default=0)
    episode.add_argument("--robot", default="stretch", help=ROBOT_HELP)
    episode.add_argument("--task", default="pick", choices=["pick", "place"])
    episode.add_argument(
        "--index", type=non_negative_int, default=None, help="scene index (default: first that labels)"
    )
    episode.add_argument("--family", default=None, help="scene family (default: by index)")
    episode.add_argument("--image-scale", type=_scale, default=1.0)
    episode.add_argument("--format", default="qwen3-vl", choices=FORMAT_CHOICES)
    episode.set_defaults(handler=_episode)
