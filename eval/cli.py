"""``unilm-nav eval``, ``unilm-nav eval compare``, ``unilm-nav eval merge`` and ``unilm-nav eval legs``:
argument parsing only; the handlers build an ``EvalConfig`` and call ``runner.run``, or call
``compare.compare_runs``, ``merge.merge_runs`` or ``legs.legs_table``. Cheap to import."""

from __future__ import annotations

import argparse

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


def eval_config(args: argparse.Namespace):
    from unilm_nav.engine.backend_flags import OPENAI, client_settings_from_args

    from .episodes import EpisodeSettings
    from .methods import MethodConfig, MethodConfigError
    from .runner import EvalConfig

    # a baseline's server flags are refused by MethodConfig, which says it runs no model
    client = client_settings_from_args(args, args.backend, check=not args.baseline)
    served = args.backend == OPENAI and not args.baseline  # the model is the server's: --model is optional
    if bool(args.baseline) == bool(args.model or args.answers or served):
        raise MethodConfigError(
            "give either --baseline NAME or --model M (or --backend replay --answers FILE, "
            "or --backend openai --base-url URL)"
        )
    if not args.out:
        raise MethodConfigError("--out DIR is required (the run folder; rerun the same command to resume)")
    from unilm_nav.engine.recommended import resolve_method_settings

    # demo's and run's rule: options given win, options left out take the checkpoint's recommendation
    chosen = resolve_method_settings(
        "" if args.baseline else (args.model or ""),
        args.preset,
        args.backend,
        None if args.stage_model is None else tuple(args.stage_model),
        args.recommended,
    )
    method = MethodConfig(
        baseline=args.baseline,
        model=args.model or "",
        backend=chosen.backend,
        adapter=args.adapter,
        answers=args.answers,
        preset=chosen.preset,
        thinking_model=args.thinking_model,
        device=args.device,
        dtype=args.dtype,
        max_batch_size=max(args.batch, 1),
        stage_models=chosen.stage_models,
        client=client,
    )
    settings = EpisodeSettings(image_scale=args.image_scale, point_format=args.format)
    return EvalConfig(
        method=method,
        out=args.out,
        split=args.split,
        episodes=args.episodes,
        workers=args.workers,
        batch=args.batch,
        settings=settings,
        progress=not args.no_progress,
        shard=args.shard,
        recommended=chosen.record(),
    )


def _eval(args: argparse.Namespace) -> int:
    from .report import markdown_table
    from .runner import run

    cfg = eval_config(args)
    metrics = run(cfg)
    print(markdown_table({cfg.method.name: metrics}), end="")
    print(f"-> {cfg.out}/report.md, metrics.json, predictions.jsonl")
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
    parser.add_argument("--split", default="smoke", choices=["smoke", "val", "test"])
    parser.add_argument(
        "--episodes",
        type=positive_int,
        help="N episodes of the split, drawn round robin over its robot x task cells",
    )
    parser.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="worker processes (each loads its own backend; with --backend openai, each a client of the server)",
    )
    parser.add_argument(
        "--shard",
        type=_shard,
        default=(0, 1),
        metavar="i/n",
        help="i/n: score only episodes k with k %% n == i (of the --episodes subset); join the n run "
        "folders with `unilm-nav eval merge`",
    )
    parser.add_argument("--batch", type=positive_int, default=4, help="episodes per batched pipeline call")
    parser.add_argument("--out", help="run folder (rerun the same command to resume)")
    parser.add_argument(
        "--image-scale", type=_scale, default=1.0, help="render scale of the robot camera (0, 1]"
    )
    parser.add_argument(
        "--format", default="qwen3-vl", help="answer format the label pixel is quantised through"
    )
    parser.add_argument("--device", default="auto")
    parser.add_argument("--dtype", default="auto")
    parser.add_argument("--no-progress", action="store_true")
    from unilm_nav.engine.backend_flags import add_backend_flags

    add_backend_flags(parser)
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
