"""``unilm-nav demo``: one benchmark episode end to end, offline, in one command.

Why it exists: the shortest proof on a fresh machine that every part runs together, with no network
and no downloaded weights (the default model is the embedded ``unilm-nav-tiny``). It regenerates
one episode of a benchmark split (``splits`` + ``episodes.regenerate``), asks the method for a goal
(``methods.create_method``: the pipeline on ``--model`` with ``--preset`` / ``--adapter``, or a
``--baseline``), executes and scores it exactly as ``unilm-nav eval`` does (``scoring.score_episode``,
which runs ``execute`` and ``attribution``), and writes ``OUT/result.json`` (atomically) and
``OUT/result.png`` (``demo_picture``: per leg the K views, the chosen one framed with the red dot and
the label's point ringed green, and the top-down map of the scene's true occupancy grid with the goal
pose against the label pose, a scale bar, the outcome in its own band). ``--model`` takes
anything ``unilm-nav eval --model`` does (registry name, cached Hugging Face id, directory): the
name goes unchanged through ``MethodConfig`` to the backend, which resolves it with
``checkpoints.resolve``. The exit status is 0 whenever the demo ran, whatever the episode's outcome.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from unilm_nav.checkpoints.registry import DEFAULT_MODEL  # the embedded default model (registry name)
from unilm_nav.engine.backend_flags import FLAGS as CLIENT_FLAGS
from unilm_nav.engine.backend_flags import OPENAI, ClientSettings

from unilm_nav.errors import UserError


class DemoError(UserError, ValueError):
    """A demo option names something that does not exist (an episode index, a split)."""


@dataclass(frozen=True)
class DemoConfig:
    """Which episode (``split`` and its ``episode`` index), which method, and where to write.

    ``baseline`` (oracle | heuristic | no_last_mile | random) replaces the model; ``image_scale``
    renders the robot camera smaller (as ``unilm-nav eval --image-scale``), for quick checks.
    ``preset``, ``backend`` and ``stage_models`` (``(stage, model)`` pairs run on other checkpoints,
    ``engine.stage_models``): ``None`` follows the rule ``run`` and ``eval`` follow
    (``engine.recommended.resolve_method_settings``): what the checkpoint recommends (the embedded
    default's measured best: ``zoom_snap_repair`` on ``transformers-pointer``, which reads its
    pointer head), else ``"default"``, ``transformers`` and none; ``use_recommended=False`` ignores
    the recommendation.
    ``client``: the server of ``backend="openai"`` (``engine.backend_flags``); ``model`` is then the
    served model's name (empty: the server's first) and nothing is recommended (the checkpoint is there).
    ``quiet`` silences the progress lines on stderr."""

    model: str = DEFAULT_MODEL
    baseline: str | None = None
    preset: str | None = None
    adapter: str | None = None
    split: str = "smoke"
    episode: int = 0
    out: str = "runs/demo"
    image_scale: float = 1.0
    device: str = "auto"
    backend: str | None = None
    stage_models: tuple[tuple[str, str], ...] | None = None
    use_recommended: bool = True
    client: ClientSettings = field(default_factory=ClientSettings)
    quiet: bool = False

    def __post_init__(self) -> None:
        from .splits import get_split

        try:
            specs = get_split(self.split)
        except KeyError as error:
            raise DemoError(error.args[0]) from None
        if not 0 <= self.episode < len(specs):
            raise DemoError(
                f"--episode {self.episode} is out of range: split {self.split!r} has {len(specs)} "
                f"episodes (indices 0..{len(specs) - 1})"
            )
        self.method_config()  # an unknown baseline or preset raises here, listing the valid names

    @property
    def spec(self):
        from .splits import get_split

        return get_split(self.split)[self.episode]

    @property
    def label(self) -> str:
        return f"{self.split}/{self.episode}"

    def method_config(self):
        from .methods import MethodConfig

        if self.baseline is not None:
            if self.stage_models:
                raise DemoError("--stage-model needs a model, not --baseline")
            return MethodConfig(baseline=self.baseline)
        settings = self.settings()
        return MethodConfig(
            model=self.model,
            adapter=self.adapter,
            preset=settings.preset,
            device=self.device,
            backend=settings.backend,
            stage_models=settings.stage_models,
            client=self.client,
        )

    def settings(self):
        """The ``MethodSettings`` the method runs (``engine.recommended``); a baseline's are the plain
        ones, and it takes no recommendation."""
        from unilm_nav.checkpoints.resolve import CheckpointError
        from unilm_nav.engine.recommended import resolve_method_settings

        try:
            return resolve_method_settings(
                "" if self.baseline is not None else self.model,
                self.preset,
                self.backend,
                self.stage_models,
                self.use_recommended,
            )
        except CheckpointError as error:  # no such checkpoint, or its unilm_nav.json: named
            raise DemoError(str(error)) from None


@dataclass(frozen=True)
class DemoResult:
    """What the demo wrote: ``record`` is ``result.json``'s content, ``summary`` the terminal line."""

    record: dict
    summary: str
    result_json: Path
    result_png: Path

    @property
    def success(self) -> bool:
        return bool(self.record["success"])


