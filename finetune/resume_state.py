"""A run's resume state in safetensors and JSON: nothing a resume reads can run code.

Why not accelerate's ``save_state`` / ``load_state``: it pickles the registered objects
(``custom_checkpoint_*.pkl``, loaded with ``weights_only=False``), the RNG states, the optimizer and
the scheduler, so a file planted in a run folder runs code on ``--resume``; and it resumes with
exit 0 and other weights when ``random_states_0.pkl`` is missing. A checkpoint folder here holds:

- ``model.safetensors``: the trainable tensors by parameter name (the frozen base is the base checkpoint's);
- ``optimizer.safetensors``: the optimizer's per-parameter tensors as ``<index>.<name>`` (AdamW's
  ``exp_avg``, ``exp_avg_sq``, ``step``);
- ``rng-<rank>.json``: each process's Python, NumPy, torch CPU and CUDA generator states as integers;
- ``resume_state.json``, written last: format, step, world size, the data position and history
  (``TrainingProgress``), the scheduler's and the optimizer's non-tensor state, the parameter names
  in optimizer order, and every other file's size and sha256.

``load_resume_state`` checks all of it (``resume_checks``) before it changes anything, and refuses a
folder that is wrong in any way by name with ``ResumeStateError``. Only DDP-style runs (every
process holds the whole model and optimizer) are covered; ``train`` refuses resume under FSDP /
DeepSpeed.
"""

from __future__ import annotations

import json
import os
import random
from pathlib import Path
from typing import Any

from .resume_checks import (
    FORMAT,
    MODEL_FILE,
    OPTIMIZER_FILE,
    STATE_FILE,
    ResumeStateError,
    check_resume_folder,
    check_scheduler,
    checked_model_tensors,
    checked_optimizer_state,
    optimizer_names,
    refusal,
    rng_file,
    sha256_of,
)

__all__ = ["FORMAT", "MODEL_FILE", "OPTIMIZER_FILE", "STATE_FILE", "ResumeStateError", "check_resume_folder",
           "load_resume_state", "write_resume_state", "write_rng_state"]


def _write_json(path: Path, value: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(value, sort_keys=True) + "\n")
    os.replace(tmp, path)


# -- what is saved ------------------------------------------------------------------------------------
def trainable_tensors(model) -> dict:
    """The trainable parameters of ``model`` (unwrapped) by name, as contiguous CPU copies."""
    return {name: parameter.detach().to("cpu").contiguous().clone()
            for name, parameter in model.named_parameters() if parameter.requires_grad}


def _rng_state(step: int) -> dict:
    import numpy as np
    import torch

    version, internal, gauss = random.getstate()
    kind, keys, position, has_gauss, cached = np.random.get_state()
    state = {"step": step, "python": [version, list(internal), gauss],
             "numpy": [kind, [int(k) for k in keys], int(position), int(has_gauss), float(cached)],
             "torch": torch.get_rng_state().tolist(), "cuda": None}
    if torch.cuda.is_available():
        state["cuda"] = [s.tolist() for s in torch.cuda.get_rng_state_all()]
    return state


def write_rng_state(folder: Path, rank: int, step: int) -> None:
    """This process's generator states (every process calls this for its own rank)."""
    _write_json(folder / rng_file(rank), _rng_state(step))


def write_resume_state(folder: Path, model, optimizer, scheduler, progress, accelerator_step: int,
                       world_size: int) -> None:
    """The main process's part: tensors, then ``resume_state.json`` naming every file with its hash.

    Call after every process's ``write_rng_state`` is on disk; ``model`` is the unwrapped model and
    ``optimizer`` the torch optimizer (not accelerate's wrapper)."""
    import torch
    from safetensors.torch import save_file

    save_file(trainable_tensors(model), str(folder / MODEL_FILE), metadata={"format": "pt"})
    state = optimizer.state_dict()
    tensors, scalars = {}, {}
    for index, values in state["state"].items():
        for name, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{index}.{name}"] = value.detach().to("cpu").contiguous().clone()
            elif isinstance(value, (bool, int, float)):
                scalars.setdefault(str(index), {})[name] = value
            else:
                raise TypeError(f"optimizer state {index}.{name} is a {type(value).__name__}; resume stores tensors "
                                "and numbers only")
    save_file(tensors, str(folder / OPTIMIZER_FILE), metadata={"format": "pt"})
    files = [MODEL_FILE, OPTIMIZER_FILE] + [rng_file(rank) for rank in range(world_size)]
    _write_json(folder / STATE_FILE, {
        "format": FORMAT, "step": progress.step, "world_size": world_size, "accelerator_step": accelerator_step,
        "progress": progress.state_dict(), "scheduler": scheduler.state_dict(),
        "optimizer": {"param_groups": state["param_groups"], "param_names": optimizer_names(model, optimizer),
                      "scalars": scalars},
        "files": {name: {"bytes": (folder / name).stat().st_size, "sha256": sha256_of(folder / name)} for name in files},
    })


def load_resume_state(folder: str | Path, model, optimizer, scheduler, progress, rank: int, world_size: int) -> int:
    """Check ``folder`` completely, then load it into ``model`` (unwrapped), ``optimizer`` (the torch
    optimizer), ``scheduler``, ``progress`` and this process's generators; returns accelerate's step
    counter. Raises ``ResumeStateError`` naming the file and what is wrong; every check runs before the
    first value is loaded."""
    import numpy as np
    import torch

    folder = Path(folder)
    state, rng = check_resume_folder(folder, rank, world_size)
    check_scheduler(folder, state["scheduler"], scheduler.state_dict())
    tensors = checked_model_tensors(folder, model)
    optimizer_state = checked_optimizer_state(folder, state.get("optimizer"), model, optimizer)

    try:
        optimizer.load_state_dict(optimizer_state)
        scheduler.load_state_dict(state["scheduler"])
    except (ValueError, KeyError, TypeError, RuntimeError) as error:
        raise refusal(folder, f"the optimizer or scheduler state does not fit this run ({error})") from None
    with torch.no_grad():
        parameters = dict(model.named_parameters())
        for key, value in tensors.items():
            parameters[key].copy_(value.to(parameters[key].device))
    progress.load_state_dict(state["progress"])
    version, internal, gauss = rng["python"]
    random.setstate((version, tuple(internal), gauss))
    kind, keys, position, has_gauss, cached = rng["numpy"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), position, has_gauss, cached))
    torch.set_rng_state(torch.tensor(rng["torch"], dtype=torch.uint8))
    if rng["cuda"]:
        torch.cuda.set_rng_state_all([torch.tensor(s, dtype=torch.uint8) for s in rng["cuda"]])
    return state["accelerator_step"]
