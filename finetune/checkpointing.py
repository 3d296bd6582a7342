"""Training checkpoints: accelerate's ``save_state`` plus our progress, written atomically.

A checkpoint is ``OUT/checkpoints/step-NNNNNNN/``: accelerate writes the model's *trainable* tensors
(a pre-hook drops the frozen base weights, which the base checkpoint already holds), the optimizer,
every process's RNG states and the registered objects (LR scheduler, ``TrainingProgress`` with the
data position and the loss history). It is written under a temporary name and renamed when complete,
then ``OUT/checkpoints/latest`` is replaced atomically, so a run killed mid-save resumes from the
previous checkpoint. FSDP and DeepSpeed save their own shards (accelerate handles them; the hooks
see no weights then).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

CHECKPOINT_DIR = "checkpoints"
LATEST = "latest"
WEIGHTS_FILE = "model.safetensors"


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
        return {"step": self.step, "epoch": self.epoch, "batches_done": self.batches_done,
                "samples_seen": self.samples_seen, "losses": list(self.losses), "evals": list(self.evals)}

    def load_state_dict(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value)


def trainable_names(model) -> set[str]:
    return {name for name, parameter in model.named_parameters() if parameter.requires_grad}


def install_trainable_only_hooks(accelerator) -> None:
    """Save only trainable tensors; load them back strictly (every trainable tensor must be there)."""
    import torch
    from safetensors.torch import load_file

    def save_hook(models, weights, output_dir):
        for model, state in zip(models, weights):
            keep = trainable_names(model)
            for key in [k for k in state if k not in keep]:
                del state[key]  # tied copies (lm_head of a tied model) go too: named_parameters dedups

    def load_hook(models, input_dir):
        for index, model in enumerate(list(models)):
            path = Path(input_dir) / (WEIGHTS_FILE if index == 0 else f"model_{index}.safetensors")
            state = load_file(str(path), device="cpu")
            missing = trainable_names(model) - set(state)
            if missing:
                raise RuntimeError(f"{path}: checkpoint lacks trainable tensor(s) {sorted(missing)[:3]}; "
                                   f"was it written by a run with another adapter config?")
            with torch.no_grad():
                parameters = dict(model.named_parameters())
                for key, value in state.items():
                    parameters[key].copy_(value.to(parameters[key].device, parameters[key].dtype))
        models.clear()

    accelerator.register_save_state_pre_hook(save_hook)
    accelerator.register_load_state_pre_hook(load_hook)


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


def save_checkpoint(accelerator, out: str | Path, step: int, keep: int = 2) -> Path:
    """Write a complete checkpoint for ``step`` (all processes call this), keep the newest ``keep``."""
    root = checkpoint_root(out)
    final = root / f"step-{step:07d}"
    tmp = root / f".tmp-step-{step:07d}"
    if accelerator.is_main_process:
        root.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
    accelerator.wait_for_everyone()
    accelerator.save_state(output_dir=str(tmp))
    accelerator.wait_for_everyone()
    if accelerator.is_main_process:
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        _write_atomic(root / LATEST, final.name + "\n")
        for old in sorted(p for p in root.glob("step-*") if p.is_dir())[: -max(1, keep)]:
            shutil.rmtree(old, ignore_errors=True)
    accelerator.wait_for_everyone()
    return final
