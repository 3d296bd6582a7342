"""``unilm-nav run EPISODE_DIR``: one episode through the pipeline; writes result.json and result.png
(and, with ``--rerun FILE.rrd``, a 3-D recording: ``engine.rerun_log``).

Everything that can be checked without running (the episode folder, the model names and folders,
preset, backend, stage models) is checked before the model loads, and ``--out`` is written only once
the episode ran. Progress lines (model load, each stage) go to stderr unless ``quiet``; stdout holds
only the result line (or, with ``--print ros``, the goal message).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from unilm_nav.errors import UserError

from .backend_flags import FLAGS as CLIENT_FLAGS
from .backend_flags import OPENAI, ClientSettings


def progress_printer(command: str, quiet: bool = False) -> Callable[[str], None]:
    """A ``progress`` callback: ``"<command> [  1.2 s] <message>"`` lines on stderr, seconds since this
    call; a no-op when ``quiet``."""
    if quiet:
        return lambda message: None
    start = time.perf_counter()

    def say(message: str) -> None:
        print(f"{command} [{time.perf_counter() - start:5.1f} s] {message}", file=sys.stderr, flush=True)

    return say


def silence_loading_bars() -> None:
    """``--quiet`` means no weight-loading bars either: transformers draws them on stderr (this
    imports transformers, so call it only where a checkpoint loads in this process)."""
    from transformers.utils import logging as transformers_logging

    transformers_logging.disable_progress_bar()


@dataclass(frozen=True)
class RunConfig:
    """Which episode, which model/backend, which preset, and where to write.

    ``preset``, ``backend`` and ``stage_models`` left ``None`` follow the rule of
    ``engine.recommended.resolve_method_settings`` (the checkpoint's recommendation when
    ``use_recommended``, else ``default`` / ``transformers`` / none), as ``demo`` and ``eval`` do;
    ``settings()`` is what runs. ``quiet`` silences the progress lines on stderr."""

    episode_dir: str
    model: str = ""
    backend: str | None = None
    answers: str | None = None
    preset: str | None = None
    out: str = "runs/latest"
    adapter: str | None = None
    thinking_model: str | None = None
    device: str = "auto"
    picture: bool = True
    stage_models: tuple[tuple[str, str], ...] | None = None  # (stage, model): engine.stage_models
    print_as: str = (
        "summary"  # "summary": one line; "ros": the goal as PoseStamped YAML on stdout (PRINT_CHOICES)
    )
    client: ClientSettings = field(
        default_factory=ClientSettings
    )  # --backend openai: the server (backend_flags)

    use_recommended: bool = True
    quiet: bool = False
    rerun: str | None = None  # --rerun FILE.rrd: also write a 3-D recording of the run (engine.rerun_log)

    def __post_init__(self) -> None:
        from .recommended import resolve_method_settings

        # the checkpoint is located here: a name that is none fails now, not after the imports
        settings = resolve_method_settings(
            self.model, self.preset, self.backend, self.stage_models, self.use_recommended
        )
        object.__setattr__(self, "_settings", settings)
        self.client.check(settings.backend)

    def settings(self):
        """The ``MethodSettings`` this run runs: preset, backend, stage models, and what was recommended."""
        return self._settings  # set once by __post_init__


PRINT_CHOICES = ("summary", "ros")


def build_backends(cfg: RunConfig):
    from .backends import BackendConfig, create_backend
    from .stage_models import create_stage_backends

    kind, stage_models = cfg.settings().backend, cfg.settings().stage_models
    main = cfg.client.apply(
        BackendConfig(model=cfg.model, answers=cfg.answers, adapter=cfg.adapter, device=cfg.device)
    )
    backends = {"default": create_backend(kind, main)}
    if cfg.thinking_model:  # on the same server when the model is served, else in this process
        thinking = OPENAI if kind == OPENAI else "transformers"
        backends["thinking"] = create_backend(
            thinking, cfg.client.apply(BackendConfig(model=cfg.thinking_model, device=cfg.device))
        )
    backends.update(create_stage_backends(kind, main, stage_models))
    return backends


def run(cfg: RunConfig):
    from .api_inputs import goal_header
    from .episode import load_episode
    from .pipeline_config import get_preset
    from .recommended import check_checkpoints
    from .stage_models import with_stage_models

    if cfg.print_as not in PRINT_CHOICES:
        raise ValueError(f"RunConfig.print_as must be one of {PRINT_CHOICES}, got {cfg.print_as!r}")
    if cfg.rerun:  # a missing rerun-sdk is one line now, not after the model ran
        from .rerun_log import require_rerun

        require_rerun()
    say = progress_printer("run", cfg.quiet)
    settings = cfg.settings()
    episode = load_episode(cfg.episode_dir)
    header = goal_header(
        episode
    )  # a bad world_frame / stamps in episode.json is refused before the model loads
    preset = with_stage_models(get_preset(settings.preset), settings.stage_models)
    check_checkpoints(settings.backend, cfg.model, settings.stage_models, cfg.thinking_model, cfg.adapter)
    taken = f" (recommended by the checkpoint: {', '.join(settings.taken)})" if settings.taken else ""
    say(f"loading {cfg.model or 'the served model'} on {settings.backend}, preset {settings.preset}{taken}")
    from .pipeline import Pipeline
    from .recommended import NOT_RECOMMENDING_BACKENDS
    from .visualize import draw_result

    if cfg.quiet and settings.backend not in NOT_RECOMMENDING_BACKENDS:
        silence_loading_bars()
    backends = build_backends(cfg)
    if "thinking" not in backends and any(key == "thinking" for _, key in preset.stage_backends):
        backends["thinking"] = backends["default"]  # no Thinking checkpoint given: same model for every stage
    say(f"episode {episode.episode_id}: {episode.robot} {episode.task.kind}, {episode.num_views} views")
    result = Pipeline(backends, preset).run(episode, progress=lambda stage: say(f"stage {stage}"))
    result.world_frame, result.stamp = header.world_frame, header.stamp
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    result.write_json(out / "result.json")
    ran = dataclasses.replace(
        cfg, preset=settings.preset, backend=settings.backend, stage_models=settings.stage_models
    )
    (out / "config.json").write_text(
        json.dumps(
            {"run": {**dataclasses.asdict(ran), **settings.record()}, "pipeline": preset.to_dict()},
            indent=2,
            default=str,
        )
    )
    if cfg.picture:
        draw_result(episode, result, out / "result.png")
    if cfg.rerun:
        from .rerun_log import write_rerun_log

        written = write_rerun_log(episode, result, cfg.rerun)
        say(f"3-D recording -> {written} (open it with: rerun {written})")
    pose = (
        ""
        if result.world_pose is None
        else " goal (x, y, theta) = ({:.3f}, {:.3f}, {:.3f})".format(*result.world_pose)
    )
    summary = (
        f"{result.status}: view {result.selected_view}, pixel {result.affordance_pixel}{pose}"
        + (f" [{result.failed_stage}: {result.failure}]" if not result.ok else "")
        + f" -> {out}/result.json"
    )
    if (
        cfg.print_as == "ros"
    ):  # stdout holds only the message, so `ros2 topic pub ... "$(unilm-nav run ...)"` works
        print(summary, file=sys.stderr)
        goal = result.nav_goal()
        if goal is not None:
            sys.stdout.write(goal.to_ros_yaml())
    else:
        print(summary)
    return result


# RunConfig key -> the flag that sets it (its argparse dest: the flag's name with "_" for "-")
FLAG_NAMES = {
    "episode_dir": "EPISODE_DIR",
    "model": "--model",
    "backend": "--backend",
    "answers": "--answers",
    "preset": "--preset",
    "use_recommended": "--recommended",
    "out": "--out",
    "adapter": "--adapter",
    "thinking_model": "--thinking-model",
    "stage_models": "--stage-model",
    "device": "--device",
    "picture": "--no-picture",
    "rerun": "--rerun",
    "quiet": "--quiet",
    "print_as": "--print",
    **{f"client.{name}": flag for name, flag in CLIENT_FLAGS.items()},
}
DESTS = {"episode_dir": "episode_dir", "use_recommended": "recommended", "print_as": "print_as"}


class RunCommandError(UserError, ValueError):
    """A ``run`` command line without its episode folder (one line, exit status 2)."""


@functools.cache
def run_schema():
    """``run``'s config file: every ``RunConfig`` field (docs/config.md)."""
    from .config_files import ConfigSchema

    return ConfigSchema(command="run", root=RunConfig, flags=FLAG_NAMES)


