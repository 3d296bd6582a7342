"""The recipe of the embedded default model, ``unilm-nav-tiny``, as one seeded command.

No weights can be downloaded on our machines, so the default backend is trained here with our own
kit, end to end, from random weights. The two models mirror the user's comparison, a zero-shot
model against the same model LoRA-tuned on last-mile supervision:

1. ``data_gen``: last-mile supervision (all three stages) for both robots, from two disjoint scene
   seeds (``RecipeConfig.base_scenes`` for seed 0, ``tune_scenes`` for seed 1), rendered at half
   size (the model's budget is smaller still);
2. generic pointing data, nothing from MuJoCo: ``finetune.synthetic`` records ("pick up the red
   cube": coloured squares with 1-3 distractors on plain floors, all three stages, portrait and
   landscape; ``SYNTHETIC_SETS``);
3. a Qwen3-VL-architecture checkpoint with random weights (``DEFAULT_TINY_CONFIG``, ``make-tiny``,
   its vision position table a 2-D sine-cosine table);
4. ``finetune.vision_pretrain --objective code`` on the seed-0 images: the vision tower and merger
   learn to write each image token's grid cell and sub-cell colours into the token, at a fixed
   scale (no labels: only the images); ``RecipeConfig.vision_objective = "palette"``
   (``build-default --vision-objective palette``) writes the share of each named palette colour
   instead of the synthetic colour class (``docs/finetune.md``, "The palette code": the options
   ``--synthetic-scene-nouns``, ``--base-stage-weight`` and ``--tune-stage-weight`` there give
   the best-probed candidate, which did not beat this model on the benchmark);
   ``--vision-objective digits --vision-palette-scale 1 --vision-on-synthetic`` (position in
   tenths of the image side, a quieter palette, the squares among the pretraining images) is the
   palette code a language model learned to read on squares ("Where the readout is learned");
5. with ``RecipeConfig.readout_steps`` (``build-default --readout-steps 600``; 0, skipped, for the
   shipped model): ``unilm-nav tune --preset scratch-tiny --freeze-vision`` on one-square
   affordance records (``READOUT_SETS``: one square, no distractor, the probe experiment's set)
   before the base: the language model first learns to read a square's position out of the frozen
   code, with nothing else to find; the base's mixed steps then start from that readout
   (``docs/finetune.md``, "A one-square phase first");
6. ``unilm-nav tune --preset scratch-tiny --freeze-vision`` on the synthetic data (the language
   model in full, with pointer supervision): the **base** model, ``unilm-nav-tiny-base``, which has
   never seen a last-mile label or a MuJoCo object: the "zero-shot" side;
7. ``unilm-nav tune --preset lora-default --freeze-vision`` on the seed-0 and seed-1 last-mile
   data: a LoRA adapter on that base's language model, then ``tune merge``: the **tuned** default
   model, ``unilm-nav-tiny`` (``--tune-pointer-target region`` supervises the pointer on the
   label's whole region box instead of the pixel's token; ``finetune.pointer``;
   ``--tune-preset scratch-tiny`` tunes the language model in full instead of an adapter).

Why step 4 and the freezing: trained jointly from random weights, the vision tower never kept a
token's position strongly enough for the language model to read it out as coordinate digits
(``finetune.probe``: the first x digit stayed at chance on synthetic images). With the code
written in and then frozen, 600 synthetic steps reached 0.94 on the first x digit and 19 % of
points within 10 px (``docs/finetune.md``). Why a synthetic base: trained on the MuJoCo data
directly, the language model did not learn to find the named object among the furniture in 900
steps (validation loss equal with shuffled images); on squares it learns to point first.

``unilm-nav checkpoints build-default --work DIR [--install]`` runs it (every step resumes or is
skipped when its output exists) and, with ``--install``, copies both models into this package
(``checkpoints/unilm-nav-tiny*/``) with the run's figures in their model cards.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from .registry import EMBEDDED_ROOT
from .tiny import TinyConfig

# Text 4 x 128 (head size 32), vision 4 x 128, patch 16 / merge 2; about 3 M parameters.
DEFAULT_TINY_CONFIG = TinyConfig(
    text_hidden=128, text_layers=4, text_heads=4, text_kv_heads=2, text_intermediate=512,
    vision_hidden=128, vision_layers=4, vision_heads=4, vision_intermediate=512,
    init_range=0.02, max_pixels=224 * 320, vision_pos_init="sincos",
)
BASE_NAME, DEFAULT_NAME = "unilm-nav-tiny-base", "unilm-nav-tiny"
TUNE_PRESETS = ("lora-default", "scratch-tiny")  # the last-mile step: LoRA, or the language model in full

# The base's generic pointing data: (folder, (width, height), seed, train records, val records),
# squares of 4-10 % of the shorter side with 1-3 distractors, all three stages.
SYNTHETIC_SETS = (("portrait", (224, 320), 1, 1000, 32), ("landscape", (320, 224), 2, 1000, 32),
                  ("portrait2", (224, 320), 3, 1000, 0), ("landscape2", (320, 224), 4, 1000, 0))
# The one-square phase's data, in the same layout: one square of 1/10 of the shorter side, no
# distractor, affordance records only (``SyntheticConfig``'s defaults; the set of the probe
# experiment, ``runs/rep/syn`` in docs/finetune.md, on which the readout was first learned).
READOUT_SETS = (("landscape", (320, 224), 0, 3000, 64),)


@dataclass(frozen=True)
class RecipeConfig:
    """Scenes per robot of the two last-mile datasets (seed 0, seed 1), steps of each run (the base
    on synthetic data, the adapter on both last-mile datasets), and the seed of the random
    initialisation and of both runs."""

    work: str = "runs/default-model"
    base_scenes: int = 400
    tune_scenes: tuple[tuple[str, int], ...] = (("stretch", 800), ("b2z1", 600))
    base_steps: int = 600
    tune_steps: int = 300
    # steps of the one-square phase between vision pretraining and the base (0: none, the shipped
    # model); on its sets (READOUT_SETS' layout)
    readout_steps: int = 0
    readout_sets: tuple[tuple[str, tuple[int, int], int, int, int], ...] = READOUT_SETS
    vision_pretrain_steps: int = 200
    # "code": the code's colour block is the synthetic colour class, empty on MuJoCo images (the
    # shipped model); "palette": the share of each named scene colour, read from the pixels, so a
    # colour word finds the same dimension on squares and in MuJoCo scenes (finetune.vision_pretrain;
    # docs/finetune.md, "The palette code"); "digits": the palette code with the position in
    # tenths of the image side, the answer's first digit, the same for portrait and landscape grids
    vision_objective: str = "code"
    # repeat factors per stage of the synthetic base's data and of the LoRA step's last-mile data
    # (--base-stage-weight / --tune-stage-weight affordance=3; none for the shipped model)
    base_stage_weights: tuple[tuple[str, float], ...] = ()
    tune_stage_weights: tuple[tuple[str, float], ...] = ()
    # the LoRA step's pointer target on affordance answers (finetune.pointer.POINTER_TARGETS):
    # "pixel" (the shipped model) or "region", every token of the label's region box
    tune_pointer_target: str = "pixel"
    # the last-mile step's preset: "lora-default" (the shipped model: an adapter, then merged) or
    # "scratch-tiny" (the language model in full, vision still frozen; no merge); a full step
    # reached a 9.9 % affordance hit rate with one seed and 0.4 % with another (docs/finetune.md)
    tune_preset: str = "lora-default"
    # which feasible pose the last-mile step's base-pose records teach (finetune.pose_labels):
    # "labelled" (the shipped model: data_gen's most-clearance pose) or "nearest", the pose on the
    # label's ring nearest the robot (pose feasibility 3.9 -> 7.3 % in one run; docs/finetune.md)
    tune_base_pose_label: str = "labelled"
    synthetic_sets: tuple[tuple[str, tuple[int, int], int, int, int], ...] = SYNTHETIC_SETS
    # call each synthetic target by a random scene noun, so only its colour word names it
    # (finetune.synthetic.SyntheticConfig.nouns); off (the shipped model): "the red cube", each
    # colour its own noun
    synthetic_scene_nouns: bool = False
    # where the synthetic base-pose answers stand (finetune.synthetic.POSE_RULES): "front" (the
    # shipped model: 75 % of max reach from the base centre, facing with the front) or "arm" (the
    # robot's arm geometry, the function of the prompt's numbers the last-mile labels use)
    synthetic_pose_rule: str = "front"
    # pretrain the vision tower on the synthetic images as well as the seed-0 MuJoCo images (the
    # same number from each), so its code is pretrained on the images the base learns to read it
    # on (a code tower pretrained on MuJoCo alone was wrong on squares; docs/finetune.md, "Where
    # the readout is learned"); off (the shipped model): MuJoCo images only
    vision_on_synthetic: bool = False
    # the palette block's scale in the vision code (None: the code's own, 4): at 4 a language
    # model trained on the squares did not learn to read the position in 600 steps, at 1 it did
    # (docs/finetune.md, "Where the readout is learned")
    vision_palette_scale: float | None = None
    # arm-scene collision in the base-pose labels (data_gen LabelConfig.arm_clearance); the shipped
    # model's data predates that check and was made with it off (--no-arm-check)
    arm_check: bool = True
    workers: int = 2
    seed: int = 0
    image_scale: float = 0.5
    install: bool = False


def _generate(out: Path, robot: str, scenes: int, seed: int, cfg: RecipeConfig) -> None:
    from unilm_nav.data_gen.config import DatasetConfig, GenConfig
    from unilm_nav.data_gen.episodes import RenderConfig
    from unilm_nav.data_gen.gen import run
    from unilm_nav.data_gen.labelling import LabelConfig

    labels = LabelConfig() if cfg.arm_check else LabelConfig(arm_clearance=None)
    dataset = DatasetConfig(scenes=scenes, seed=seed, robot=robot, render=RenderConfig(image_scale=cfg.image_scale),
                            labels=labels)
    run(GenConfig(dataset=dataset, out=str(out), workers=cfg.workers, progress=False))


def _tune(preset: str, model: str, data: Path, out: Path, steps: int, seed: int, stage_weights=(),
          pointer_target: str = "pixel", base_pose_label: str = "labelled") -> Path:
    """A tuning run with the vision tower and merger frozen (the module docstring says why)."""
    from unilm_nav.finetune.presets import resolve_config
    from unilm_nav.finetune.train import run

    overrides = {"model": model, "data_dir": str(data), "out": str(out), "loop.max_steps": steps,
                 "loop.seed": seed, "loop.progress": False, "adapter.tune_vision": False, "adapter.tune_merger": False,
                 "data.stage_weights": tuple(stage_weights) or None, "pointer.target": pointer_target,
                 "data.base_pose_label": base_pose_label}
    lora = resolve_config(preset, overrides).adapter.method == "lora"
    export = out / ("adapter" if lora else "model")
    if (export / ("adapter_config.json" if lora else "config.json")).exists():
        return export  # finished: skipped, as every step whose output exists
    result = run(resolve_config(preset, {**overrides, "resume": (out / "checkpoints").is_dir() or None}))
    return Path(result.export_dir)


def _synthetic(out: Path, sets, scene_nouns: bool = False, pose_rule: str = "front") -> Path:
    """The base's pointing data: small squares among 1-3 distractors, all three stages."""
    from unilm_nav.finetune.synthetic import scene_nouns as nouns

    return _write_sets(out, sets, stages=("affordance", "view_selection", "base_pose"), distractors=(1, 3),
                       size_range=(0.04, 0.1), nouns=nouns() if scene_nouns else (), pose_rule=pose_rule)


