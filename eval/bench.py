"""Benchmark throughput: episodes per second of a full run (regenerate, method, execute, score) for
several worker counts, and a check that every worker count gives the same metrics.

    python -m unilm_nav.eval.bench --baseline oracle --split smoke --workers 1,2 [--episodes N] [--batch B]

Each worker count runs into a fresh temporary folder (nothing is resumed), so the numbers include
every episode's regeneration; latency and timing fields are left out of the equality check.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class BenchConfig:
    eval: object  # runner.EvalConfig; ``out`` and ``workers`` are replaced per measurement
    workers: tuple[int, ...] = (1, 2)


def _comparable(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k != "latency_s"}


def run(cfg: BenchConfig) -> list[dict]:
    """One row per worker count: ``workers``, ``episodes``, ``seconds``, ``episodes_per_s``, ``same``."""
    from .runner import run as run_eval
    from .runner import specs_of

    rows, reference = [], None
    episodes = len(specs_of(cfg.eval))
    for workers in cfg.workers:
        with tempfile.TemporaryDirectory(prefix="unilm-nav-eval-bench-") as out:
            run_cfg = dataclasses.replace(cfg.eval, out=out, workers=workers, progress=False)
            tic = time.perf_counter()
            metrics = _comparable(run_eval(run_cfg))
            seconds = time.perf_counter() - tic
        reference = metrics if reference is None else reference
        rows.append(
            {
                "workers": workers,
                "episodes": episodes,
                "seconds": round(seconds, 2),
                "episodes_per_s": round(episodes / seconds, 3),
                "same_metrics": metrics == reference,
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    from unilm_nav.engine.offscreen import prepare_offscreen_rendering

    from .episodes import EpisodeSettings
    from .methods import MethodConfig
    from .runner import EvalConfig

    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.eval.bench", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--baseline", default="oracle")
    parser.add_argument("--model", default="")
    parser.add_argument("--backend", default="transformers")
    parser.add_argument("--answers")
    parser.add_argument("--preset", default="default")
    parser.add_argument("--split", default="smoke")
    parser.add_argument("--episodes", type=int)
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--image-scale", type=float, default=1.0)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)
    prepare_offscreen_rendering()
    baseline = None if (args.model or args.answers) else args.baseline
    method = MethodConfig(
        baseline=baseline, model=args.model, backend=args.backend, answers=args.answers, preset=args.preset
    )
    cfg = EvalConfig(
        method=method,
        out="-",
        split=args.split,
        episodes=args.episodes,
        batch=args.batch,
        settings=EpisodeSettings(image_scale=args.image_scale),
    )
    rows = run(BenchConfig(cfg, tuple(int(w) for w in args.workers.split(","))))
    print("| workers | episodes | seconds | episodes/s | same metrics |\n|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['workers']} | {r['episodes']} | {r['seconds']} | {r['episodes_per_s']} | {r['same_metrics']} |"
        )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
