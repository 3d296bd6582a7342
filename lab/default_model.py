"""The recipe of the embedded default models, ``unilm-nav-tiny`` and its base, as one seeded command.

No weights can be downloaded on our machines, so the default backend is trained here with our own
kit, end to end, from random weights. The two models mirror the user's comparison, a zero-shot
model against the same model tuned on last-mile supervision. ``RecipeConfig``'s defaults are the
shipped models' recipe; each step names its option:

1. ``data_gen``: last-mile supervision (all three stages) for both robots, from two disjoint scene
   seeds (``RecipeConfig.base_scenes`` for seed 0, ``tune_scenes`` for seed 1), rendered at half
   size (the model's budget is smaller still), labels with the arm-scene collision check;
2. generic pointing data, nothing from MuJoCo: ``finetune.synthetic`` records ("pick up the red
   mug": coloured squares with 1-3 distractors on plain floors, each target called by a random
   scene noun, all three stages, portrait and landscape; ``SYNTHETIC_SETS``);
3. a Qwen3-VL-architecture checkpoint with random weights (``DEFAULT_TINY_CONFIG``, ``make-tiny``,
   its vision position table a 2-D sine-cosine table);
4. ``lab.vision_pretrain --objective digits`` on the seed-0 MuJoCo images and as many synthetic
   ones: the vision tower and merger learn to write into each image token a fixed code of its
   position (in tenths of the image side) and of the named palette colours it holds, the palette
   block at scale 1 (no labels: only the images; ``vision_objective``, ``vision_palette_scale``,
   ``vision_on_synthetic``; ``lab/LOG.md``, "The palette code" and "Where the readout is
   learned"); the tower and merger stay frozen from here on;
5. the one-square phase (``readout_steps``; ``--readout-steps 0`` skips it): ``unilm-nav tune
   --preset scratch-tiny --freeze-vision`` (this and every tuning step below with the pointer loss,
   ``lab/pointer_loss.py``, unless said) on one-square affordance records (``READOUT_SETS``):
   the language model first learns to read a square's position out of the frozen code, with
   nothing else to find ("A one-square phase first");
6. ``unilm-nav tune --preset scratch-tiny --freeze-vision`` on the synthetic data, affordance
   records twice per epoch (the language model in full, with pointer supervision): the **base**
   model, ``unilm-nav-tiny-base``, which has never seen a last-mile label: the "zero-shot" side;
7. the last-mile step on the seed-0 and seed-1 data (``tune_preset``): ``scratch-tiny`` tunes the
   language model in full (the shipped model; its export is the tuned model), ``lora-default``
   an adapter, then ``tune merge``; the pointer supervised on the label's whole region box
   (``tune_pointer_target``), base-pose answers relabelled to the feasible pose nearest the robot
   (``tune_base_pose_label``), affordance and base-pose records weighted up
   (``tune_stage_weights``);
8. the pose drill (``drill_steps``; 0 skips it, and step 7's model is then the default): step 7's
   model trained on, in full, on synthetic base-pose records only, whose answers stand where
   data_gen's labels do (``DRILL_SETS``, pose rule "arm"), without the pointer loss (the export
   keeps step 7's pointer head): the **tuned** default model, ``unilm-nav-tiny``;
9. optionally, the format step (``format_steps``, 600 measured; 0, the default, skips it): the
   drilled model's top text layer alone (``format_layers``) on the drill's records with last-mile
   view-selection and affordance records mixed in (``format_weights``): the drill alone had made the
   model write base-pose JSON for every prompt left unconstrained; with the layers under the top one
   frozen, the pointer head reads exactly what the drill's did. Off by default: it cost benchmark
   success (``lab/LOG.md``, "The format step").

Why step 4 and the freezing: trained jointly from random weights, the vision tower never kept a
token's position strongly enough for the language model to read it out as coordinate digits
(``lab.probe``: the first x digit stayed at chance on synthetic images). With the code
written in and then frozen, 600 synthetic steps reached 0.94 on the first x digit and 19 % of
points within 10 px (``lab/LOG.md``, "What fixed the readout"). Why a synthetic base: trained on
the MuJoCo data directly, the language model did not learn to find the named object among the furniture in 900
steps (validation loss equal with shuffled images); on squares it learns to point first.

``python -m lab.default_model --work DIR [--install]``, from a checkout, runs it (every step resumes or is
skipped when its output exists; a finished step is not redone when an option changes, so give a
changed recipe a new ``--work``) and, with ``--install``, copies both models into this package
(``checkpoints/unilm-nav-tiny*/``), keeping their model cards.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from unilm_nav.checkpoints.registry import EMBEDDED_ROOT
from unilm_nav.checkpoints.tiny import EMBEDDED_TINY_CONFIG, TinyConfig

DEFAULT_TINY_CONFIG = EMBEDDED_TINY_CONFIG  # the shipped models' shape (checkpoints.tiny)
BASE_NAME, DEFAULT_NAME = "unilm-nav-tiny-base", "unilm-nav-tiny"
TUNE_PRESETS = ("lora-default", "scratch-tiny")  # the last-mile step: LoRA, or the language model in full

# The base's generic pointing data: (folder, (width, height), seed, train records, val records),
# squares of 4-10 % of the shorter side with 1-3 distractors, all three stages.
SYNTHETIC_SETS = (
    ("portrait", (224, 320), 1, 1000, 32),
    ("landscape", (320, 224), 2, 1000, 32),
    ("portrait2", (224, 320), 3, 1000, 0),
    ("landscape2", (320, 224), 4, 1000, 0),
)
# The one-square phase's data, in the same layout: one square of 1/10 of the shorter side, no
# distractor, affordance records only (``SyntheticConfig``'s defaults; the set of the probe
# experiment, ``runs/rep/syn`` in lab/LOG.md, on which the readout was first learned).
READOUT_SETS = (("landscape", (320, 224), 0, 3000, 64),)
# The pose drill's synthetic base-pose records: (robot, seed, train records, val records), answers
# where data_gen's labels stand (``SyntheticConfig.pose_rule`` "arm"), on small plain images: the
# lesson is the function of the prompt's numbers, which the image does not carry.
DRILL_SETS = (("stretch", 11, 3000, 64), ("b2z1", 12, 3000, 64))
DRILL_IMAGE_SIZE = (96, 64)


@dataclass(frozen=True)
class RecipeConfig:
    """Every choice of the recipe; the defaults are the shipped models' (``build-default`` with no
    option rebuilds them). Scenes per robot of the two last-mile datasets (seed 0, seed 1), steps of
    each run, and the seed of the random initialisation and of every run. The comments name the
    measurement behind each default and the earlier choice it replaced (``lab/LOG.md``)."""

    work: str = "runs/default-model"
    base_scenes: int = 400
    tune_scenes: tuple[tuple[str, int], ...] = (("stretch", 800), ("b2z1", 600))
    base_steps: int = 600
    tune_steps: int = 900
    # steps of the one-square phase between vision pretraining and the base (0: none, as the model
    # shipped before 2026-12-18), on its sets (READOUT_SETS' layout): the base then reads its first x
    # digit on its mixed synthetic data 0.405 of the time instead of 0.160 ("A one-square phase first")
    readout_steps: int = 600
    readout_sets: tuple[tuple[str, tuple[int, int], int, int, int], ...] = READOUT_SETS
    vision_pretrain_steps: int = 600
    # "code": the code's colour block is the synthetic colour class, empty on MuJoCo images (the
    # earlier model); "palette": the share of each named scene colour, read from the pixels, so a
    # colour word finds the same dimension on squares and in MuJoCo scenes (lab.vision_pretrain;
    # lab/LOG.md, "The palette code"); "digits": the palette code with the position in
    # tenths of the image side, the answer's first digit, the same for portrait and landscape grids
    vision_objective: str = "digits"
    # repeat factors per stage of the synthetic base's data and of the last-mile step's data
    # (--base-stage-weight / --tune-stage-weight; none for the earlier model)
    base_stage_weights: tuple[tuple[str, float], ...] = (("affordance", 2.0),)
    tune_stage_weights: tuple[tuple[str, float], ...] = (("affordance", 3.0), ("base_pose", 2.0))
    # the last-mile step's pointer target on affordance answers (lab.pointer_loss.POINTER_TARGETS):
    # "region", every token of the label's region box, or "pixel" (the earlier model)
    tune_pointer_target: str = "region"
    # the last-mile step's preset: "scratch-tiny" (the language model in full, vision still frozen;
    # no merge) or "lora-default" (the earlier model: an adapter, then merged); read from the pointer
    # head the full step hit 18.9 % and 17.2 % of affordance legs with two seeds ("Reading the
    # pointer head")
    tune_preset: str = "scratch-tiny"
    # which feasible pose the last-mile step's base-pose records teach (finetune.pose_labels):
    # "nearest", the pose on the label's ring nearest the robot, or "labelled" (the earlier model:
    # data_gen's most-clearance pose); pose feasibility 3.9 -> 7.3 % in one run
    tune_base_pose_label: str = "nearest"
    # steps of the pose drill after the last-mile step (0: none, the model shipped before
    # 2026-12-18's second build): the tuned model trained on DRILL_SETS' arm-rule base-pose records
    # alone, so the base pose follows the prompt's 3D point (lab/LOG.md, "The drill on the
    # benchmark": pose feasibility 7.3 -> 17.6 %, all-task SR 1.1 -> 6.9 %; mixed into last-mile
    # records instead, the drill taught nothing)
    drill_steps: int = 800
    drill_sets: tuple[tuple[str, int, int, int], ...] = DRILL_SETS
    # the only text decoder layers the drill trains (None: all, the shipped model; negative counts
    # from the last): with the lower layers frozen the pointer head (layer -2) reads exactly what
    # step 7's did, but the top layer alone, or the top two with layer 2's attention scores kept,
    # did not learn the drill (lab/LOG.md, "The drill above the pointer head")
    drill_layers: tuple[int, ...] | None = None
    # stage weights of step 7's last-mile records mixed into the drill's (empty: the drill's records
    # alone, the shipped model; mixed in at about 63 % of the samples the drill taught nothing)
    drill_mix_weights: tuple[tuple[str, float], ...] = ()
    # steps of the format step after the drill (0: none, the shipped model): the drilled model's top
    # text layer (format_layers) on the drill's records with last-mile records mixed in
    # (format_weights), so view selection and affordance answers parse again without the grammar,
    # while the layers under it, the pointer head's among them, stay the drill's bit for bit. Off
    # because it cost the benchmark: all-task SR 6.9 -> 4.2 % with the pointer readout (the view
    # answers moved), affordance hits 12.9 -> 15.9 % (lab/LOG.md, "The format step")
    format_steps: int = 0
    format_layers: tuple[int, ...] = (-1,)
    format_weights: tuple[tuple[str, float], ...] = (("view_selection", 0.2), ("affordance", 1.0))
    synthetic_sets: tuple[tuple[str, tuple[int, int], int, int, int], ...] = SYNTHETIC_SETS
    # call each synthetic target by a random scene noun, so only its colour word names it
    # (finetune.synthetic.SyntheticConfig.nouns); off (the earlier model): "the red cube", each
    # colour its own noun
    synthetic_scene_nouns: bool = True
    # where the synthetic base-pose answers stand (finetune.synthetic.POSE_RULES): "front" (75 % of
    # max reach from the base centre, facing with the front; the shipped models) or "arm" (the
    # robot's arm geometry, the function of the prompt's numbers the last-mile labels use; not yet
    # measured)
    synthetic_pose_rule: str = "front"
    # pretrain the vision tower on the synthetic images as well as the seed-0 MuJoCo images (the
    # same number from each), so its code is pretrained on the images the base learns to read it
    # on (a code tower pretrained on MuJoCo alone was wrong on squares; lab/LOG.md, "Where
    # the readout is learned"); off (the earlier model): MuJoCo images only
    vision_on_synthetic: bool = True
    # the palette block's scale in the vision code (None: the code's own, 4): at 4 a language
    # model trained on the squares did not learn to read the position in 600 steps, at 1 it did
    # (lab/LOG.md, "Where the readout is learned")
    vision_palette_scale: float | None = 1.0
    # arm-scene collision in the base-pose labels (data_gen LabelConfig.arm_clearance); the earlier
    # model's data predated that check and was made with it off (--no-arm-check)
    arm_check: bool = True
    # the pipeline preset the installed default recommends to ``unilm-nav demo``
    # (engine.recommended; None: none): the 2x second look on pick legs, the depth snap and the
    # pose repair was its best measured preset (all-task SR 7.9 -> 24.9 %, Overall 0 -> 9.1 under the old
    # grammar: lab/LOG.md, "Not a training step: the geometry around the model")
    demo_preset: str | None = "zoom_snap_repair"
    workers: int = 2
    seed: int = 0
    image_scale: float = 0.5
    install: bool = False

    def recommended(self) -> dict | None:
        """The ``recommended`` block the installed default model carries, or ``None``."""
        if self.demo_preset is None:
            return None
        return {
            "preset": self.demo_preset,
            "backend": "transformers-pointer",
            "why": "its best measured preset on the benchmark's test split, read from its pointer head (README)",
        }


def _generate(out: Path, robot: str, scenes: int, seed: int, cfg: RecipeConfig) -> None:
    from unilm_nav.data_gen.config import DatasetConfig, GenConfig
    from unilm_nav.data_gen.episodes import RenderConfig
    from unilm_nav.data_gen.gen import run
    from unilm_nav.data_gen.labelling import LabelConfig

    labels = LabelConfig() if cfg.arm_check else LabelConfig(arm_clearance=None)
    dataset = DatasetConfig(
        scenes=scenes, seed=seed, robot=robot, render=RenderConfig(image_scale=cfg.image_scale), labels=labels
    )
    run(GenConfig(dataset=dataset, out=str(out), workers=cfg.workers, progress=False))


def _tune(
    preset: str,
    model: str,
    data: Path,
    out: Path,
    steps: int,
    seed: int,
    stage_weights=(),
    pointer_target: str = "pixel",
    base_pose_label: str = "labelled",
    pointer_weight: float = 1.0,
    language_layers: tuple[int, ...] | None = None,
) -> Path:
    """A tuning run with the vision tower and merger frozen (the module docstring says why), with the
    pointer-attention loss (``lab.pointer_loss``; ``pointer_weight`` 0 leaves it out);
    ``language_layers`` None trains every text layer."""
    from unilm_nav.finetune.presets import resolve_config
    from unilm_nav.finetune.train import run

    from lab.pointer_loss import PointerLoss

    overrides = {
        "model": model,
        "data_dir": str(data),
        "out": str(out),
        "loop.max_steps": steps,
        "loop.seed": seed,
        "loop.progress": False,
        "adapter.tune_vision": False,
        "adapter.tune_merger": False,
        "data.stage_weights": tuple(stage_weights) or None,
        "data.base_pose_label": base_pose_label,
        "adapter.language_layers": language_layers,
        "aux_losses": (PointerLoss(weight=pointer_weight, target=pointer_target),) if pointer_weight else (),
    }
    lora = resolve_config(preset, overrides).adapter.method == "lora"
    export = out / ("adapter" if lora else "model")
    if (export / ("adapter_config.json" if lora else "config.json")).exists():
        return export  # finished: skipped, as every step whose output exists
    result = run(resolve_config(preset, {**overrides, "resume": (out / "checkpoints").is_dir() or None}))
    return Path(result.export_dir)


def _synthetic(out: Path, sets, scene_nouns: bool = False, pose_rule: str = "front") -> Path:
    """The base's pointing data: small squares among 1-3 distractors, all three stages."""
    from unilm_nav.finetune.synthetic import scene_nouns as nouns

    return _write_sets(
        out,
        sets,
        stages=("affordance", "view_selection", "base_pose"),
        distractors=(1, 3),
        size_range=(0.04, 0.1),
        nouns=nouns() if scene_nouns else (),
        pose_rule=pose_rule,
    )


