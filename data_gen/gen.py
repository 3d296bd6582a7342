"""``unilm-nav gen``: generate a labelled supervision dataset (or, with ``preview``, a contact sheet).

``run(cfg)`` writes the shards of this job (``GenConfig.shard``) that are not complete yet, with a
progress bar, then refreshes ``dataset.json``. Scenes are handed to ``workers`` processes (spawn
context: each makes its own GL context) in order, and a shard is written as soon as its last scene
comes back; with ``workers=1`` everything runs in this process. The bytes written depend only on
the ``DatasetConfig``: not on the worker count, the job split, or on being interrupted and resumed.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from .config import GenConfig, GenConfigError, check_same
from .shards import (
    CONFIG_FILE,
    DATASET_FILE,
    atomic_write_json,
    clear_partial,
    dataset_summary,
    is_complete,
    plan_shards,
    shards_of_job,
    write_shard,
)


@dataclass(frozen=True)
class GenReport:
    """What one job did: shards written and skipped (already complete), records and episodes written,
    rejected episodes by reason, wall seconds, summed per-phase seconds, and the dataset summary."""

    shards_written: int
    shards_skipped: int
    records: int
    episodes: int
    rejected: dict[str, int]
    wall_seconds: float
    seconds: dict[str, float] = field(default_factory=dict)
    summary: dict = field(default_factory=dict)


def provenance(cfg: GenConfig) -> dict:
    from unilm_nav.engine.prompts import PROMPT_VERSION

    from .dataset_robot import robot_reference
    from .supervision import GENERATOR_NAME, generator_version

    d = cfg.dataset
    return {
        "generator": GENERATOR_NAME,
        "generator_version": generator_version(),
        "prompt_version": PROMPT_VERSION,
        "seed": d.seed,
        "robot": robot_reference(d.robot),  # a robot file: its copy in the folder (dataset_robot)
        "answer_format": d.grammar,
        "scenes_total": d.scenes,
    }


def prepare_folder(cfg: GenConfig) -> Path:
    """Create ``cfg.out``, copy a robot file into its ``robot/`` and write (or check against) its
    ``config.json``; on a resumed folder the robot copy must match the file given now."""
    from unilm_nav.engine.robots import get_robot

    from .dataset_robot import copy_robot_into_dataset

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / CONFIG_FILE
    resumed = path.is_file()
    if resumed:
        check_same(_saved_dataset(path), cfg.dataset, str(path))
    copy_robot_into_dataset(cfg.dataset.robot, out)
    if not resumed:
        atomic_write_json(
            path,
            {
                "dataset": cfg.dataset.to_dict(),
                **provenance(cfg),
                "robot_config": json.loads(json.dumps(get_robot(cfg.dataset.robot).to_dict())),
            },
        )
    return out


def _saved_dataset(path: Path) -> dict:
    """The ``dataset`` object of a folder's ``config.json``, or a ``GenConfigError`` naming the file:
    a torn or foreign file there means the folder is not a dataset this command can resume."""
    fix = "; use another --out, or remove it to start the dataset afresh"
    try:
        saved = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as error:
        raise GenConfigError(f"{path}: not UTF-8 text (offset {error.start}){fix}") from None
    except (json.JSONDecodeError, RecursionError) as error:
        raise GenConfigError(f"{path}: not valid JSON ({error}){fix}") from None
    except OSError as error:
        raise GenConfigError(f"{path}: cannot be read ({error.strerror or error})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("dataset"), dict):
        raise GenConfigError(f'{path}: no "dataset" object, so not written by unilm-nav gen{fix}')
    return saved["dataset"]


def _results(cfg: GenConfig, jobs):
    """Scene results in job order, from worker processes or in-process."""
    from .scene_job import run_scene_job, worker_environment, worker_init

    if cfg.workers == 1:
        for job in jobs:
            yield run_scene_job(job)
        return
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    with worker_environment(cfg.workers):
        pool = context.Pool(cfg.workers, initializer=worker_init, initargs=(cfg.workers,))
    with pool:
        yield from pool.imap(run_scene_job, jobs, chunksize=1)


def run(cfg: GenConfig) -> GenReport:
    """Generate this job's pending shards (module docstring); ``preview`` writes ``preview.png`` only."""
    from tqdm import tqdm

    start = time.perf_counter()
    if cfg.preview:  # no config.json: a preview must not pin the folder to its settings
        from .preview import write_preview

        out = Path(cfg.out)
        write_preview(cfg.dataset, range(min(cfg.preview_scenes, cfg.dataset.scenes)), out / "preview.png")
        return GenReport(0, 0, 0, 0, {}, time.perf_counter() - start)
    out = prepare_folder(cfg)
    every = plan_shards(cfg.dataset.scenes, cfg.dataset.shard_size)
    mine = shards_of_job(every, *cfg.shard)
    pending = [s for s in mine if not is_complete(out, s)]
    for shard in pending:
        clear_partial(out, shard)
    jobs = [(cfg.dataset, index) for shard in pending for index in range(shard.start, shard.stop)]
    stamp = provenance(cfg)
    records = episodes = 0
    rejected: dict[str, int] = {}
    seconds: dict[str, float] = {}
    queue = list(pending)
    collected = []
    bar = tqdm(
        total=len(jobs), unit="scene", desc=f"gen {out.name}", disable=not cfg.progress, dynamic_ncols=True
    )
    for result in _results(cfg, jobs):
        collected.append(result)
        records += len(result.rows)
        episodes += result.episodes
        for task, reason in result.rejected:
            rejected[f"{task}:{reason}"] = rejected.get(f"{task}:{reason}", 0) + 1
        for phase, value in result.seconds.items():
            seconds[phase] = seconds.get(phase, 0.0) + value
        bar.update(1)
        bar.set_postfix(records=records, rejected=sum(rejected.values()))
        if result.index == queue[0].stop - 1:
            write_shard(out, queue.pop(0), collected, stamp)
            collected = []
    bar.close()
    summary = dataset_summary(out, every, stamp)
    atomic_write_json(out / DATASET_FILE, summary)
    return GenReport(
        len(pending),
        len(mine) - len(pending),
        records,
        episodes,
        dict(sorted(rejected.items())),
        time.perf_counter() - start,
        seconds,
        summary,
    )