def _floats(values, digits: int = 4):
    return None if values is None else [round(float(v), digits) for v in values]


def _leg_records(episode, goals, outcome) -> list[dict]:
    """Per leg, from the benchmark's own leg records; the attributed failure goes to the first leg
    that did not succeed (as the runner's failure card does), later legs did not run."""
    failed = next((i for i, leg in enumerate(outcome.legs) if leg["success"] is not True), None)
    records = []
    for i, (leg, goal, scored) in enumerate(zip(episode.legs, goals, outcome.legs)):
        success = scored["success"] is True
        stage, reason = None, None
        if i == failed:
            stage, reason = outcome.failure_stage, outcome.failure_reason or scored["reason"] or "failed"
        elif not success:
            reason = f"not run: the {episode.legs[failed].kind} leg failed"
        records.append(
            {
                "kind": leg.kind,
                "leg_id": leg.leg_id,
                "object": leg.object_name,
                "receptacle": leg.receptacle_name,
                "instruction": leg.episode.task.instruction,
                "num_views": leg.episode.num_views,
                "selected_view": goal.view,
                "pixel": _floats(goal.pixel, 2),
                "target_world": _floats(goal.target_world),
                "pose_world": _floats(goal.pose_world),
                "arm_reach": goal.arm_reach,
                "arm_lift": goal.arm_lift,
                "method_failed_stage": goal.failed_stage or None,
                "method_failure": goal.failure or None,
                "executed": scored["executed"],
                "reached": scored["reached"],
                "success": success,
                "failed_stage": stage,
                "failure_reason": reason,
                "diagnostics": {
                    name: scored[name]
                    for name in (
                        "view_correct",
                        "affordance_hit",
                        "affordance_pixel_error",
                        "pose_feasible",
                        "pose_distance_to_feasible",
                        "pose_problem",
                    )
                },
                "execution": scored["execution"],
                "label": scored["label"],
                "stage_latency_s": scored["stage_latency_s"],
                "retries": goal.retries,
                "parse_failures": goal.parse_failures,
                "raw": scored["raw"],
            }
        )
    return records


def _record(cfg: DemoConfig, method_cfg, model_path, episode, goals, outcome, seconds: dict) -> dict:
    from .splits import SPLIT_VERSION

    spec, first, last = episode.spec, episode.legs[0], episode.legs[-1]
    return {
        "episode": cfg.label,
        "key": spec.key,
        "split": cfg.split,
        "split_version": SPLIT_VERSION,
        "index": cfg.episode,
        "robot": spec.robot,
        "kind": spec.kind,
        "relational": spec.relational,
        "family": spec.family,
        "scene_index": episode.scene_index,
        "task": {
            "kind": spec.kind,
            "object": first.object_name,
            "receptacle": last.receptacle_name,
            "instruction": last.episode.task.instruction,
        },
        "model": {
            "method": method_cfg.name,
            "baseline": method_cfg.baseline,
            "model": None if method_cfg.baseline else method_cfg.model,
            "path": model_path,
            "preset": None if method_cfg.baseline else method_cfg.preset,
            "adapter": method_cfg.adapter,
            "stage_models": dict(method_cfg.stage_models),
            **cfg.settings().record(),  # recommended_by (the file) and recommended_fields
        },
        "success": bool(outcome.success),
        "failed_stage": None if outcome.success else outcome.failure_stage,
        "failure_reason": None if outcome.success else (outcome.failure_reason or "failed"),
        "ovmm": {
            "find_obj": outcome.find_obj,
            "pick": outcome.pick,
            "find_rec": outcome.find_rec,
            "place": outcome.place,
        },
        "legs": _leg_records(episode, goals, outcome),
        "seconds": seconds,
        "config": {**dataclasses.asdict(cfg), **({"model": None} if cfg.baseline else {})},
    }


def _point(pixel) -> str:
    return "no point" if pixel is None else f"point ({round(pixel[0])},{round(pixel[1])})"


def _leg_summary(leg: dict) -> str:
    pose = (
        "no pose" if leg["pose_world"] is None else "pose ({:.2f}, {:.2f}, {:.2f})".format(*leg["pose_world"])
    )
    return f"view {leg['selected_view']}, {_point(leg['pixel'])}, {pose}"


