"""``unilm-nav tune`` (train an adapter or a full model) and ``unilm-nav tune merge`` (fold an adapter in).

Parsing only; the work is ``train.run(TuneConfig)`` and ``export.run_merge(MergeConfig)``. Options
left out keep the preset's value (``resolve_config`` skips ``None``); ``--preset`` left out is chosen
by the model (``preset_choice``), and the choice is printed with its reason. ``--config FILE.yaml``,
the dotted flags (``--adapter.r 16``) and ``--print-config`` are ``engine.config_files``'s over
``TuneConfig`` (docs/config.md): preset < files < flags. Cheap to import: torch, transformers and
peft load inside the handlers.
"""

from __future__ import annotations

import argparse
import functools
import sys

from unilm_nav.engine.cli_types import (
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    unit_interval_float,
)

from .config import LOSS_LOGITS, REPORT_TO  # tuples of names: importing config loads no torch
from .pose_labels import POSE_LABELS  # the same: no torch


def parse_stage_weight(text: str) -> tuple[str, float]:
    stage, sep, weight = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(
            f"--stage-weight expects STAGE=WEIGHT (e.g. affordance=2), got {text!r}"
        )
    try:
        return stage.strip(), float(weight)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--stage-weight {text!r}: {weight!r} is not a number") from None


def parse_layers(text: str) -> tuple[int, ...]:
    """``--language-layers 3`` / ``2,3`` / ``-1`` -> the layer indices (negative counts from the last)."""
    try:
        layers = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--language-layers expects comma-separated layer indices (e.g. -1 or 2,3), got {text!r}"
        ) from None
    return layers


# The flags (argparse dests) that set one TuneConfig key each, as given (None: left out).
FLAG_KEYS = {
    "model": "model",
    "data": "data_dir",
    "out": "out",
    "method": "adapter.method",
    "lora_r": "adapter.r",
    "lora_alpha": "adapter.alpha",
    "lora_dropout": "adapter.dropout",
    "language_layers": "adapter.language_layers",
    "freeze": "adapter.freeze",
    "lr": "optim.lr",
    "schedule": "optim.schedule",
    "warmup_steps": "optim.warmup_steps",
    "epochs": "loop.epochs",
    "max_steps": "loop.max_steps",
    "stop_after_steps": "loop.stop_after_steps",
    "batch_size": "loop.batch_size",
    "grad_accum": "loop.grad_accum",
    "precision": "loop.precision",
    "gradient_checkpointing": "loop.gradient_checkpointing",
    "seed": "loop.seed",
    "device": "loop.device",
    "eval_every": "loop.eval_every",
    "save_every": "loop.save_every",
    "eval_records": "loop.eval_records",
    "loss_logits": "loop.loss_logits",
    "memory_budget_gb": "loop.memory_budget_gb",
    "report_to": "loop.report_to",
    "max_records": "data.max_records",
    "num_workers": "data.num_workers",
    "train_split": "data.train_split",
    "val_split": "data.val_split",
    "base_pose_label": "data.base_pose_label",
}
# TuneConfig key -> the flag that sets it (errors and --help name it)
FLAG_NAMES = {
    **{key: "--" + dest.replace("_", "-") for dest, key in FLAG_KEYS.items()},
    "preset": "--preset",
    "resume": "--resume",
    "allow_partial": "--allow-partial",
    "adapter.tune_vision": "--tune-vision",
    "adapter.tune_merger": "--tune-merger",
    "loop.progress": "--no-progress",
    "data.stage_weights": "--stage-weight",
}


@functools.cache
def tune_schema():
    """``tune``'s config file: every ``TuneConfig`` field (docs/config.md)."""
    from unilm_nav.engine.config_files import ConfigSchema

    from .config import TuneConfig

    skip = {"aux_losses": "a Python plug-in (finetune.aux_loss), set by the code that builds the config"}
    return ConfigSchema(command="tune", root=TuneConfig, skip=skip, flags=FLAG_NAMES)


