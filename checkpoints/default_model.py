"""The recipe of the embedded default model, ``unilm-nav-tiny``, as one seeded command.

No weights can be downloaded on our machines, so the default backend is trained here with our own
kit, end to end, from random weights:

1. ``data_gen``: last-mile supervision (all three stages) for both robots, from two disjoint scene
   seeds: seed 0 for the base, seed 1 for the adapter (``RecipeConfig.base_scenes`` /
   ``tune_scenes``), rendered at half size (the model's budget is smaller still);
2. a Qwen3-VL-architecture checkpoint with random weights (``DEFAULT_TINY_CONFIG``, ``make-tiny``);
3. ``unilm-nav tune --preset scratch-tiny`` (full tuning of every weight, with pointer supervision)
   on the seed-0 data: the **base** model, ``unilm-nav-tiny-base``;
4. ``unilm-nav tune --preset lora-default`` on the seed-1 data: a LoRA adapter on that base, then
   ``tune merge``: the **default** model, ``unilm-nav-tiny``.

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
    init_range=0.02, max_pixels=224 * 320,
)
BASE_NAME, DEFAULT_NAME = "unilm-nav-tiny-base", "unilm-nav-tiny"


@dataclass(frozen=True)
class RecipeConfig:
    """Scenes per robot for the base (seed 0) and the adapter (seed 1), steps of each tuning run,
    and the seed of the random initialisation and of both runs."""

    work: str = "runs/default-model"
    base_scenes: int = 400
    tune_scenes: tuple[tuple[str, int], ...] = (("stretch", 800), ("b2z1", 600))
    base_steps: int = 900
    tune_steps: int = 300
    workers: int = 2
    seed: int = 0
    image_scale: float = 0.5
    install: bool = False


def _generate(out: Path, robot: str, scenes: int, seed: int, cfg: RecipeConfig) -> None:
    from unilm_nav.data_gen.config import DatasetConfig, GenConfig
    from unilm_nav.data_gen.episodes import RenderConfig
    from unilm_nav.data_gen.gen import run

    dataset = DatasetConfig(scenes=scenes, seed=seed, robot=robot, render=RenderConfig(image_scale=cfg.image_scale))
    run(GenConfig(dataset=dataset, out=str(out), workers=cfg.workers, progress=False))


def _tune(preset: str, model: str, data: Path, out: Path, steps: int, seed: int) -> Path:
    from unilm_nav.finetune.presets import resolve_config
    from unilm_nav.finetune.train import run

    resume = (out / "checkpoints").is_dir()
    result = run(resolve_config(preset, {"model": model, "data_dir": str(data), "out": str(out),
                                         "loop.max_steps": steps, "loop.seed": seed, "loop.progress": False,
                                         "resume": resume or None}))
    return Path(result.export_dir)


def run(cfg: RecipeConfig) -> dict:
    """Every step of the module docstring; returns the timings and where each model went."""
    from unilm_nav.finetune.export import MergeConfig, run_merge

    from .tiny import make_tiny_checkpoint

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
    init = work / "init"
    if not (init / "config.json").exists():
        make_tiny_checkpoint(init, TinyConfig(**{**asdict(DEFAULT_TINY_CONFIG), "seed": cfg.seed}))
    base = timed("train_base", lambda: _tune("scratch-tiny", str(init), work / "data" / "s0", work / "base",
                                             cfg.base_steps, cfg.seed))
    adapter = timed("train_adapter", lambda: _tune("lora-default", str(base), work / "data" / "s1", work / "tuned",
                                                   cfg.tune_steps, cfg.seed))
    merged = work / "merged"
    if not (merged / "config.json").exists():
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
