"""``unilm-nav gen`` and ``unilm-nav episode``: argument parsing only; each handler builds a frozen
config and calls a ``run(cfg)`` (``gen.run``, ``episode_command.run``). Cheap to import.

``--robot`` takes a registered name or a robot file's path. It is checked when the handler builds the
config, before anything is written or built (``dataset_robot.gen_robot``), rather than by an argparse
``type=``: a refusal is then the loader's or the registry's one line (the console script prints a
``UserError`` so), not argparse's usage block above it.
"""

from __future__ import annotations

import argparse
import functools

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


# GenConfig key -> the flag that sets it (its argparse dest: the flag's name with "_" for "-")
FLAG_NAMES = {
    "out": "--out",
    "dataset.scenes": "--scenes",
    "dataset.seed": "--seed",
    "dataset.robot": "--robot",
    "workers": "--workers",
    "dataset.point_format": "--format",
    "dataset.tasks": "--tasks",
    "dataset.families": "--families",
    "shard": "--shard",
    "dataset.shard_size": "--shard-size",
    "dataset.render.image_scale": "--image-scale",
    "preview": "--preview",
    "progress": "--no-progress",
}


@functools.cache
def gen_schema():
    """``gen``'s config file: every ``GenConfig`` field but the arm-check switch (docs/config.md)."""
    from unilm_nav.engine.config_files import ConfigSchema

    from .config import GenConfig

    skip = {
        "dataset.labels.arm_clearance": "a switch with no keys: --no-arm-check turns the check off",
    }
    return ConfigSchema(command="gen", root=GenConfig, skip=skip, flags=FLAG_NAMES)


def _families(value: str | None) -> tuple | None:
    """``--families a,b`` as the config's tuple (``None`` when left out)."""
    return None if value is None else tuple(f for f in value.split(",") if f)


def _given_flags(args: argparse.Namespace) -> dict:
    """The flags given in ``args`` by ``GenConfig`` key."""
    from unilm_nav.engine.config_files import given_flags, switch_off, switch_on

    convert = {"progress": switch_off, "preview": switch_on, "dataset.families": _families}
    return given_flags(args, FLAG_NAMES, convert=convert)


def gen_config(args: argparse.Namespace, *, require: bool = True):
    """The resolved ``GenConfig`` of a ``gen`` command line: the dataclasses' defaults, then the config
    files (``--config``, a later one winning), then the dotted flags and the flags."""
    from unilm_nav.engine.config_files import ConfigFileError, build_config, config_values

    from .config import GenConfigError

    schema = gen_schema()
    found = config_values(schema, args)
    found.merge_flags(_given_flags(args), FLAG_NAMES)
    values = found.values
    wanted = (
        (("--out", "out"), ("--scenes", "dataset.scenes")) if require else (("--scenes", "dataset.scenes"),)
    )
    missing = [flag for flag, key in wanted if not values.get(key)]  # scenes has no default
    if missing:
        raise GenConfigError(f"{' and '.join(missing)} required (as a flag or a key of --config)")
    for key, check in (("out", output_folder), ("dataset.render.image_scale", _scale)):
        if key in values and key not in found.from_flags:  # the flag's own check, for a file's value
            try:
                check(str(values[key]))
            except argparse.ArgumentTypeError as error:
                raise ConfigFileError(f"{found.sources[key]}: {key}: {error}") from None
    fixed = {"out": values.get("out") or ""}
    if args.no_arm_check:
        fixed["dataset.labels.arm_clearance"] = None
    return build_config(schema, found, fixed=fixed)


def _gen(args: argparse.Namespace) -> int:
    from pathlib import Path

    from unilm_nav.engine.config_files import (
        CONFIG_YAML,
        config_yaml,
        run_then_write_config_yaml,
        write_text_atomic,
    )

    from .gen import run

    cfg = gen_config(args, require=not args.print_config)
    if args.print_config:
        print(config_yaml(gen_schema(), cfg), end="")
        return 0
    # OUT/config.yaml beside the config.json the run writes (a preview writes neither); a resume that
    # completes writes it where an older run left none
    report = run_then_write_config_yaml(gen_schema(), cfg, cfg.out, lambda: run(cfg))
    out = Path(cfg.out)
    if not cfg.preview and (out / "config.json").is_file() and not (out / CONFIG_YAML).exists():
        write_text_atomic(out / CONFIG_YAML, config_yaml(gen_schema(), cfg))
    if cfg.preview:
        print(f"preview -> {cfg.out}/preview.png")
        return 0
    summary = report.summary
    if not report.records and not sum(summary.get("records_per_split", {}).values()):
        raise NothingLabelledError(
            f"--out {cfg.out}: the dataset has no records: no episode of its {cfg.dataset.scenes} scenes "
            f"labelled (rejected {report.rejected or 'in an earlier run'}); at --image-scale "
            f"{cfg.dataset.render.image_scale}, are the targets too small?"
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
        help="dataset folder (created; rerun the same command to resume); required, here or in --config",
    )
    gen.add_argument(
        "--scenes", type=positive_int, help="number of scenes (indices 0..N-1); required, here or in --config"
    )
    gen.add_argument("--seed", type=non_negative_int, help="base seed of the scene indices (default 0)")
    gen.add_argument("--robot", help=ROBOT_HELP + " (default stretch)")
    gen.add_argument("--workers", type=positive_int, help="worker processes on this machine (default 1)")
    gen.add_argument(
        "--format",
        choices=FORMAT_CHOICES,
        help="affordance answer format (default qwen3-vl; pixels = absolute pixels of the resized image, "
        "Qwen2.5-VL)",
    )
    gen.add_argument("--tasks", type=_tasks, help="pick,place (default both)")
    gen.add_argument("--families", help="scene families, comma separated (default all)")
    gen.add_argument("--shard", type=_shard, help="i/n: write only shards numbered i modulo n (default 0/1)")
    gen.add_argument("--shard-size", type=positive_int, help="scenes per shard (default 16)")
    gen.add_argument(
        "--image-scale",
        type=_scale,
        help=f"render images this much smaller, {MIN_IMAGE_SCALE} to 1 (tests; default 1)",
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
    from unilm_nav.engine.config_files import add_config_options

    add_config_options(gen, gen_schema)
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