def _given_flags(args: argparse.Namespace) -> dict:
    """The flags given in ``args`` by ``RunConfig`` key."""
    from .config_files import as_tuple, given_flags, switch_off, switch_on

    convert = {"picture": switch_off, "quiet": switch_on, "stage_models": as_tuple}
    return given_flags(args, FLAG_NAMES, DESTS, convert)


def run_config(args: argparse.Namespace) -> RunConfig:
    """The ``RunConfig`` of a ``run`` command line: the dataclass's defaults, then the config files
    (``--config``), then the dotted flags and the flags; ``model`` left out everywhere is the embedded
    model (none with ``--backend openai``: the server's)."""
    from unilm_nav.checkpoints.registry import DEFAULT_MODEL

    from .config_files import build_config, config_values

    schema = run_schema()
    found = config_values(schema, args)
    found.merge_flags(_given_flags(args), FLAG_NAMES)
    values = found.values
    if not values.get("episode_dir"):
        raise RunCommandError("EPISODE_DIR required (the episode folder; or episode_dir in --config)")
    fixed = {}
    if "model" not in values:
        fixed["model"] = "" if values.get("backend") == OPENAI else DEFAULT_MODEL
    return build_config(schema, found, fixed=fixed)


def _run(args: argparse.Namespace) -> int:
    from .config_files import config_yaml, run_then_write_config_yaml

    cfg = run_config(args)
    if args.print_config:
        print(config_yaml(run_schema(), cfg), end="")
        return 0
    # OUT/config.yaml beside the config.json the run writes once the episode ran
    result = run_then_write_config_yaml(run_schema(), cfg, cfg.out, lambda: run(cfg))
    return 0 if result.ok else 3