def _write_sets(out: Path, sets, **options) -> Path:
    """Each ``(name, size, seed, train, val)`` set as ``out/name``; sets already there are kept."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    for name, size, seed, train, val in sets:
        if (out / name).is_dir():
            continue
        partial = out / f"{name}.partial"  # written beside, renamed into place: a crash leaves no half set
        shutil.rmtree(partial, ignore_errors=True)
        write_synthetic_records(
            partial, SyntheticConfig(train=train, val=val, image_size=size, seed=seed, **options)
        )
        partial.rename(out / name)
    return out


def _drill_data(work: Path, cfg: RecipeConfig) -> Path:
    """``work/drill``: the drill's synthetic base-pose sets, one per robot; sets already there are kept.
    With ``drill_mix_weights``, ``work/drill-mix`` (``_mixed_data``)."""
    for robot, seed, train, val in cfg.drill_sets:
        _write_sets(
            work / "drill",
            ((robot, DRILL_IMAGE_SIZE, seed, train, val),),
            stages=("base_pose",),
            robot=robot,
            pose_rule="arm",
        )
    return _mixed_data(work) if cfg.drill_mix_weights else work / "drill"


def _mixed_data(work: Path) -> Path:
    """``work/drill-mix``: the drill's sets and the last-mile data side by side, as hard links (no
    copy; the reader does not follow symbolic links)."""
    mix = work / "drill-mix"
    if not mix.is_dir():
        partial = work / "drill-mix.partial"
        shutil.rmtree(partial, ignore_errors=True)
        shutil.copytree(work / "drill", partial / "drill", copy_function=os.link)
        for part in sorted((work / "data").iterdir()):  # s0, s1: beside drill/, as the measured run had them
            shutil.copytree(part, partial / part.name, copy_function=os.link)
        partial.rename(mix)
    return mix


def _vision_pretrain(model: Path, data: Path, synthetic: Path, out: Path, cfg: RecipeConfig) -> Path:
    from lab.vision_pretrain import VisionPretrainConfig, run

    if not (out / "config.json").exists():
        run(
            VisionPretrainConfig(
                model=str(model),
                data=str(data),
                out=str(out),
                steps=cfg.vision_pretrain_steps,
                seed=cfg.seed,
                objective=cfg.vision_objective,
                more_data=(str(synthetic),) if cfg.vision_on_synthetic else (),
                palette_scale=cfg.vision_palette_scale,
            )
        )
    return out


def run(cfg: RecipeConfig) -> dict:
    """Every step of the module docstring; returns the timings and where each model went."""
    from unilm_nav.checkpoints.tiny import make_tiny_checkpoint
    from unilm_nav.data_gen.shards import atomic_write_json
    from unilm_nav.finetune.export import MergeConfig, run_merge
    from unilm_nav.finetune.pose_labels import POSE_LABELS
    from unilm_nav.finetune.synthetic import POSE_RULES

    if cfg.tune_preset not in TUNE_PRESETS:  # refused before hours of earlier steps, not after them
        raise ValueError(f"RecipeConfig.tune_preset must be one of {TUNE_PRESETS}, got {cfg.tune_preset!r}")
    if cfg.demo_preset is not None:
        from unilm_nav.engine.pipeline_config import get_preset

        get_preset(cfg.demo_preset)  # an unknown name: KeyError with the valid ones, before any step
    if cfg.tune_base_pose_label not in POSE_LABELS:
        raise ValueError(
            f"RecipeConfig.tune_base_pose_label must be one of {POSE_LABELS}, got {cfg.tune_base_pose_label!r}"
        )
    if cfg.synthetic_pose_rule not in POSE_RULES:
        raise ValueError(
            f"RecipeConfig.synthetic_pose_rule must be one of {POSE_RULES}, got {cfg.synthetic_pose_rule!r}"
        )
    if cfg.drill_steps < 0:
        raise ValueError(f"RecipeConfig.drill_steps must be >= 0, got {cfg.drill_steps}")
    if cfg.drill_steps:
        from unilm_nav.engine.robots import get_robot
        from unilm_nav.finetune.config import AdapterConfig, DataConfig

        for robot, *_ in cfg.drill_sets:
            get_robot(robot)  # an unknown robot is refused here, not after the earlier steps
        if cfg.format_steps < 0:
            raise ValueError(f"RecipeConfig.format_steps must be >= 0, got {cfg.format_steps}")
        for weights in (cfg.drill_mix_weights, cfg.format_weights):  # unknown stages, negative weights
            DataConfig(stage_weights=tuple(weights)).weights()
        for layers in (cfg.drill_layers, cfg.format_layers):  # the same for layers the architecture lacks
            if layers is not None:
                AdapterConfig(language_layers=tuple(layers)).resolved_layers(DEFAULT_TINY_CONFIG.text_layers)
    work = Path(cfg.work)
    timings: dict[str, float] = {}

    def timed(name, step):
        started = time.perf_counter()
        value = step()
        timings[name] = round(time.perf_counter() - started, 1)
        return value

    for robot, scenes in (("stretch", cfg.base_scenes), ("b2z1", cfg.base_scenes)):
        timed(
            f"data_base_{robot}", lambda r=robot, n=scenes: _generate(work / "data" / "s0" / r, r, n, 0, cfg)
        )
    for robot, scenes in cfg.tune_scenes:
        timed(
            f"data_tune_{robot}", lambda r=robot, n=scenes: _generate(work / "data" / "s1" / r, r, n, 1, cfg)
        )
    synthetic = timed(
        "data_synthetic",
        lambda: _synthetic(
            work / "synthetic", cfg.synthetic_sets, cfg.synthetic_scene_nouns, cfg.synthetic_pose_rule
        ),
    )
    init = work / "init"
    if not (init / "config.json").exists():
        make_tiny_checkpoint(init, TinyConfig(**{**asdict(DEFAULT_TINY_CONFIG), "seed": cfg.seed}))
    pretrained = timed(
        "vision_pretrain",
        lambda: _vision_pretrain(init, work / "data" / "s0", synthetic, work / "vision", cfg),
    )
    if cfg.readout_steps:
        squares = timed("data_readout", lambda: _write_sets(work / "readout-squares", cfg.readout_sets))
        pretrained = timed(
            "train_readout",
            lambda: _tune(
                "scratch-tiny", str(pretrained), squares, work / "readout", cfg.readout_steps, cfg.seed
            ),
        )
    base = timed(
        "train_base",
        lambda: _tune(
            "scratch-tiny",
            str(pretrained),
            synthetic,
            work / "base",
            cfg.base_steps,
            cfg.seed,
            cfg.base_stage_weights,
        ),
    )
    adapter = timed(
        "train_adapter",
        lambda: _tune(
            cfg.tune_preset,
            str(base),
            work / "data",
            work / "tuned",
            cfg.tune_steps,
            cfg.seed,
            cfg.tune_stage_weights,
            cfg.tune_pointer_target,
            cfg.tune_base_pose_label,
        ),
    )
    merged = work / "merged"
    if adapter.name == "model":  # a full step: its export is the tuned model already
        merged = adapter
    elif not (merged / "config.json").exists():
        run_merge(MergeConfig(adapter=str(adapter), out=str(merged)))
    report = {"recipe": asdict(cfg), "timings_s": timings, "base": str(base), "adapter": str(adapter)}
    if cfg.drill_steps:  # the pose drill continues the tuned model; its export is then the default
        tuned, drill_data = merged, timed("data_drill", lambda: _drill_data(work, cfg))
        # mixed-in base-pose records teach what step 7's did (a drill record has no feasible set to relabel)
        label = cfg.tune_base_pose_label if cfg.drill_mix_weights else "labelled"
        merged = timed(
            "train_drill",
            lambda: _tune(
                "scratch-tiny",
                str(tuned),
                drill_data,
                work / "drilled",
                cfg.drill_steps,
                cfg.seed,
                cfg.drill_mix_weights,
                base_pose_label=label,
                pointer_weight=0.0,
                language_layers=cfg.drill_layers,
            ),
        )
        report["drilled_from"] = str(tuned)
        if cfg.format_steps:  # the top layer relearns the other stages' answer formats
            drilled, mix = merged, timed("data_format", lambda: _mixed_data(work))
            merged = timed(
                "train_format",
                lambda: _tune(
                    "scratch-tiny",
                    str(drilled),
                    mix,
                    work / "formatted",
                    cfg.format_steps,
                    cfg.seed,
                    cfg.format_weights,
                    base_pose_label=cfg.tune_base_pose_label,
                    pointer_weight=0.0,
                    language_layers=cfg.format_layers,
                ),
            )
            report["formatted_from"] = str(drilled)
    report.update(
        merged=str(merged), first_run_timings_s=_first_run_timings(work / "recipe.json", cfg, timings)
    )
    atomic_write_json(work / "recipe.json", report)
    if cfg.install:
        install(base, EMBEDDED_ROOT / BASE_NAME, BASE_NAME)
        install(merged, EMBEDDED_ROOT / DEFAULT_NAME, DEFAULT_NAME, cfg.recommended())
    return report


def _first_run_timings(path: Path, cfg: RecipeConfig, timings: dict) -> dict:
    """The step times of the run that did the work. A later run of the same recipe (to ``--install``,
    or after a crash) skips the finished steps and times them at about zero; the earlier report's
    times of those steps are kept, so ``recipe.json`` still says how long the build took."""
    try:
        earlier = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return dict(timings)
    recipe, current, defaults = (
        earlier.get("recipe") or {},
        json.loads(json.dumps(asdict(cfg))),
        json.loads(json.dumps(asdict(RecipeConfig()))),
    )
    # an option added since the earlier run is missing from its report: it ran with the default
    same = all(
        recipe.get(name, defaults[name]) == value for name, value in current.items() if name != "install"
    )
    first = (earlier.get("first_run_timings_s") or earlier.get("timings_s") or {}) if same else {}
    return {name: max(float(first.get(name, 0.0)), seconds) for name, seconds in timings.items()}


INSTALLED_FILES = (
    "config.json",
    "generation_config.json",
    "model.safetensors",
    "tokenizer.json",
    "tokenizer_config.json",
    "processor_config.json",
    "chat_template.jinja",
    "unilm_nav.json",
    "tune_config.json",
    "data_manifest.json",
)


def install(model_dir: Path, target: Path, registry_name: str, recommended: dict | None = None) -> Path:
    """Copy a trained checkpoint into the package (only the files serving needs), naming its registry
    entry in ``unilm_nav.json`` and, if given, the ``recommended`` demo settings
    (``engine.recommended``); the model card (``README.md``) in ``target`` is kept."""
    target.mkdir(parents=True, exist_ok=True)
    for name in INSTALLED_FILES:
        if (model_dir / name).exists():
            shutil.copy2(model_dir / name, target / name)
    metadata_path = target / "unilm_nav.json"
    metadata = json.loads(metadata_path.read_text()) if metadata_path.exists() else {}
    metadata["registry_name"] = registry_name
    metadata["recipe"] = "python -m lab.default_model (lab/default_model.py in the source checkout)"
    metadata.pop("tuned_from", None)  # absolute paths of the build machine; the card says what it came from
    metadata.pop("recommended", None)
    if recommended:
        metadata["recommended"] = recommended
    metadata_path.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    return target


# -- the command line: ``python -m lab.default_model`` -----------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The recipe's options; each left out keeps ``RecipeConfig``'s default."""
    from unilm_nav.finetune.cli import parse_layers, parse_stage_weight
    from unilm_nav.finetune.pose_labels import POSE_LABELS

    from lab.pointer_loss import POINTER_TARGETS
    from lab.vision_pretrain import CODED_OBJECTIVES

    build = argparse.ArgumentParser(
        prog="python -m lab.default_model",
        description="rebuild the embedded default model (its recipe, seeded)",
    )
    build.add_argument(
        "--work", default="runs/default-model", help="folder for data, runs and models (resumes)"
    )
    build.add_argument("--base-steps", type=int, default=None, help="default: RecipeConfig's")
    build.add_argument("--tune-steps", type=int, default=None, help="default: RecipeConfig's")
    build.add_argument("--workers", type=int, default=2, help="data generation worker processes")
    build.add_argument("--seed", type=int, default=0)
    build.add_argument(
        "--no-arm-check",
        action="store_true",
        help="labels without the arm-scene collision check (how the model shipped before 2026-12-18 was made)",
    )
    build.add_argument(
        "--vision-objective",
        choices=CODED_OBJECTIVES,
        default=None,
        help="the vision pretraining's code (default: RecipeConfig's)",
    )
    build.add_argument(
        "--base-stage-weight",
        action="append",
        default=None,
        metavar="STAGE=W",
        type=parse_stage_weight,
        help="repeat factor of a stage in the base's synthetic data (repeatable; replaces RecipeConfig's)",
    )
    build.add_argument(
        "--tune-stage-weight",
        action="append",
        default=None,
        metavar="STAGE=W",
        type=parse_stage_weight,
        help="repeat factor of a stage in the last-mile step's data (repeatable; replaces RecipeConfig's)",
    )
    build.add_argument("--vision-pretrain-steps", type=int, default=None, help="default: RecipeConfig's")
    build.add_argument(
        "--tune-pointer-target",
        choices=POINTER_TARGETS,
        default=None,
        help="the last-mile step's pointer target on affordance answers (default: RecipeConfig's, region)",
    )
    build.add_argument(
        "--tune-preset",
        choices=TUNE_PRESETS,
        default=None,
        help="the last-mile step: a LoRA adapter, merged, or the language model in full "
        "(default: RecipeConfig's, scratch-tiny)",
    )
    build.add_argument(
        "--tune-base-pose-label",
        choices=POSE_LABELS,
        default=None,
        help="which feasible pose the last-mile step's base-pose records teach: data_gen's label "
        "or the one on its ring nearest the robot (default: RecipeConfig's, nearest)",
    )
    build.add_argument(
        "--readout-steps",
        type=int,
        default=None,
        help="steps on one-square records before the base (default: RecipeConfig's; 0: none)",
    )
    build.add_argument(
        "--vision-palette-scale",
        type=float,
        default=None,
        help="the palette block's scale in the vision code (default: RecipeConfig's, 1)",
    )
    build.add_argument(
        "--synthetic-scene-nouns",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="call each synthetic target by a random scene noun, so only its colour word names it "
        "(default: RecipeConfig's, on)",
    )
    build.add_argument(
        "--synthetic-pose-rule",
        choices=("front", "arm"),
        default=None,
        help="where the synthetic base-pose answers stand: 75 %% of max reach from the base centre, "
        "or the robot's arm geometry as the last-mile labels (default: RecipeConfig's, front)",
    )
    build.add_argument(
        "--vision-on-synthetic",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="pretrain the vision tower on the synthetic images too, not only the MuJoCo ones "
        "(default: RecipeConfig's, on)",
    )
    build.add_argument(
        "--drill-steps",
        type=int,
        default=None,
        help="steps of the pose drill after the last-mile step (0: none; default: RecipeConfig's)",
    )
    build.add_argument(
        "--drill-layers",
        type=parse_layers,
        default=None,
        metavar="I[,J...]",
        help="the only text layers the drill trains (-1: the last; default: RecipeConfig's)",
    )
    build.add_argument(
        "--drill-mix-weight",
        action="append",
        default=None,
        metavar="STAGE=W",
        type=parse_stage_weight,
        help="mix the last-mile records into the drill's with this repeat factor per stage "
        "(repeatable; replaces RecipeConfig's)",
    )
    build.add_argument(
        "--format-steps",
        type=int,
        default=None,
        help="steps of the format step after the drill (600 measured; default: RecipeConfig's, 0: none)",
    )
    build.add_argument(
        "--install", action="store_true", help="copy the models into the package (checkpoints/)"
    )
    return build