def summary_line(record: dict, out: Path) -> str:
    """The one terminal line: outcome, what the method chose per leg, and where the files are."""
    legs = record["legs"]
    chosen = (
        _leg_summary(legs[0])
        if len(legs) == 1
        else "; ".join(f"{leg['kind']}: {_leg_summary(leg)}" for leg in legs)
    )
    status = (
        "SUCCESS" if record["success"] else f"FAILED at {record['failed_stage']}: {record['failure_reason']}"
    )
    status = " ".join(status.split())  # one line, whatever the reason text holds
    return f"demo {record['episode']} {record['robot']} {record['kind']}: {status} ({chosen}) -> {out}/result.json, result.png"


def draw_demo(path: Path, episode, goals, record: dict) -> Path:
    """``result.png``: ``demo_picture.render_demo``'s sheet (per leg the K views, the chosen one framed
    with the red dot, and the leg's benchmark map), written to a temporary name, then renamed."""
    from PIL import Image

    from .demo_picture import render_demo

    tmp_path = path.with_name(path.name + ".tmp")
    Image.fromarray(render_demo(episode, goals, record).image).save(tmp_path, format="PNG")
    tmp_path.replace(path)
    return path


def run(cfg: DemoConfig) -> DemoResult:
    """Regenerate the episode, ask the method, execute and score it, write both files."""
    from unilm_nav.engine.offscreen import prepare_offscreen_rendering

    prepare_offscreen_rendering()  # MUJOCO_GL=egl and Triton first, before data_gen imports mujoco
    from unilm_nav.engine.recommended import check_checkpoints
    from unilm_nav.engine.run_command import progress_printer, silence_loading_bars

    from .episodes import EpisodeSettings, regenerate
    from .methods import create_method
    from .predictions import write_json_atomic
    from .scoring import score_episode

    say = progress_printer("demo", cfg.quiet)
    settings = EpisodeSettings(image_scale=cfg.image_scale)
    method_cfg = cfg.method_config()
    if method_cfg.baseline is None:  # a wrong name or an incomplete folder: named before torch loads
        check_checkpoints(method_cfg.backend, method_cfg.model, method_cfg.stage_models, adapter=cfg.adapter)
        if cfg.quiet and method_cfg.backend != OPENAI:
            silence_loading_bars()
    tic = time.perf_counter()
    taken = cfg.settings().taken
    say(
        f"loading {method_cfg.name}"
        + (f" (recommended by the checkpoint: {', '.join(taken)})" if taken else "")
    )
    method = create_method(method_cfg, settings)  # first: a missing model fails before any rendering
    try:
        loaded = time.perf_counter()
        say(f"regenerating episode {cfg.label} ({cfg.spec.robot} {cfg.spec.kind}) in MuJoCo")
        episode = regenerate(cfg.spec, settings)
        regenerated = time.perf_counter()
        say(f"asking the method for {len(episode.legs)} leg(s)")
        if hasattr(method, "stage_progress"):  # a pipeline method: a line per stage too
            method.stage_progress = lambda stage: say(f"stage {stage}")
        goals = method.goals(list(episode.legs))
        answered = time.perf_counter()
        say("executing and scoring the goal in MuJoCo")
        outcome = score_episode(episode, goals, method_cfg.name)
        scored = time.perf_counter()
    finally:
        method.close()
    checkpoint = getattr(getattr(method, "backends", {}).get("default"), "checkpoint", None)
    seconds = {
        "load_method": loaded - tic,
        "regenerate": regenerated - loaded,
        "method": answered - regenerated,
        "execute_and_score": scored - answered,
    }
    record = _record(
        cfg,
        method_cfg,
        None if checkpoint is None else str(checkpoint.path),
        episode,
        goals,
        outcome,
        {name: round(value, 3) for name, value in seconds.items()},
    )
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    draw_demo(out / "result.png", episode, goals, record)
    record["seconds"]["total"] = round(time.perf_counter() - tic, 3)
    write_json_atomic(out / "result.json", record)
    return DemoResult(record, summary_line(record, out), out / "result.json", out / "result.png")


# DemoConfig key -> the flag that sets it (its argparse dest: the flag's name with "_" for "-")
FLAG_NAMES = {
    "model": "--model",
    "baseline": "--baseline",
    "preset": "--preset",
    "adapter": "--adapter",
    "split": "--split",
    "episode": "--episode",
    "out": "--out",
    "image_scale": "--image-scale",
    "device": "--device",
    "backend": "--backend",
    "stage_models": "--stage-model",
    "use_recommended": "--recommended",
    "quiet": "--quiet",
    **{f"client.{name}": flag for name, flag in CLIENT_FLAGS.items()},
}
DESTS = {"use_recommended": "recommended", "stage_models": "stage_model"}


@functools.cache
def demo_schema():
    """``demo``'s config file: every ``DemoConfig`` field (docs/config.md)."""
    from unilm_nav.engine.config_files import ConfigSchema

    return ConfigSchema(command="demo", root=DemoConfig, flags=FLAG_NAMES)