def overrides_from_args(args: argparse.Namespace) -> dict:
    """CLI options → ``resolve_config`` overrides (``None`` = keep the preset's value)."""
    if args.freeze_vision and (args.tune_vision or args.tune_merger):
        from .train import TuneError

        given = " and ".join(
            f for f, on in (("--tune-vision", args.tune_vision), ("--tune-merger", args.tune_merger)) if on
        )
        raise TuneError(f"--freeze-vision contradicts {given}: give one or the other")
    frozen = False if args.freeze_vision else None
    return {
        **{key: getattr(args, dest) for dest, key in FLAG_KEYS.items()},
        "resume": args.resume or None,
        "allow_partial": args.allow_partial or None,
        "adapter.tune_vision": args.tune_vision or frozen,
        "adapter.tune_merger": args.tune_merger or frozen,
        "loop.progress": False if args.no_progress else None,
        "data.stage_weights": tuple(args.stage_weight) if args.stage_weight else None,
    }


def tune_config(args: argparse.Namespace, *, require_paths: bool = True):
    """The resolved ``TuneConfig`` of a ``tune`` command line: the preset's values, then the config
    files' (``--config``, a later one winning), then the dotted flags and the flags. The preset is
    ``--preset``, else the files' ``preset``, else chosen by the model's size (and printed)."""
    from unilm_nav.engine.config_files import ConfigFileError, build_config, config_values

    from .presets import get_preset
    from .train import TuneError

    schema = tune_schema()
    found = config_values(schema, args)
    flags = {key: value for key, value in overrides_from_args(args).items() if value is not None}
    if args.preset:
        flags["preset"] = args.preset
    found.merge_flags(flags, FLAG_NAMES)
    values = found.values
    if require_paths:
        missing = [flag for flag, key in (("--data", "data_dir"), ("--out", "out")) if not values.get(key)]
        if missing:
            raise TuneError(f"{' and '.join(missing)} required (or --list-presets)")
    # --print-config's stdout is the YAML alone: the choice goes to stderr there
    chosen_to = sys.stderr if getattr(args, "print_config", False) else sys.stdout
    preset = values.get("preset") or _chosen_preset(values.get("model"), chosen_to)
    try:
        base = get_preset(preset)
    except KeyError as error:
        if "preset" in values and "preset" not in found.from_flags:  # named in a file: say which
            raise ConfigFileError(f"{found.sources['preset']}: preset: {error.args[0]}") from None
        raise TuneError(error.args[0] if error.args else str(error)) from None
    try:
        return build_config(schema, found, base=base, fixed={"preset": preset})
    except ConfigFileError:
        raise
    except KeyError as error:
        raise TuneError(error.args[0] if error.args else str(error)) from None
    except ValueError as error:
        raise TuneError(str(error)) from None


def _run_tune(args: argparse.Namespace) -> int:
    from .presets import PRESETS, preset_names

    if args.list_presets:
        for name in preset_names():
            preset = PRESETS[name]
            print(
                f"{name:22s} {preset.adapter.method:4s} model={preset.model or '(give --model)'} "
                f"r={preset.adapter.r} lr={preset.optim.lr:g} batch={preset.loop.batch_size}x{preset.loop.grad_accum} "
                f"{preset.loop.precision}"
            )
        return 0
    from unilm_nav.engine.config_files import config_yaml, run_then_write_config_yaml

    from .train import run

    cfg = tune_config(args, require_paths=not args.print_config)
    if args.print_config:
        print(config_yaml(tune_schema(), cfg), end="")
        return 0
    # A TuneError, MemoryBudgetError or CheckpointError is a UserError: the console script
    # (engine.cli.main) prints it as one line with exit status 2.
    if args.dry_run:
        result = run(cfg, dry_run=True)
        print(f"tune --dry-run: {result.total_steps} steps planned; nothing loaded or written")
        return 0
    # OUT/config.yaml beside the config.json the run writes (none if it refuses to start)
    result = run_then_write_config_yaml(tune_schema(), cfg, cfg.out, lambda: run(cfg))
    where = (
        result.export_dir or f"{result.out}/checkpoints (stopped at step {result.step}; --resume to continue)"
    )
    print(f"tune: wrote {where}; how it went: {result.out}/summary.json, {result.out}/loss_curve.png")
    return 0


