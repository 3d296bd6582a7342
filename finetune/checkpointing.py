"""Training checkpoints: our resume state (``resume_state``), written atomically.

A checkpoint is ``OUT/checkpoints/step-NNNNNNN/``: the model's *trainable* tensors (the frozen base
weights are the base checkpoint's), the optimizer's tensors, every process's RNG states and, last,
``resume_state.json`` with the LR scheduler, ``TrainingProgress`` (the data position and the loss
history) and every file's hash: safetensors and JSON only, so resuming runs no code from the folder.
It is written under a temporary name and renamed when complete, then ``OUT/checkpoints/latest`` is
replaced atomically, so a run killed mid-save resumes from the previous checkpoint. The same files
serve replicated runs (one process, DDP) and FSDP2 ones: under FSDP2 every process takes part in
gathering the shards on save and in scattering them on resume (``resume_state``). FSDP1, DeepSpeed
and Megatron-LM runs write none, and ``train`` refuses ``--resume`` / ``--stop-after-steps`` there.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from .resume_state import (
    ResumeStateError,
    agree_on_refusal,
    check_resume_folder,
    gather_resume_tensors,
    load_resume_state,
    write_resume_state,
    write_rng_state,
)

CHECKPOINT_DIR = "checkpoints"
LATEST = "latest"


@dataclass
class TrainingProgress:
    """Where the run is: optimizer steps done, the data position, and what was logged so far."""

    step: int = 0
    epoch: int = 0
    batches_done: int = 0
    samples_seen: int = 0
    losses: list = field(default_factory=list)  # (step, train loss, lr)
    evals: list = field(default_factory=list)  # (step, metrics dict)

    def state_dict(self) -> dict:
        return {
            "step": self.step,
            "epoch": self.epoch,
            "batches_done": self.batches_done,
            "samples_seen": self.samples_seen,
            "losses": list(self.losses),
            "evals": list(self.evals),
        }

    def load_state_dict(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value)


def checkpoint_root(out: str | Path) -> Path:
    return Path(out) / CHECKPOINT_DIR


def latest_checkpoint(out: str | Path) -> Path | None:
    """The checkpoint ``latest`` points to (or the highest complete step folder), if any."""
    root = checkpoint_root(out)
    pointer = root / LATEST
    if pointer.exists():
        candidate = root / pointer.read_text().strip()
        if candidate.is_dir():
            return candidate
    steps = sorted(p for p in root.glob("step-*") if p.is_dir())
    return steps[-1] if steps else None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _torch_optimizer(optimizer):
    return getattr(optimizer, "optimizer", optimizer)  # accelerate's AcceleratedOptimizer wraps it


def save_checkpoint(
    accelerator, out: str | Path, model, optimizer, scheduler, progress: TrainingProgress, keep: int = 2
) -> Path:
    """Write a complete checkpoint for ``progress.step`` (all processes call this), keep the newest ``keep``."""
    root = checkpoint_root(out)
    final = root / f"step-{progress.step:07d}"
    tmp = root / f".tmp-step-{progress.step:07d}"
    if accelerator.is_main_process:
        root.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
    accelerator.wait_for_everyone()
    write_rng_state(tmp, accelerator.process_index, progress.step)
    # every process: under FSDP2 this gathers the shards onto the main process
    tensors = gather_resume_tensors(
        accelerator.unwrap_model(model), _torch_optimizer(optimizer), accelerator.is_main_process
    )
    accelerator.wait_for_everyone()
    if accelerator.is_main_process:
        write_resume_state(tmp, tensors, scheduler, progress, accelerator.step, accelerator.num_processes)
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        _write_atomic(root / LATEST, final.name + "\n")
        for old in sorted(p for p in root.glob("step-*") if p.is_dir())[: -max(1, keep)]:
            shutil.rmtree(old, ignore_errors=True)
    accelerator.wait_for_everyone()
    return final


def check_resumable(accelerator, out: str | Path, sharded: bool = False) -> Path:
    """The checkpoint ``--resume`` continues from, checked as far as it can be before the model loads.
    ``sharded`` (FSDP): only the main process hashes the tensor files, the only one that reads them.
    Under several processes all refuse together, with the first refusal (a process's own RNG file may
    be the only broken one)."""
    folder = latest_checkpoint(out)
    error = None
    try:
        check_resume_folder(
            folder,
            accelerator.process_index,
            accelerator.num_processes,
            hash_tensors=accelerator.is_main_process or not sharded,
        )
    except ResumeStateError as refused:
        error = refused
    if accelerator.num_processes > 1:
        agree_on_refusal(error)
    elif error:
        raise error
    return folder


def resume_checkpoint(
    accelerator, folder: str | Path, model, optimizer, scheduler, progress: TrainingProgress
) -> None:
    """Load ``folder`` (every process, at the same point: under FSDP2 it scatters the main process's
    tensors); ``resume_state.ResumeStateError`` names what cannot be resumed, on every process."""
    accelerator.step = load_resume_state(
        folder,
        accelerator.unwrap_model(model),
        _torch_optimizer(optimizer),
        scheduler,
        progress,
        accelerator.process_index,
        accelerator.num_processes,
    )
