"""``unilm-nav eval``, ``unilm-nav eval compare``, ``unilm-nav eval merge`` and ``unilm-nav eval legs``:
argument parsing only; the handlers build an ``EvalConfig`` and call ``runner.run``, or call
``compare.compare_runs``, ``merge.merge_runs`` or ``legs.legs_table``. ``eval``'s options are also
keys of a ``--config FILE.yaml`` and dotted flags (``--method.preset``), ``engine.config_files``'s
over ``EvalConfig`` (docs/config.md); a flag left out is ``None`` here and takes the dataclass's
default, so a file's value is not overridden by a default. Cheap to import."""

from __future__ import annotations

import argparse
import functools

from unilm_nav.engine.cli_types import positive_int


def _scale(text: str) -> float:
    value = float(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"--image-scale must be in (0, 1], got {text}")
    return value


def _shard(text: str) -> tuple[int, int]:
    """``i/n`` as ``unilm-nav gen --shard`` takes it (``data_gen/cli.py``): 0 <= i < n."""
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard must look like i/n (e.g. 3/16), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise argparse.ArgumentTypeError(f"--shard i/n needs 0 <= i < n, got {text!r}")
    return i, n


# EvalConfig key -> the flag that sets it (its argparse dest: the flag's name with "_" for "-")
FLAG_NAMES = {
    "method.baseline": "--baseline",
    "method.model": "--model",
    "method.backend": "--backend",
    "method.answers": "--answers",
    "method.adapter": "--adapter",
    "method.preset": "--preset",
    "method.thinking_model": "--thinking-model",
    "method.stage_models": "--stage-model",
    "method.device": "--device",
    "method.dtype": "--dtype",
    "method.client.base_url": "--base-url",
    "method.client.api_key_env": "--api-key-env",
    "method.client.request_timeout_s": "--request-timeout-s",
    "method.client.max_retries": "--max-retries",
    "method.client.max_in_flight": "--max-in-flight",
    "split": "--split",
    "episodes": "--episodes",
    "workers": "--workers",
    "shard": "--shard",
    "batch": "--batch",
    "out": "--out",
    "settings.image_scale": "--image-scale",
    "settings.point_format": "--format",
    "progress": "--no-progress",
}


@functools.cache
def eval_schema():
    """``eval``'s config file: ``EvalConfig``'s fields but those a run writes, derives or fixes."""
    from unilm_nav.engine.config_files import ConfigSchema

    from .runner import EvalConfig

    return ConfigSchema(
        command="eval",
        root=EvalConfig,
        skip={
            "recommended": "the run writes it (which settings the checkpoint recommended)",
            "method.max_batch_size": "it is the run's batch (the key batch)",
            "settings.approach": "the benchmark split fixes it (eval/splits.py)",
            "settings.labels": "the benchmark split fixes it (eval/splits.py)",
        },
        flags=FLAG_NAMES,
    )


def _given_flags(args: argparse.Namespace) -> dict:
    """The flags given in ``args`` by ``EvalConfig`` key."""
    from unilm_nav.engine.config_files import as_tuple, given_flags, switch_off

    return given_flags(args, FLAG_NAMES, convert={"progress": switch_off, "method.stage_models": as_tuple})


