"""How many data-loader worker processes a run uses: from the CPUs this process may run on.

Why: a preset that names a number (the 4B preset said 4) oversubscribes a 2-CPU machine, where the
workers then fight the training step for the same cores. The rule (``DataConfig.num_workers``):

- ``None`` (every preset): 0 when samples are cached (``DataConfig.cache``; a worker's cache dies
  with the worker at each epoch, so the main process encodes each sample once instead), else
  ``min(MAX_AUTO_WORKERS, cpus - 1)``: one CPU stays with the training step;
- a number: that many, but never more than the CPUs (the run says so when it lowers it).

``cpus`` is this process's share: the CPUs it may run on (``os.sched_getaffinity``, which honours
``taskset`` and container limits, unlike ``os.cpu_count``) divided among the processes of this node.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

MAX_AUTO_WORKERS = 4  # beyond this, decoding PNGs outpaces any step these presets take


@dataclass(frozen=True)
class WorkerChoice:
    """The worker count a run uses and the one line that says why."""

    workers: int
    reason: str


def available_cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # macOS, Windows: no affinity mask
        return max(1, os.cpu_count() or 1)


def data_workers(
    requested: int | None, cached: bool, cpus: int | None = None, local_processes: int = 1
) -> WorkerChoice:
    """The workers for one process (module docstring); ``cpus`` defaults to ``available_cpus()``."""
    total = available_cpus() if cpus is None else max(1, cpus)
    share = max(1, total // max(1, local_processes))
    where = f"{share} CPU{'s' if share != 1 else ''}" + (
        f" per process ({total} for {local_processes})" if local_processes > 1 else ""
    )
    if requested is None:
        if cached:
            return WorkerChoice(0, f"0 data workers: samples are cached in this process ({where})")
        workers = min(MAX_AUTO_WORKERS, share - 1)
        return WorkerChoice(workers, f"{workers} data worker{'s' if workers != 1 else ''} for {where}")
    if requested > share:
        return WorkerChoice(share, f"{share} data workers, not {requested}: only {where}")
    return WorkerChoice(requested, f"{requested} data worker{'s' if requested != 1 else ''} (--num-workers)")