def _write_sets(out: Path, sets, **options) -> Path:
    """Each ``(name, size, seed, train, val)`` set as ``out/name``; sets already there are kept."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    for name, size, seed, train, val in sets:
        if (out / name).is_dir():
            continue
        partial = out / f"{name}.partial"  # written beside, renamed into place: a crash leaves no half set
        shutil.rmtree(partial, ignore_errors=True)
        write_synthetic_records(partial, SyntheticConfig(train=train, val=val, image_size=size, seed=seed, **options))
        partial.rename(out / name)
    return out


def _vision_pretrain(model: Path, data: Path, synthetic: Path, out: Path, cfg: RecipeConfig) -> Path:
    from unilm_nav.finetune.vision_pretrain import VisionPretrainConfig, run

    if not (out / "config.json").exists():
        run(VisionPretrainConfig(model=str(model), data=str(data), out=str(out), steps=cfg.vision_pretrain_steps,
                                 seed=cfg.seed, objective=cfg.vision_objective,
                                 more_data=(str(synthetic),) if cfg.vision_on_synthetic else (),
                                 palette_scale=cfg.vision_palette_scale))
    return out


def run(cfg: RecipeConfig) -> dict:
    """Every step of the module docstring; returns the timings and where each model went."""
    from unilm_nav.finetune.export import MergeConfig, run_merge

    from .tiny import make_tiny_checkpoint

    from unilm_nav.finetune.pose_labels import POSE_LABELS
    from unilm_nav.finetune.synthetic import POSE_RULES

    if cfg.tune_preset not in TUNE_PRESETS:  # refused before hours of earlier steps, not after them
        raise ValueError(f"RecipeConfig.tune_preset must be one of {TUNE_PRESETS}, got {cfg.tune_preset!r}")
    if cfg.tune_base_pose_label not in POSE_LABELS:
        raise ValueError(f"RecipeConfig.tune_base_pose_label must be one of {POSE_LABELS}, got {cfg.tune_base_pose_label!r}")
    if cfg.synthetic_pose_rule not in POSE_RULES:
        raise ValueError(f"RecipeConfig.synthetic_pose_rule must be one of {POSE_RULES}, got {cfg.synthetic_pose_rule!r}")
    work = Path(cfg.work)
    timings: dict[str, float] = {}

    def timed(name, step):
        started = time.perf_counter()
        value = step()
        timings[name] = round(time.perf_counter() - started, 1)
        return value

    for robot, scenes in (("stretch", cfg.base_scenes), ("b2z1", cfg.base_scenes)):
        timed(f"data_base_{robot}", lambda r=robot, n=scenes: _generate(work / "data" / "s0" / r, r, n, 0, cfg))
    for robot, scenes in cfg.tune_scenes:
        timed(f"data_tune_{robot}", lambda r=robot, n=scenes: _generate(work / "data" / "s1" / r, r, n, 1, cfg))
    synthetic = timed("data_synthetic", lambda: _synthetic(work / "synthetic", cfg.synthetic_sets,
                                                            cfg.synthetic_scene_nouns, cfg.synthetic_pose_rule))
    init = work / "init"
    if not (init / "config.json").exists():
        make_tiny_checkpoint(init, TinyConfig(**{**asdict(DEFAULT_TINY_CONFIG), "seed": cfg.seed}))
    pretrained = timed("vision_pretrain", lambda: _vision_pretrain(init, work / "data" / "s0", synthetic,
                                                                             work / "vision", cfg))
    if cfg.readout_steps:
        squares = timed("data_readout", lambda: _write_sets(work / "readout-squares", cfg.readout_sets))
        pretrained = timed("train_readout", lambda: _tune("scratch-tiny", str(pretrained), squares, work / "readout",
                                                          cfg.readout_steps, cfg.seed))
    base = timed("train_base", lambda: _tune("scratch-tiny", str(pretrained), synthetic, work / "base",
                                             cfg.base_steps, cfg.seed, cfg.base_stage_weights))
    adapter = timed("train_adapter", lambda: _tune(cfg.tune_preset, str(base), work / "data", work / "tuned",
                                                   cfg.tune_steps, cfg.seed, cfg.tune_stage_weights,
                                                   cfg.tune_pointer_target, cfg.tune_base_pose_label))
    merged = work / "merged"
    if adapter.name == "model":  # a full step: its export is the tuned model already
        merged = adapter
    elif not (merged / "config.json").exists():
        run_merge(MergeConfig(adapter=str(adapter), out=str(merged)))
    report = {"recipe": asdict(cfg), "timings_s": timings, "base": str(base), "adapter": str(adapter),
              "merged": str(merged)}
    (work / "recipe.json").write_text(json.dumps(report, indent=2) + "\n")
    if cfg.install:
        install(base, EMBEDDED_ROOT / BASE_NAME, BASE_NAME)
        install(merged, EMBEDDED_ROOT / DEFAULT_NAME, DEFAULT_NAME)
    return report


INSTALLED_FILES = ("config.json", "generation_config.json", "model.safetensors", "tokenizer.json",
                   "tokenizer_config.json", "processor_config.json", "chat_template.jinja", "unilm_nav.json",
                   "tune_config.json", "data_manifest.json")


def install(model_dir: Path, target: Path, registry_name: str) -> Path:
    """Copy a trained checkpoint into the package (only the files serving needs), naming its registry
    entry in ``unilm_nav.json``; the model card (``README.md``) in ``target`` is kept."""
    target.mkdir(parents=True, exist_ok=True)
    for name in INSTALLED_FILES:
        if (model_dir / name).exists():
            shutil.copy2(model_dir / name, target / name)
    metadata_path = target / "unilm_nav.json"
    metadata = json.loads(metadata_path.read_text()) if metadata_path.exists() else {}
    metadata["registry_name"] = registry_name
    metadata["recipe"] = "unilm-nav checkpoints build-default (checkpoints/default_model.py)"
    metadata.pop("tuned_from", None)  # absolute paths of the build machine; the card says what it came from
    metadata_path.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    return target
