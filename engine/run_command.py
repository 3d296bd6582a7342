"""``unilm-nav run EPISODE_DIR``: one episode through the pipeline; writes result.json and result.png."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .backend_flags import OPENAI, ClientSettings


@dataclass(frozen=True)
class RunConfig:
    """Which episode, which model/backend, which preset, and where to write."""

    episode_dir: str
    model: str = ""
    backend: str = "transformers"
    answers: str | None = None
    preset: str = "default"
    out: str = "runs/latest"
    adapter: str | None = None
    thinking_model: str | None = None
    device: str = "auto"
    picture: bool = True
    stage_models: tuple[tuple[str, str], ...] = ()  # (stage, model): engine.stage_models
    print_as: str = (
        "summary"  # "summary": one line; "ros": the goal as PoseStamped YAML on stdout (PRINT_CHOICES)
    )
    client: ClientSettings = field(
        default_factory=ClientSettings
    )  # --backend openai: the server (backend_flags)

    def __post_init__(self) -> None:
        self.client.check(self.backend)


PRINT_CHOICES = ("summary", "ros")


def build_backends(cfg: RunConfig):
    from .backends import BackendConfig, create_backend
    from .stage_models import create_stage_backends

    main = cfg.client.apply(
        BackendConfig(model=cfg.model, answers=cfg.answers, adapter=cfg.adapter, device=cfg.device)
    )
    backends = {"default": create_backend(cfg.backend, main)}
    if cfg.thinking_model:  # on the same server when the model is served, else in this process
        thinking = OPENAI if cfg.backend == OPENAI else "transformers"
        backends["thinking"] = create_backend(
            thinking, cfg.client.apply(BackendConfig(model=cfg.thinking_model, device=cfg.device))
        )
    backends.update(create_stage_backends(cfg.backend, main, cfg.stage_models))
    return backends


def run(cfg: RunConfig):
    from .api_inputs import goal_header
    from .episode import load_episode
    from .pipeline import Pipeline
    from .pipeline_config import get_preset
    from .visualize import draw_result

    if cfg.print_as not in PRINT_CHOICES:
        raise ValueError(f"RunConfig.print_as must be one of {PRINT_CHOICES}, got {cfg.print_as!r}")
    episode = load_episode(cfg.episode_dir)
    header = goal_header(
        episode
    )  # a bad world_frame / stamps in episode.json is refused before the model loads
    from .stage_models import with_stage_models

    preset = with_stage_models(get_preset(cfg.preset), cfg.stage_models)
    backends = build_backends(cfg)
    if "thinking" not in backends and any(key == "thinking" for _, key in preset.stage_backends):
        backends["thinking"] = backends["default"]  # no Thinking checkpoint given: same model for every stage
    result = Pipeline(backends, preset).run(episode)
    result.world_frame, result.stamp = header.world_frame, header.stamp
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    result.write_json(out / "result.json")
    (out / "config.json").write_text(
        json.dumps({"run": dataclasses.asdict(cfg), "pipeline": preset.to_dict()}, indent=2, default=str)
    )
    if cfg.picture:
        draw_result(episode, result, out / "result.png")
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


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run", help="run the pipeline on one episode folder")
    parser.add_argument("episode_dir")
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
        default="transformers",
        choices=sorted(BACKENDS),
        help="how the model runs (default transformers; transformers-pointer reads the embedded "
        "model's pointer head, see docs/backends.md)",
    )
    parser.add_argument("--answers", help="recorded answers (replay backend)")
    parser.add_argument(
        "--preset", default="default", help="pipeline preset (an ablation), e.g. no_view_selection"
    )
    parser.add_argument("--out", default="runs/latest")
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
    parser.add_argument("--device", default="auto")
    parser.add_argument("--no-picture", action="store_true")
    from .backend_flags import add_backend_flags, client_settings_from_args

    add_backend_flags(parser)
    parser.add_argument(
        "--print",
        dest="print_as",
        default="summary",
        choices=PRINT_CHOICES,
        help="summary: one line; ros: the goal as geometry_msgs/PoseStamped YAML for `ros2 topic pub` "
        "(the summary goes to stderr; nothing on stdout if the run failed)",
    )
    parser.set_defaults(
        handler=lambda a: (
            0
            if run(
                RunConfig(
                    episode_dir=a.episode_dir,
                    model=a.model or ("" if a.backend == OPENAI else DEFAULT_MODEL),
                    backend=a.backend,
                    answers=a.answers,
                    preset=a.preset,
                    out=a.out,
                    adapter=a.adapter,
                    thinking_model=a.thinking_model,
                    device=a.device,
                    picture=not a.no_picture,
                    stage_models=tuple(a.stage_model or ()),
                    print_as=a.print_as,
                    client=client_settings_from_args(a, a.backend),
                )
            ).ok
            else 3
        )
    )