def eval_config(args: argparse.Namespace, *, require_out: bool = True):
    """The resolved ``EvalConfig`` of an ``eval`` command line: the dataclasses' defaults, then the
    config files (``--config``), then the dotted flags and the flags; preset, backend and stage models
    left out everywhere take the checkpoint's recommendation (``engine.recommended``)."""
    from unilm_nav.engine.backend_flags import FLAGS, OPENAI, ClientSettings
    from unilm_nav.engine.config_files import build_config, config_values
    from unilm_nav.engine.recommended import resolve_method_settings

    from .methods import MethodConfigError
    from .runner import EvalConfig

    schema = eval_schema()
    found = config_values(schema, args)
    found.merge_flags(_given_flags(args), FLAG_NAMES)
    v = found.values
    baseline, model, backend = v.get("method.baseline"), v.get("method.model") or "", v.get("method.backend")
    client = ClientSettings(**{name: v.get(f"method.client.{name}") for name in FLAGS})
    with found.blaming("method.client.", "method.backend", flags=FLAG_NAMES):
        if not baseline:  # a baseline's server flags are refused by MethodConfig, which says it runs no model
            client.check(backend)
    served = backend == OPENAI and not baseline  # the model is the server's: --model is optional
    with found.blaming("method.", flags=FLAG_NAMES):
        if bool(baseline) == bool(model or v.get("method.answers") or served):
            raise MethodConfigError(
                "give either --baseline NAME or --model M (or --backend replay --answers FILE, "
                "or --backend openai --base-url URL)"
            )
    if require_out and not v.get("out"):
        raise MethodConfigError("--out DIR is required (the run folder; rerun the same command to resume)")
    # demo's and run's rule: options given win, options left out take the checkpoint's recommendation
    with found.blaming("method.", flags=FLAG_NAMES):
        chosen = resolve_method_settings(
            "" if baseline else model,
            v.get("method.preset"),
            backend,
            v.get("method.stage_models"),
            getattr(args, "recommended", True),
        )
    batch = v.get("batch", EvalConfig.__dataclass_fields__["batch"].default)
    fixed = {
        "out": v.get("out") or "",
        "method.model": model,
        "method.preset": chosen.preset,
        "method.backend": chosen.backend,
        "method.stage_models": chosen.stage_models,
        "method.max_batch_size": max(batch, 1),
        "method.client": client,
        "recommended": chosen.record(),
    }
    return build_config(schema, found, fixed=fixed)


def _eval(args: argparse.Namespace) -> int:
    from unilm_nav.engine.config_files import config_yaml, run_then_write_config_yaml

    from .report import markdown_table
    from .runner import run

    cfg = eval_config(args, require_out=not args.print_config)
    if args.print_config:
        print(config_yaml(eval_schema(), cfg), end="")
        return 0
    # OUT/config.yaml beside the config.json the run writes (resume reads only config.json)
    metrics = run_then_write_config_yaml(eval_schema(), cfg, cfg.out, lambda: run(cfg))
    print(markdown_table({cfg.method.name: metrics}), end="")
    print(f"-> {cfg.out}/report.md, metrics.json, predictions.jsonl, config.yaml")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from .compare import compare_runs

    # CompareError (EpisodeSetError among them) is a UserError: one line, exit status 2
    table = compare_runs(
        args.run_dirs,
        args.out,
        folder_names=args.names_from_folders,
        baseline=args.baseline_run,
        allow_different_episodes=args.allow_different_episodes,
    )
    print(table, end="")
    if args.out:
        print(f"-> {args.out}/compare.md, compare_stage_rates.png")
    return 0


def _merge(args: argparse.Namespace) -> int:
    from .merge import merge_runs
    from .report import markdown_table

    metrics = merge_runs(args.run_dirs, args.out)  # MergeError: one line, exit status 2
    print(markdown_table({metrics["method"]: metrics}), end="")
    print(f"-> {args.out}/report.md, metrics.json, predictions.jsonl ({len(args.run_dirs)} shards)")
    return 0