def recipe_config_from_args(args: argparse.Namespace):
    """``build-default``'s options → ``RecipeConfig`` (options left out keep the config's defaults)."""
    steps = {
        name: value
        for name, value in (
            ("base_steps", args.base_steps),
            ("tune_steps", args.tune_steps),
            ("vision_objective", args.vision_objective),
            ("vision_pretrain_steps", args.vision_pretrain_steps),
            ("readout_steps", args.readout_steps),
            ("drill_steps", args.drill_steps),
            ("format_steps", args.format_steps),
            ("tune_pointer_target", args.tune_pointer_target),
            ("tune_preset", args.tune_preset),
            ("tune_base_pose_label", args.tune_base_pose_label),
            ("synthetic_pose_rule", args.synthetic_pose_rule),
            ("vision_palette_scale", args.vision_palette_scale),
        )
        if value is not None
    }
    for name in ("synthetic_scene_nouns", "vision_on_synthetic"):
        if getattr(args, name) is not None:
            steps[name] = getattr(args, name)
    if args.base_stage_weight:
        steps["base_stage_weights"] = tuple(args.base_stage_weight)
    if args.tune_stage_weight:
        steps["tune_stage_weights"] = tuple(args.tune_stage_weight)
    if args.drill_mix_weight:
        steps["drill_mix_weights"] = tuple(args.drill_mix_weight)
    if args.drill_layers is not None:
        steps["drill_layers"] = args.drill_layers
    return RecipeConfig(
        work=args.work,
        workers=args.workers,
        seed=args.seed,
        arm_check=not args.no_arm_check,
        install=args.install,
        **steps,
    )


def main(argv: list[str] | None = None) -> int:
    report = run(recipe_config_from_args(build_parser().parse_args(argv)))
    print(json.dumps(report["timings_s"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
