"""Pipeline benchmark: per-episode wall time by stage vs the time spent inside model ``generate`` calls.

The pipeline's own work (ID overlays, the red dot, resizing, prompt rendering, parsing, lifting,
geometry) should be small next to the model; the figure is total wall time / model time.

    python -m unilm_nav.engine.pipeline_bench --episodes 6
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile
import time
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class PipelineBenchConfig:
    model: str = ""
    episodes: int = 6
    preset: str = "default"
    robot: str = "stretch"
    out: str | None = None


def run(cfg: PipelineBenchConfig) -> dict:
    from .backends import BackendConfig, create_backend
    from .pipeline import Pipeline
    from .pipeline_config import get_preset
    from .synthetic_episode import make_episode

    with tempfile.TemporaryDirectory() as tmp:
        model = cfg.model
        if not model:
            from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

            model = str(make_tiny_checkpoint(f"{tmp}/tiny", TinyConfig(arch="qwen3_vl")))
        backend = create_backend("transformers", BackendConfig(model=model))
        pipeline = Pipeline(backend, get_preset(cfg.preset))
        pipeline.run(make_episode(cfg.robot, episode_id="warm-up"))
        stage_wall = collections.defaultdict(float)
        stage_model = collections.defaultdict(float)
        total_wall = total_model = 0.0
        for index in range(cfg.episodes):
            episode = make_episode(
                cfg.robot, "pick" if index % 2 == 0 else "place", episode_id=f"bench-{index}"
            )
            before = backend.model_time_s
            start = time.perf_counter()
            result = pipeline.run(episode)
            total_wall += time.perf_counter() - start
            total_model += backend.model_time_s - before
            for stage in result.stages:
                stage_wall[stage.name] += stage.latency_s
                stage_model[stage.name] += stage.model_time_s
    report = {
        "config": asdict(cfg),
        "episodes": cfg.episodes,
        "wall_s_per_episode": total_wall / cfg.episodes,
        "model_s_per_episode": total_model / cfg.episodes,
        "wall_over_model": total_wall / total_model,
        "stages": {
            name: {"wall_s": stage_wall[name] / cfg.episodes, "model_s": stage_model[name] / cfg.episodes}
            for name in stage_wall
        },
    }
    print(
        f"per episode: wall {report['wall_s_per_episode']:.3f} s, model {report['model_s_per_episode']:.3f} s, "
        f"wall/model {report['wall_over_model']:.2f}x"
    )
    for name, figures in report["stages"].items():
        print(f"  {name:<15} wall {figures['wall_s']:.3f} s  model {figures['model_s']:.3f} s")
    if cfg.out:
        with open(cfg.out, "w") as handle:
            json.dump(report, handle, indent=2)
    return report


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = PipelineBenchConfig()
    parser.add_argument("--model", default=defaults.model, help="checkpoint (default: a fresh tiny Qwen3-VL)")
    parser.add_argument("--episodes", type=int, default=defaults.episodes)
    parser.add_argument("--preset", default=defaults.preset)
    parser.add_argument("--robot", default=defaults.robot)
    parser.add_argument("--out")
    args = parser.parse_args(argv)
    return run(
        PipelineBenchConfig(
            model=args.model, episodes=args.episodes, preset=args.preset, robot=args.robot, out=args.out
        )
    )


if __name__ == "__main__":
    main()