def _legs(args: argparse.Namespace) -> int:
    from .legs import legs_table

    print(legs_table(args.run_dirs), end="")  # LegsError: one line, exit status 2
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="run the MuJoCo last-mile benchmark (or compare runs)")
    parser.add_argument("--baseline", help="oracle | heuristic | no_last_mile | random")
    parser.add_argument(
        "--model",
        help="checkpoint: registry name, Hugging Face id (local cache) or directory; "
        "with --backend openai the served model's name (default: the server's first)",
    )
    from unilm_nav.engine.backends.base import BACKENDS

    parser.add_argument(
        "--backend",
        choices=sorted(BACKENDS),
        help="how the model runs; default: the checkpoint's recommended backend (the embedded model's: "
        "transformers-pointer, which reads its pointer head, docs/usage.md), else transformers",
    )
    parser.add_argument("--answers", help="recorded answers (replay backend)")
    parser.add_argument("--adapter", help="LoRA adapter directory")
    parser.add_argument(
        "--preset",
        help="pipeline preset (an ablation), e.g. no_view_selection; default: the checkpoint's "
        "recommended one, else default",
    )
    from unilm_nav.engine.run_command import add_recommended_flag

    add_recommended_flag(parser)
    parser.add_argument(
        "--thinking-model", help="checkpoint for stages assigned to 'thinking' (thinking_base_pose)"
    )
    from unilm_nav.engine.stage_models import STAGE_MODEL_HELP, stage_model_argument

    parser.add_argument(
        "--stage-model",
        action="append",
        type=stage_model_argument,
        metavar="STAGE=MODEL",
        help=STAGE_MODEL_HELP,
    )
    parser.add_argument("--split", choices=["smoke", "val", "test"], help="benchmark split (default smoke)")
    parser.add_argument(
        "--episodes",
        type=positive_int,
        help="N episodes of the split, drawn round robin over its robot x task cells",
    )
    parser.add_argument(
        "--workers",
        type=positive_int,
        help="worker processes (default 1; each loads its own backend; with --backend openai, each a client "
        "of the server)",
    )
    parser.add_argument(
        "--shard",
        type=_shard,
        metavar="i/n",
        help="i/n: score only episodes k with k %% n == i (of the --episodes subset); join the n run "
        "folders with `unilm-nav eval merge`",
    )
    parser.add_argument("--batch", type=positive_int, help="episodes per batched pipeline call (default 4)")
    parser.add_argument("--out", help="run folder (rerun the same command to resume)")
    parser.add_argument(
        "--image-scale", type=_scale, help="render scale of the robot camera (0, 1]; default 1"
    )
    parser.add_argument(
        "--format", help="answer format the label pixel is quantised through (default qwen3-vl)"
    )
    parser.add_argument("--device", help="default auto")
    parser.add_argument("--dtype", help="default auto")
    parser.add_argument("--no-progress", action="store_true")
    from unilm_nav.engine.backend_flags import add_backend_flags

    add_backend_flags(parser)
    from unilm_nav.engine.config_files import add_config_options

    add_config_options(parser, eval_schema)
    parser.set_defaults(handler=_eval)
    commands = parser.add_subparsers(dest="eval_command")
    compare = commands.add_parser("compare", help="put several runs side by side in one table and plot")
    compare.add_argument("run_dirs", nargs="+", help="run folders (each with metrics.json)")
    compare.add_argument("--out", help="write compare.md and the plots here")
    compare.add_argument(
        "--names-from-folders",
        action="store_true",
        help="name each row by its run folder instead of its method",
    )
    compare.add_argument(
        "--baseline",
        dest="baseline_run",
        metavar="RUN",
        help="run folder every other run is paired against (McNemar; added to the table if not listed); "
        "default: the first",
    )
    compare.add_argument(
        "--allow-different-episodes",
        action="store_true",
        help="compare runs scored over different episodes (split, version, settings or ids) "
        "instead of refusing; the report then opens with a warning",
    )
    compare.set_defaults(handler=_compare)
    merge = commands.add_parser(
        "merge", help="join the --shard i/n run folders of one run into the folder one run writes"
    )
    merge.add_argument("run_dirs", nargs="+", help="the shard run folders (every shard 0..n-1 once)")
    merge.add_argument("--out", required=True, help="the merged run folder")
    merge.set_defaults(handler=_merge)
    legs = commands.add_parser(
        "legs", help="a run's legs counted by robot and leg kind, and its pick-and-place chains"
    )
    legs.add_argument("run_dirs", nargs="+", help="run folders (each with predictions.jsonl)")
    legs.set_defaults(handler=_legs)