def _given_flags(args: argparse.Namespace) -> dict:
    """The flags given in ``args`` by ``DemoConfig`` key."""
    from unilm_nav.engine.config_files import as_tuple, given_flags, switch_on

    return given_flags(args, FLAG_NAMES, DESTS, {"quiet": switch_on, "stage_models": as_tuple})


def demo_config(args: argparse.Namespace) -> DemoConfig:
    """The ``DemoConfig`` of a ``demo`` command line: the dataclass's defaults, then the config files
    (``--config``), then the dotted flags and the flags; ``model`` left out everywhere is the embedded
    model (none with ``--backend openai``: the server's)."""
    from unilm_nav.engine.config_files import build_config, config_values

    schema = demo_schema()
    found = config_values(schema, args)
    found.merge_flags(_given_flags(args), FLAG_NAMES)
    v = found.values
    with found.blaming("model", "baseline", flags=FLAG_NAMES):
        if v.get("baseline") and v.get("model"):
            raise DemoError("give --model or --baseline, not both")
    client = ClientSettings(**{name: v.get(f"client.{name}") for name in CLIENT_FLAGS})
    # a server flag that does not fit the backend: BackendFlagError, one line and exit 2
    with found.blaming("client.", "backend", flags=FLAG_NAMES):
        if not v.get("baseline"):
            client.check(v.get("backend"))
    fixed = {"client": client}
    if "model" not in v:
        fixed["model"] = "" if v.get("backend") == OPENAI else DEFAULT_MODEL
    return build_config(schema, found, fixed=fixed)


def _demo(args: argparse.Namespace) -> int:
    from unilm_nav.engine.config_files import CONFIG_YAML, config_yaml, write_text_atomic

    from unilm_nav.errors import UserError

    from .episodes import EpisodeUnavailable

    # The demo's terminal output is its one summary line: no weight-loading progress bars (read by
    # huggingface_hub when first imported, which transformers follows).
    os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
    try:  # the errors a user can cause (a name, an index, a missing checkpoint); anything else is a bug
        cfg = demo_config(args)
        if args.print_config:
            print(config_yaml(demo_schema(), cfg), end="")
            return 0
        result = run(cfg)
    except UserError:
        raise  # the console script prints it as one line, exit status 2
    except (KeyError, EpisodeUnavailable) as error:  # a name the demo looked up, an episode it cannot build
        raise DemoError(str(error.args[0] if error.args else error)) from None
    # OUT/config.yaml beside result.json, once the demo ran: --config OUT/config.yaml runs it again
    write_text_atomic(Path(cfg.out) / CONFIG_YAML, config_yaml(demo_schema(), cfg))
    print(result.summary)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    from .cli import _scale

    parser = subparsers.add_parser(
        "demo", help="one benchmark episode end to end, offline: result.json and result.png"
    )
    parser.add_argument(
        "--model",
        help=f"registry name, Hugging Face id (local cache) or directory "
        f"(default: the embedded {DEFAULT_MODEL})",
    )
    parser.add_argument("--baseline", help="oracle | heuristic | no_last_mile | random, instead of a model")
    parser.add_argument(
        "--preset",
        help="pipeline preset (an ablation), e.g. no_view_selection; default: the "
        "checkpoint's recommended one (the embedded model's), else default",
    )
    from unilm_nav.engine.run_command import add_recommended_flag

    add_recommended_flag(parser)
    parser.add_argument("--adapter", help="LoRA adapter directory")
    from unilm_nav.engine.stage_models import STAGE_MODEL_HELP, stage_model_argument

    parser.add_argument(
        "--stage-model",
        action="append",
        type=stage_model_argument,
        metavar="STAGE=MODEL",
        help=STAGE_MODEL_HELP,
    )
    parser.add_argument("--split", help="benchmark split: smoke | val | test (default smoke)")
    parser.add_argument("--episode", type=int, help="episode index in the split (default 0)")
    parser.add_argument("--out", help="where result.json, result.png and config.yaml go (default runs/demo)")
    parser.add_argument(
        "--image-scale", type=_scale, help="render scale of the robot camera (0, 1]; default 1"
    )
    parser.add_argument("--device", help="default auto")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    from unilm_nav.engine.backends.base import BACKENDS

    parser.add_argument(
        "--backend",
        choices=sorted(BACKENDS),
        help="how the model runs; default: the checkpoint's recommended backend (the embedded "
        "model's: transformers-pointer), else transformers",
    )
    from unilm_nav.engine.backend_flags import add_backend_flags

    add_backend_flags(parser)
    from unilm_nav.engine.config_files import add_config_options

    add_config_options(parser, demo_schema)
    parser.set_defaults(handler=_demo, recommended=None)  # None: not given (a file's key is not overridden)


__all__ = ["DEFAULT_MODEL", "DemoConfig", "DemoError", "DemoResult", "draw_demo", "run", "summary_line"]
