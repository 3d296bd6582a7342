"""Data-generation benchmark: labelled records per second, the share of time spent rendering, and
1 vs 2 worker processes.

    python -m unilm_nav.data_gen.bench --scenes 12 --image-scale 1.0

Every measurement runs in freshly spawned worker processes (so each sets its CPU rasteriser's
thread count, Mesa's ``LP_NUM_THREADS``, before its first GL context) after one warm-up scene per
worker (imports, Pinocchio models, the first context), over the same scenes:

- ``render-only``: build, plan and render every episode; no labels, no records (the baseline);
- ``full x1``: everything ``unilm-nav gen`` does (labels, PNG encoding, the Parquet shard) with one
  worker whose rasteriser may use every core (the default for ``--workers 1``);
- ``full x1 (1 thread)``: the same with the rasteriser on one thread (what each of two workers gets);
- ``full x2``: two workers, one rasteriser thread each (the default for ``--workers 2`` on 2 cores).

Printed: episodes/s, records/s, process CPU seconds per episode (all threads; less skewed by other
jobs on a shared machine than wall time) and the cores the workers actually got (CPU s / wall s), ``full x1
/ render-only`` (goal >= 0.7), ``full x2 / full x1``
and ``full x2 / full x1 (1 thread)`` (goal >= 1.8 on two cores), and where the time of ``full x1``
goes (per-phase seconds summed over scenes, divided by the wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from unilm_nav.errors import UserError

from .config import DatasetConfig
from .episodes import RenderConfig


@dataclass(frozen=True)
class BenchConfig:
    scenes: int = 12
    seed: int = 1000  # not the tests' seeds
    robot: str = "stretch"
    image_scale: float = 1.0
    point_format: str = "qwen3-vl"
    json_out: str | None = None

    def __post_init__(self) -> None:
        self.dataset()  # refuses an unknown robot, a bad robot file or format before any worker starts

    def dataset(self, seed: int | None = None) -> DatasetConfig:
        return DatasetConfig(
            scenes=self.scenes,
            seed=self.seed if seed is None else seed,
            robot=self.robot,
            point_format=self.point_format,
            shard_size=self.scenes,
            render=RenderConfig(image_scale=self.image_scale),
        )


def render_only_scene(job: tuple[DatasetConfig, int]) -> dict:
    """Worker entry point of the baseline: one scene built, planned and rendered, nothing labelled."""
    from .scene_job import labelled_episodes

    seconds: dict[str, float] = {}
    start, cpu = time.perf_counter(), time.process_time()
    outcomes = list(labelled_episodes(*job, render_only=True, seconds=seconds))
    seconds["total"] = time.perf_counter() - start
    seconds["cpu"] = time.process_time() - cpu
    return {"episodes": len(outcomes), "seconds": seconds}


def _measure(cfg: BenchConfig, workers: int, threads: int, render_only: bool) -> dict:
    import multiprocessing

    import datasets  # noqa: F401 - imported once per process in a real run; not part of the timing

    from .scene_job import run_scene_job, worker_environment, worker_init
    from .shards import plan_shards, write_shard

    dataset = cfg.dataset()
    jobs = [(dataset, i) for i in range(cfg.scenes)]
    warm = [(cfg.dataset(seed=cfg.seed + 1), i) for i in range(workers)]
    work = render_only_scene if render_only else run_scene_job
    context = multiprocessing.get_context("spawn")
    with worker_environment(workers):
        pool = context.Pool(workers, initializer=worker_init, initargs=(workers, threads))
    with pool:
        pool.map(work, warm, chunksize=1)
        start = time.perf_counter()
        results = list(pool.imap(work, jobs, chunksize=1))
        seconds: dict[str, float] = {}
        if not render_only:
            with tempfile.TemporaryDirectory() as tmp:
                tic = time.perf_counter()
                write_shard(Path(tmp), plan_shards(cfg.scenes, cfg.scenes)[0], results, {"bench": True})
                seconds["write"] = time.perf_counter() - tic
        wall = time.perf_counter() - start
    for result in results:
        for phase, value in (result["seconds"] if render_only else result.seconds).items():
            seconds[phase] = seconds.get(phase, 0.0) + value
    if render_only:
        attempted, records = sum(r["episodes"] for r in results), 0
    else:
        attempted = sum(r.episodes + len(r.rejected) for r in results)
        records = sum(len(r.rows) for r in results)
    return {
        "cpu_s_per_episode": seconds.get("cpu", 0.0) / max(1, attempted),
        "cores_used": seconds.get("cpu", 0.0) / wall,
        "workers": workers,
        "rasteriser_threads": threads,
        "wall_s": wall,
        "episodes_attempted": attempted,
        "episodes_per_s": attempted / wall,
        "records": records,
        "records_per_s": records / wall,
        "seconds": seconds,
    }


def run(cfg: BenchConfig) -> dict:
    """Run the measurements (module docstring), print them, return the figures."""
    cpus = os.cpu_count() or 1
    load_before = os.getloadavg()[0]
    baseline = _measure(cfg, 1, cpus, render_only=True)
    one = _measure(cfg, 1, cpus, render_only=False)
    one_thread = _measure(cfg, 1, 1, render_only=False)
    two = _measure(cfg, 2, max(1, cpus // 2), render_only=False)
    share = {k: v / one["wall_s"] for k, v in one["seconds"].items() if k not in ("total", "cpu")}
    load = (load_before, os.getloadavg()[0])
    result = {
        "config": vars(cfg),
        "cpus": cpus,
        "render_only": baseline,
        "full_x1": one,
        "full_x1_1thread": one_thread,
        "full_x2": two,
        "full_vs_render_only": one["episodes_per_s"] / baseline["episodes_per_s"],
        "full_vs_render_only_cpu": baseline["cpu_s_per_episode"] / one["cpu_s_per_episode"],
        "speedup_x2_vs_x1": two["records_per_s"] / one["records_per_s"],
        "speedup_x2_vs_x1_1thread": two["records_per_s"] / one_thread["records_per_s"],
        "phase_share_full_x1": share,
        "load_average_1min": load,
    }
    print(
        f"{cfg.scenes} scenes, robot {cfg.robot}, image scale {cfg.image_scale}, {cpus} CPUs, "
        f"1-min load average {load[0]:.1f} before, {load[1]:.1f} after (other jobs skew every figure)"
    )
    rows = (("render-only", baseline), ("full x1", one), ("full x1 (1 thread)", one_thread), ("full x2", two))
    for name, m in rows:
        print(
            f"{name:<19} {m['episodes_per_s']:6.3f} episodes/s  {m['records_per_s']:6.3f} records/s  "
            f"{m['cpu_s_per_episode']:5.2f} CPU s/episode  {m['cores_used']:4.2f} cores used  wall {m['wall_s']:6.1f} s  "
            f"({m['workers']} worker(s), {m['rasteriser_threads']} rasteriser thread(s))"
        )
    print(f"full x1 / render-only        = {result['full_vs_render_only']:.2f}  (goal >= 0.7)")
    print(
        f"  by CPU time per episode    = {result['full_vs_render_only_cpu']:.2f}  (less sensitive to other jobs)"
    )
    print(f"full x2 / full x1            = {result['speedup_x2_vs_x1']:.2f}  (goal >= 1.8)")
    print(f"full x2 / full x1 (1 thread) = {result['speedup_x2_vs_x1_1thread']:.2f}")
    print("full x1 time: " + ", ".join(f"{k} {v:.0%}" for k, v in share.items()))
    if cfg.json_out:
        Path(cfg.json_out).write_text(json.dumps(result, indent=2))
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.data_gen.bench", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--scenes", type=int, default=BenchConfig.scenes)
    parser.add_argument("--seed", type=int, default=BenchConfig.seed)
    parser.add_argument(
        "--robot", default=BenchConfig.robot, help="a registered robot or a robot file's path (.toml)"
    )
    parser.add_argument("--image-scale", type=float, default=BenchConfig.image_scale)
    parser.add_argument("--format", default=BenchConfig.point_format)
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    a = parser.parse_args(argv)
    try:
        cfg = BenchConfig(
            scenes=a.scenes,
            seed=a.seed,
            robot=a.robot,
            image_scale=a.image_scale,
            point_format=a.format,
            json_out=a.json,
        )
    except UserError as error:  # a bad robot, robot file or format: one line, as the console script prints
        parser.exit(2, f"{parser.prog}: {error}\n")
    run(cfg)


if __name__ == "__main__":
    main()