def add_recommended_flag(parser: argparse.ArgumentParser) -> None:
    """``--recommended/--no-recommended``, the same flag for ``run``, ``eval`` and ``demo``."""
    parser.add_argument(
        "--recommended",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="take the preset, backend and stage models the checkpoint recommends (its unilm_nav.json) "
        "where --preset / --backend / --stage-model are not given; --no-recommended: default, "
        "transformers, none",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run", help="run the pipeline on one episode folder")
    parser.add_argument(
        "episode_dir", nargs="?", help="the episode folder (required, here or as episode_dir in --config)"
    )
    from unilm_nav.checkpoints.registry import DEFAULT_MODEL

    parser.add_argument(
        "--model",
        help=f"registry name, Hugging Face id (local cache) or directory (default: the "
        f"embedded {DEFAULT_MODEL}); with --backend openai the served model's name "
        "(default: the server's first)",
    )
    from .backends.base import BACKENDS

    parser.add_argument(
        "--backend",
        choices=sorted(BACKENDS),
        help="how the model runs; default: the checkpoint's recommended backend (the embedded model's: "
        "transformers-pointer, which reads its pointer head, docs/usage.md), else transformers",
    )
    parser.add_argument("--answers", help="recorded answers (replay backend)")
    parser.add_argument(
        "--preset",
        help="pipeline preset (an ablation), e.g. no_view_selection; default: the checkpoint's "
        "recommended one, else default",
    )
    add_recommended_flag(parser)
    parser.add_argument(
        "--out", help="where result.json, result.png, config.json and config.yaml go (default runs/latest)"
    )
    parser.add_argument("--adapter", help="LoRA adapter directory")
    parser.add_argument(
        "--thinking-model", help="checkpoint for stages assigned to 'thinking' (thinking_base_pose)"
    )
    from .stage_models import STAGE_MODEL_HELP, stage_model_argument

    parser.add_argument(
        "--stage-model",
        action="append",
        type=stage_model_argument,
        metavar="STAGE=MODEL",
        help=STAGE_MODEL_HELP,
    )
    parser.add_argument("--device", help="default auto")
    parser.add_argument("--no-picture", action="store_true")
    from .rerun_log import rrd_path

    parser.add_argument(
        "--rerun",
        type=rrd_path,
        metavar="FILE.rrd",
        help="also write a 3-D recording of the run for the rerun viewer: views, depth points, target, "
        "goal and footprint (needs pip install 'unilm-nav[viz]'; docs/usage.md)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    from .backend_flags import add_backend_flags

    add_backend_flags(parser)
    parser.add_argument(
        "--print",
        dest="print_as",
        choices=PRINT_CHOICES,
        help="summary: one line; ros: the goal as geometry_msgs/PoseStamped YAML for `ros2 topic pub` "
        "(the summary goes to stderr; nothing on stdout if the run failed)",
    )
    from .config_files import add_config_options

    add_config_options(parser, run_schema)
    parser.set_defaults(handler=_run, recommended=None)  # None: not given (a file's key is not overridden)
