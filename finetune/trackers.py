"""``--report-to tensorboard|wandb``: the logged metrics also go to an experiment tracker.

Off by default and not a dependency: the trackers are what users already watch runs in, and each is
opened with its own standard writer, so nothing here is a format of ours:

- ``tensorboard``: ``torch.utils.tensorboard.SummaryWriter`` into ``OUT/tensorboard/`` (needs the
  ``tensorboard`` package, the ``tracking`` extra); ``tensorboard --logdir OUT``;
- ``wandb``: ``wandb.init(dir=OUT, config=<the resolved TuneConfig>)``; project and mode come from
  wandb's own settings (``WANDB_PROJECT``, ``WANDB_MODE=offline``), the project defaulting to ``unilm-nav``.

A missing package is refused before anything loads (``TrackerError``, one line, exit 2). Only the
main process writes. The values are the ones ``metrics.jsonl`` gets, under ``train/`` and ``eval/``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from unilm_nav.errors import UserError

# tracker -> (package, how to install it); the ``tracking`` extra holds only tensorboard, the lighter one
PACKAGES = {
    "tensorboard": ("tensorboard", "pip install tensorboard (or pip install 'unilm-nav[tracking]')"),
    "wandb": ("wandb", "pip install wandb"),
}
TENSORBOARD_DIR = "tensorboard"


class TrackerError(UserError, RuntimeError):
    """The tracker asked for cannot be used here (its package is not installed)."""


def check_tracker(kind: str) -> None:
    """Refuse ``kind`` when its package is not importable, naming the install command."""
    if kind == "none":
        return
    package, install = PACKAGES[kind]
    if importlib.util.find_spec(package) is None:
        raise TrackerError(
            f"--report-to {kind} needs the {package} package, which is not installed: {install}"
        )


class Tracker:
    """Sends one metrics entry at a time; numbers only (an eval's per-stage table is left to the log)."""

    def __init__(self, kind: str, out: str | Path, config: dict) -> None:
        self.kind, self._writer, self._run = kind, None, None
        if kind == "tensorboard":
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(Path(out) / TENSORBOARD_DIR))
        elif kind == "wandb":
            import os

            import wandb

            self._run = wandb.init(
                project=os.environ.get("WANDB_PROJECT", "unilm-nav"),
                dir=str(out),
                config=config,
                name=Path(out).name,
            )

    def log(self, entry: dict) -> None:
        step = int(entry["step"])
        section = "eval" if "eval_loss" in entry else "train"
        values = {
            f"{section}/{key}": float(value)
            for key, value in entry.items()
            if key != "step" and isinstance(value, (int, float)) and not isinstance(value, bool)
        }
        if self._writer is not None:
            for key, value in values.items():
                self._writer.add_scalar(key, value, step)
        if self._run is not None:
            self._run.log(values, step=step)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self._run is not None:
            self._run.finish()


def open_tracker(kind: str, out: str | Path, config: dict) -> Tracker | None:
    """The tracker for ``LoopConfig.report_to`` (``None`` for ``"none"``)."""
    if kind == "none":
        return None
    check_tracker(kind)
    return Tracker(kind, out, config)
