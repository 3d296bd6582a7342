"""What the public API costs over the pipeline itself: episodes/s both ways, in one run, on one backend.

The API path is what a user's program does per episode: ``make_episode`` from raw arrays (every
check, K as a matrix, depth converted), ``Navigator.run``, ``result.nav_goal().pose_stamped()``.
The pipeline path is ``Pipeline.run`` on an ``Episode`` already built. Both run on the same
``Navigator``'s pipeline and backend, alternating, so machine load hits both alike. The replay
backend (default) has no model: the figure is then the worst case, the API's cost against the
pipeline's own work alone; ``--backend transformers`` adds a model's time to both.

    python -m unilm_nav.engine.api_bench --episodes 20
    python -m unilm_nav.engine.api_bench --episodes 6 --backend transformers   # a fresh tiny Qwen3-VL
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

_ANSWERS = {
    "view_selection": '{"ID": 3}',
    "affordance": '[{"point_2d": [250, 750]}]',
    "base_pose": '{"x": 0.5, "y": 0.8, "arm_reach": 0.4, "arm_lift": 0.9}',
}


@dataclass(frozen=True)
class ApiBenchConfig:
    episodes: int = 20
    backend: str = "replay"  # "replay" (no model) | "transformers"
    model: str = ""  # transformers: a checkpoint (default: a fresh tiny Qwen3-VL)
    robot: str = "stretch"
    out: str | None = None


def _navigator(cfg: ApiBenchConfig, tmp: Path):
    from .api import Navigator

    if cfg.backend == "replay":
        lines = [json.dumps({"_meta": {"grammar": "qwen3-vl"}})]
        lines += [
            json.dumps({"stage": s, "text": t})
            for _ in range(2 * cfg.episodes + 2)
            for s, t in _ANSWERS.items()
        ]
        (tmp / "answers.jsonl").write_text("\n".join(lines) + "\n")
        return Navigator.load(backend="replay", answers=str(tmp / "answers.jsonl"))
    model = cfg.model
    if not model:
        from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

        model = str(make_tiny_checkpoint(tmp / "tiny", TinyConfig(arch="qwen3_vl")))
    return Navigator.load(model, backend=cfg.backend)


def run(cfg: ApiBenchConfig) -> dict:
    from .api_inputs import View, make_episode
    from .synthetic_episode import make_episode as synthetic_episode

    episode = synthetic_episode(cfg.robot, "pick")
    raw = [
        dict(
            rgb=o.rgb,
            depth=o.depth,
            intrinsics=o.intrinsics.matrix,
            T_world_cam=o.T_world_cam.tolist(),
            base_pose=list(o.base_pose),
            stamp=(100, 200_000_000 * k),
        )
        for k, o in enumerate(episode.observations)
    ]
    with tempfile.TemporaryDirectory() as tmp:
        navigator = _navigator(cfg, Path(tmp))
        navigator.run(episode)  # warm-up: imports, grammar compilation, first allocation
        pipeline_s = api_s = build_s = 0.0
        for index in range(cfg.episodes):
            start = time.perf_counter()
            direct = navigator.pipeline.run(episode)
            pipeline_s += time.perf_counter() - start
            start = time.perf_counter()
            built = make_episode(
                episode.task, cfg.robot, [View(**view) for view in raw], episode_id=f"api-{index}"
            )
            build_s += time.perf_counter() - start
            result = navigator.run(built)
            message = result.nav_goal().pose_stamped() if result.ok else None
            api_s += time.perf_counter() - start
            if (direct.world_pose, direct.ok) != (result.world_pose, message is not None):
                raise RuntimeError(
                    f"episode {index}: the API and the pipeline disagree: {result.world_pose} vs {direct.world_pose}"
                )
    n = cfg.episodes
    report = {
        "config": asdict(cfg),
        "image": f"{episode.observations[0].intrinsics.width}x{episode.observations[0].intrinsics.height}",
        "views": episode.num_views,
        "pipeline_episodes_per_s": n / pipeline_s,
        "api_episodes_per_s": n / api_s,
        "overhead_ms_per_episode": 1000 * (api_s - pipeline_s) / n,
        "make_episode_ms": 1000 * build_s / n,
        "overhead_fraction": api_s / pipeline_s - 1.0,
    }
    print(
        f"{cfg.backend}, {n} episodes of {report['views']} x {report['image']}: pipeline {report['pipeline_episodes_per_s']:.2f} "
        f"episodes/s, API {report['api_episodes_per_s']:.2f} episodes/s; overhead {report['overhead_ms_per_episode']:.1f} ms "
        f"per episode ({100 * report['overhead_fraction']:+.1f} %), of which make_episode {report['make_episode_ms']:.1f} ms"
    )
    if cfg.out:
        Path(cfg.out).write_text(json.dumps(report, indent=2) + "\n")
    return report


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = ApiBenchConfig()
    parser.add_argument("--episodes", type=int, default=defaults.episodes)
    parser.add_argument("--backend", default=defaults.backend, choices=["replay", "transformers"])
    parser.add_argument("--model", default=defaults.model)
    parser.add_argument("--robot", default=defaults.robot)
    parser.add_argument("--out")
    args = parser.parse_args(argv)
    return run(ApiBenchConfig(args.episodes, args.backend, args.model, args.robot, args.out))


if __name__ == "__main__":
    main()
