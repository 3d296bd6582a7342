"""One scene's work, as run in a worker process: build the scene, and per task plan the approach,
render, label and encode the records. A label that cannot be satisfied rejects that episode (its
reason counted); nothing of it is returned.

Each episode's randomness is ``np.random.default_rng([seed, index, TASK_CODES[task]])``, independent
of the other tasks and of which worker runs it; the scene's own is ``(seed, index)``
(``scenes.build_scene``). Each worker process builds one renderer per scene (a GL context cannot
move between processes); ``worker_init`` limits the CPU rasteriser's threads so W workers share the
cores instead of oversubscribing them.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field

import numpy as np

from .config import TASK_CODES, DatasetConfig
from .labels.errors import LabelError


@dataclass(frozen=True)
class SceneResult:
    """``rows``: record rows (``SupervisionRecord.to_row()``) in (task, stage) order; ``rejected``:
    ``(task, reason)`` per rejected episode; ``seconds``: wall time per phase (build, plan, render,
    label, encode), ``total`` wall and ``cpu`` process time."""

    index: int
    rows: tuple[dict, ...]
    episodes: int
    rejected: tuple[tuple[str, str], ...]
    seconds: dict[str, float] = field(default_factory=dict)


_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def worker_environment(workers: int):
    """While a pool of ``workers`` processes is started: give each child ``cores // workers`` BLAS /
    OpenMP threads (spawned children inherit the environment; numpy reads it on import, before any
    initializer runs), unless the user set them. Idle BLAS threads spin, and W processes x all cores
    of spinning threads halve throughput on a small machine."""
    share = str(max(1, (os.cpu_count() or 1) // max(1, workers)))
    saved = {name: os.environ.get(name) for name in _THREAD_VARIABLES}
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, share)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def worker_init(workers: int, rasteriser_threads: int | None = None) -> None:
    """Process initializer: share the cores among ``workers`` (Mesa llvmpipe reads ``LP_NUM_THREADS``
    when the first GL context is made: ``rasteriser_threads``, else cores // workers, unless the user
    set it), then set up offscreen rendering."""
    if rasteriser_threads is not None:
        os.environ["LP_NUM_THREADS"] = str(rasteriser_threads)
    elif "LP_NUM_THREADS" not in os.environ:
        os.environ["LP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // max(1, workers)))
    from unilm_nav.engine.offscreen import prepare_offscreen_rendering

    prepare_offscreen_rendering()


def episode_rng(seed: int, index: int, task: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(index), TASK_CODES[task]])


def labelled_episodes(
    cfg: DatasetConfig, index: int, *, render_only: bool = False, seconds: dict | None = None
):
    """Yield ``(task, LabelledEpisode | RenderedEpisode | LabelError)`` for each task of scene
    ``index``; with ``render_only`` labelling is skipped (the benchmark's baseline)."""
    from unilm_nav.engine.robots import get_robot

    from .approach import plan_approach
    from .episodes import camera_intrinsics, make_renderer, render_episode
    from .labelling import label_episode
    from .scenes import build_scene

    seconds = {} if seconds is None else seconds
    robot = get_robot(cfg.robot)
    tic = time.perf_counter()
    scene = build_scene(cfg.family_of(index), cfg.seed, index)
    intrinsics = camera_intrinsics(robot, cfg.render.image_scale)
    renderer = None
    seconds["build"] = seconds.get("build", 0.0) + time.perf_counter() - tic
    try:
        for task in cfg.tasks:
            rng = episode_rng(cfg.seed, index, task)
            try:
                tic = time.perf_counter()
                approach, grid, clearance = plan_approach(scene.info, task, robot, rng, cfg.approach)
                seconds["plan"] = seconds.get("plan", 0.0) + time.perf_counter() - tic
                tic = time.perf_counter()
                if renderer is None:
                    renderer = make_renderer(scene.model, intrinsics, cfg.render)
                rendered = render_episode(
                    scene, robot, approach, grid, clearance, renderer, intrinsics, robot_ref=cfg.robot
                )
                seconds["render"] = seconds.get("render", 0.0) + time.perf_counter() - tic
                if render_only:
                    yield task, rendered
                    continue
                tic = time.perf_counter()
                labelled = label_episode(rendered, robot, cfg.grammar, rng, cfg.labels, scene=scene)
                seconds["label"] = seconds.get("label", 0.0) + time.perf_counter() - tic
                yield task, labelled
            except LabelError as error:
                yield task, error
    finally:
        if renderer is not None:
            renderer.close()


def run_scene(cfg: DatasetConfig, index: int) -> SceneResult:
    """All records of scene ``index`` (module docstring)."""
    from .supervision import episode_records

    seconds: dict[str, float] = {}
    start, cpu = time.perf_counter(), time.process_time()
    rows, rejected, episodes = [], [], 0
    for task, outcome in labelled_episodes(cfg, index, seconds=seconds):
        if isinstance(outcome, LabelError):
            rejected.append((task, outcome.reason))
            continue
        tic = time.perf_counter()
        rows += [record.to_row() for record in episode_records(outcome)]
        seconds["encode"] = seconds.get("encode", 0.0) + time.perf_counter() - tic
        episodes += 1
    seconds["total"] = time.perf_counter() - start
    seconds["cpu"] = time.process_time() - cpu  # all threads of this process (the rasteriser's too)
    return SceneResult(index, tuple(rows), episodes, tuple(rejected), seconds)


def run_scene_job(job: tuple[DatasetConfig, int]) -> SceneResult:
    """``Pool.imap`` entry point (a module-level function, so the spawn context can pickle it)."""
    return run_scene(*job)