def _chosen_preset(model: str | None, stream=None) -> str:
    """The preset for ``--model`` when ``--preset`` is left out, printed with why (``preset_choice``) to
    ``stream`` (default stdout)."""
    from .preset_choice import choose_preset
    from .train import TuneError

    if not model:
        raise TuneError("--model required: without --preset the preset is chosen by the model's size")
    choice = choose_preset(model)
    print(
        f"unilm-nav tune: preset {choice.preset}: {choice.reason} (--preset to choose another)", file=stream
    )
    return choice.preset


def _run_merge(args: argparse.Namespace) -> int:
    from unilm_nav.engine.adapters import AdapterError, validate_adapter

    from .export import MergeConfig, run_merge

    validate_adapter(args.adapter)  # AdapterError naming the file, before the base model loads
    try:
        run_merge(MergeConfig(adapter=args.adapter, out=args.out, base=args.base, dtype=args.dtype))
    except (AdapterError, ValueError) as error:  # a UserError: one line, exit status 2
        from .train import TuneError

        raise TuneError(f"merge: {error}") from None
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    tune = subparsers.add_parser(
        "tune", help="fine-tune a backend (LoRA or full) on data_gen supervision records"
    )
    tune.add_argument("--data", help="dataset directory (Parquet record shards per split)")
    tune.add_argument(
        "--model", help="base checkpoint: registry name, Hugging Face id (local cache) or directory"
    )
    tune.add_argument("--out", help="output directory (config, checkpoints, adapter/ or model/)")
    tune.add_argument(
        "--preset",
        help="named preset (default: chosen by the model's size, tiny to 8B, and the choice printed); "
        "see --list-presets",
    )
    tune.add_argument("--list-presets", action="store_true")
    tune.add_argument("--resume", action="store_true", help="continue from OUT/checkpoints/latest")
    tune.add_argument(
        "--allow-partial",
        action="store_true",
        help="load a base checkpoint with missing tensors (left at random init) or non-finite "
        "values anyway; refused by default (checkpoints/weights_check.py)",
    )
    tune.add_argument("--method", choices=["lora", "full"])
    tune.add_argument("--lora-r", type=positive_int)
    tune.add_argument("--lora-alpha", type=positive_float)
    tune.add_argument("--lora-dropout", type=unit_interval_float)
    tune.add_argument(
        "--tune-vision", action="store_true", help="also tune the vision tower (LoRA on its blocks)"
    )
    tune.add_argument(
        "--tune-merger", action="store_true", help="also train the vision-language merger in full"
    )
    tune.add_argument(
        "--freeze-vision",
        action="store_true",
        help="keep the vision tower and merger as they are, whatever the preset says "
        "(after vision_pretrain --objective code; docs/finetune.md)",
    )
    tune.add_argument(
        "--language-layers",
        type=parse_layers,
        metavar="I[,J...]",
        help="train only these text decoder layers (-1: the last); full tuning then freezes the "
        "token embeddings too, so what lower layers compute stays exactly as it was",
    )
    tune.add_argument(
        "--freeze",
        metavar="REGEX",
        help="also keep the parameters whose name this regular expression matches (re.search) "
        "as they are, e.g. one layer's attention scores: 'layers\\.2\\.self_attn\\.(q|k)_'",
    )
    tune.add_argument("--epochs", type=positive_float)
    tune.add_argument(
        "--max-steps", type=positive_int, help="optimizer steps, 1 or more (wins over --epochs)"
    )
    tune.add_argument(
        "--stop-after-steps", type=positive_int, help="stop early with a checkpoint, keeping the schedule"
    )
    tune.add_argument("--batch-size", type=positive_int)
    tune.add_argument("--grad-accum", type=positive_int)
    tune.add_argument("--lr", type=positive_float)
    tune.add_argument("--schedule", choices=["cosine", "linear", "constant"])
    tune.add_argument("--warmup-steps", type=non_negative_int)
    tune.add_argument("--precision", choices=["fp32", "bf16"])
    tune.add_argument("--gradient-checkpointing", action="store_true", default=None)
    tune.add_argument("--seed", type=non_negative_int)
    tune.add_argument("--device", help="auto | cpu (under accelerate launch the launcher decides)")
    tune.add_argument(
        "--eval-every", type=non_negative_int, help="evaluate every N steps (0: only at the end)"
    )
    tune.add_argument(
        "--eval-records", type=non_negative_int, help="val records to generate answers for at each evaluation"
    )
    tune.add_argument(
        "--save-every", type=non_negative_int, help="checkpoint every N steps (0: only at the end)"
    )
    tune.add_argument(
        "--stage-weight",
        action="append",
        type=parse_stage_weight,
        metavar="STAGE=W",
        help="repeat factor per epoch for a stage, e.g. affordance=2 (repeatable)",
    )
    tune.add_argument("--max-records", type=positive_int)
    tune.add_argument("--train-split", help="split to train on (default train)")
    tune.add_argument(
        "--val-split",
        help="split to evaluate on (default val; a missing or empty one is carved from train's scenes, "
        "and said; 'none': no evaluation)",
    )
    tune.add_argument(
        "--num-workers",
        type=non_negative_int,
        help="data-loader workers (default: from the CPUs, 0 when samples are cached; never more than the CPUs)",
    )
    tune.add_argument(
        "--base-pose-label",
        choices=POSE_LABELS,
        help="which feasible pose a base-pose record teaches: data_gen's label, or the one on its "
        "ring nearest the robot (finetune/pose_labels.py)",
    )
    tune.add_argument(
        "--loss-logits",
        choices=LOSS_LOGITS,
        help="where the LM head runs for the loss: the supervised positions only (default), or "
        "all (transformers' own loss; the reference, far more memory; finetune/supervised_loss.py)",
    )
    tune.add_argument(
        "--memory-budget-gb",
        type=non_negative_float,
        help="refuse to start when the estimated peak exceeds this (default: the memory the device "
        "reports free; 0 turns the check off; finetune/memory_estimate.py)",
    )
    tune.add_argument(
        "--dry-run",
        action="store_true",
        help="print tokens per sample, the estimated peak memory and the budget, then stop "
        "(nothing loaded onto the device, nothing written)",
    )
    tune.add_argument(
        "--report-to",
        choices=REPORT_TO,
        help="also log to TensorBoard (OUT/tensorboard) or Weights & Biases (default none; needs "
        "tensorboard, the 'tracking' extra, or wandb installed)",
    )
    tune.add_argument("--no-progress", action="store_true")
    from unilm_nav.engine.config_files import add_config_options

    add_config_options(tune, tune_schema)
    tune.set_defaults(handler=_run_tune)
    actions = tune.add_subparsers(dest="tune_action", metavar="merge")
    merge = actions.add_parser(
        "merge", help="fold a LoRA adapter into its base: a full checkpoint the engine loads"
    )
    merge.add_argument("adapter", help="adapter directory (OUT/adapter)")
    merge.add_argument("--out", required=True, help="where to write the merged checkpoint")
    merge.add_argument("--base", help="base checkpoint (default: the one the adapter was tuned on)")
    merge.add_argument("--dtype", default="float32", choices=["float32", "bfloat16", "float16"])
    merge.set_defaults(handler=_run_merge)
