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
folder that is wrong in any way by name with ``ResumeStateError``.

The files are the same whether the run was replicated (one process, DDP: every process holds the
whole model and optimizer) or sharded by FSDP2 (``fully_shard``, accelerate's ``fsdp_version: 2``).
Under FSDP2 every process takes part in torch's distributed state-dict API
(``torch.distributed.checkpoint.state_dict``, full state dicts offloaded to CPU): on save rank 0
receives the whole trainable tensors and optimizer state and writes them; on resume rank 0 reads and
checks them, every process learns whether any refused (so none waits in a collective for one that
raised), and they are scattered into each process's shards with ``broadcast_from_rank0``.
``torch.distributed.checkpoint.save`` / ``load`` are not used: their ``.metadata`` file is a pickle.
A model holding FSDP1 modules is refused (``check_shardable``); ``train`` refuses checkpoints
under FSDP1 and DeepSpeed before anything loads.
"""

from __future__ import annotations

import json
import os
import random
from dataclasses import dataclass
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

__all__ = [
    "FORMAT",
    "MODEL_FILE",
    "OPTIMIZER_FILE",
    "STATE_FILE",
    "ResumeStateError",
    "ResumeTensors",
    "agree_on_refusal",
    "check_resume_folder",
    "check_shardable",
    "gather_resume_tensors",
    "is_fully_sharded",
    "load_resume_state",
    "write_resume_state",
    "write_rng_state",
]


@dataclass(frozen=True)
class ResumeTensors:
    """What the main process writes: the trainable tensors by parameter name, the torch optimizer's
    ``state_dict()`` layout (state and param groups by parameter index) and each group's names."""

    model: dict
    optimizer: dict
    param_names: list


def _write_json(path: Path, value: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(value, sort_keys=True) + "\n")
    os.replace(tmp, path)


# -- what is saved ------------------------------------------------------------------------------------
def trainable_tensors(model) -> dict:
    """The trainable parameters of ``model`` (unwrapped) by name, as contiguous CPU copies."""
    return {
        name: parameter.detach().to("cpu").contiguous().clone()
        for name, parameter in model.named_parameters()
        if parameter.requires_grad
    }


def _rng_state(step: int) -> dict:
    import numpy as np
    import torch

    version, internal, gauss = random.getstate()
    kind, keys, position, has_gauss, cached = np.random.get_state()
    state = {
        "step": step,
        "python": [version, list(internal), gauss],
        "numpy": [kind, [int(k) for k in keys], int(position), int(has_gauss), float(cached)],
        "torch": torch.get_rng_state().tolist(),
        "cuda": None,
    }
    if torch.cuda.is_available():
        state["cuda"] = [s.tolist() for s in torch.cuda.get_rng_state_all()]
    return state


def write_rng_state(folder: Path, rank: int, step: int) -> None:
    """This process's generator states (every process calls this for its own rank)."""
    _write_json(folder / rng_file(rank), _rng_state(step))


def is_fully_sharded(model) -> bool:
    """Whether ``model`` (as accelerate hands it back) holds FSDP2 shards (``fully_shard`` modules)."""
    from torch.distributed.fsdp import FSDPModule

    return any(isinstance(module, FSDPModule) for module in model.modules())


def check_shardable(model) -> None:
    """Refuse FSDP1: ``accelerator.unwrap_model`` strips its outer wrapper, so its flat shards would be
    taken for whole tensors, and torch's ``broadcast_from_rank0`` does not reach its ShardedTensors."""
    from torch.distributed.fsdp import FullyShardedDataParallel

    if any(isinstance(module, FullyShardedDataParallel) for module in model.modules()):
        raise ResumeStateError(
            "checkpoints under FSDP1 (FullyShardedDataParallel) are not supported; set "
            "fsdp_version: 2 in the accelerate config to stop and resume"
        )


def _full_options(**extra):
    from torch.distributed.checkpoint.state_dict import StateDictOptions

    return StateDictOptions(full_state_dict=True, **extra)


def gather_resume_tensors(model, optimizer, is_main: bool) -> ResumeTensors | None:
    """The tensors to write, on the main process (``None`` elsewhere). Every process must call it:
    under FSDP2 it gathers the shards (collectives); ``model`` is the unwrapped model, ``optimizer``
    the torch optimizer."""
    check_shardable(model)
    if not is_fully_sharded(model):
        if not is_main:
            return None
        return ResumeTensors(
            trainable_tensors(model), optimizer.state_dict(), optimizer_names(model, optimizer)
        )
    from torch.distributed.checkpoint.state_dict import get_model_state_dict, get_optimizer_state_dict

    options = _full_options(cpu_offload=True, ignore_frozen_params=True)  # rank 0 receives, the others get {}
    model_state = get_model_state_dict(model, options=options)
    optimizer_state = get_optimizer_state_dict(model, optimizer, options=options)
    if not is_main:
        return None
    names = [list(group["params"]) for group in optimizer_state["param_groups"]]
    index = {name: i for i, name in enumerate(n for group in names for n in group)}
    trainable = [name for name, parameter in model.named_parameters() if parameter.requires_grad]
    return ResumeTensors(
        {name: model_state[name].contiguous() for name in trainable},
        {
            "state": {index[name]: values for name, values in optimizer_state["state"].items()},
            "param_groups": [
                {**group, "params": [index[n] for n in group["params"]]}
                for group in optimizer_state["param_groups"]
            ],
        },
        names,
    )


def write_resume_state(
    folder: Path, tensors: ResumeTensors, scheduler, progress, accelerator_step: int, world_size: int
) -> None:
    """The main process's part: tensors, then ``resume_state.json`` naming every file with its hash.

    Call after every process's ``write_rng_state`` is on disk; ``tensors`` from ``gather_resume_tensors``."""
    import torch
    from safetensors.torch import save_file

    save_file(tensors.model, str(folder / MODEL_FILE), metadata={"format": "pt"})
    state = tensors.optimizer
    saved, scalars = {}, {}
    for index, values in state["state"].items():
        for name, value in values.items():
            if isinstance(value, torch.Tensor):
                saved[f"{index}.{name}"] = value.detach().to("cpu").contiguous().clone()
            elif isinstance(value, (bool, int, float)):
                scalars.setdefault(str(index), {})[name] = value
            else:
                raise TypeError(
                    f"optimizer state {index}.{name} is a {type(value).__name__}; resume stores tensors "
                    "and numbers only"
                )
    save_file(saved, str(folder / OPTIMIZER_FILE), metadata={"format": "pt"})
    files = [MODEL_FILE, OPTIMIZER_FILE] + [rng_file(rank) for rank in range(world_size)]
    _write_json(
        folder / STATE_FILE,
        {
            "format": FORMAT,
            "step": progress.step,
            "world_size": world_size,
            "accelerator_step": accelerator_step,
            "progress": progress.state_dict(),
            "scheduler": scheduler.state_dict(),
            "optimizer": {
                "param_groups": state["param_groups"],
                "param_names": tensors.param_names,
                "scalars": scalars,
            },
            "files": {
                name: {"bytes": (folder / name).stat().st_size, "sha256": sha256_of(folder / name)}
                for name in files
            },
        },
    )


def agree_on_refusal(error: ResumeStateError | None) -> None:
    """Every process raises the first refusal any process met (rank order), so none is left waiting in
    a collective for one that raised and each says why. Every process must call it (a collective);
    without a process group it raises ``error`` itself."""
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized()):
        if error:
            raise error
        return
    messages = [None] * dist.get_world_size()
    dist.all_gather_object(messages, str(error) if error else None)  # our own strings, between our processes
    first = next((message for message in messages if message), None)
    if first:
        raise ResumeStateError(first)


def _checked_tensors(folder: Path, state: dict, model, optimizer) -> tuple[dict, dict]:
    tensors = checked_model_tensors(folder, model)
    return tensors, checked_optimizer_state(folder, state.get("optimizer"), model, optimizer)


def _scatter(model, optimizer, tensors: dict | None, optimizer_state: dict | None, names: list) -> None:
    """Rank 0's whole tensors into every process's FSDP2 shards (the others pass ``None``)."""
    from torch.distributed.checkpoint.state_dict import set_model_state_dict, set_optimizer_state_dict

    options = _full_options(broadcast_from_rank0=True, strict=False)  # strict: the frozen base is not in it
    flat = [name for group in names for name in group]
    by_name = {}
    if optimizer_state is not None:
        by_name = {
            "state": {flat[index]: values for index, values in optimizer_state["state"].items()},
            "param_groups": [
                {**group, "params": [flat[i] for i in group["params"]]}
                for group in optimizer_state["param_groups"]
            ],
        }
    set_model_state_dict(model, tensors or {}, options=options)
    set_optimizer_state_dict(model, optimizer, by_name, options=options)


def load_resume_state(
    folder: str | Path, model, optimizer, scheduler, progress, rank: int, world_size: int
) -> int:
    """Check ``folder`` completely, then load it into ``model`` (unwrapped), ``optimizer`` (the torch
    optimizer), ``scheduler``, ``progress`` and this process's generators; returns accelerate's step
    counter. Raises ``ResumeStateError`` naming the file and what is wrong; every check runs before the
    first value is loaded. Under FSDP2 every process must call it (rank 0 alone reads the tensors)."""
    import numpy as np
    import torch

    folder = Path(folder)
    check_shardable(model)
    sharded = is_fully_sharded(model)
    tensors = optimizer_state = error = None
    try:
        state, rng = check_resume_folder(folder, rank, world_size, hash_tensors=rank == 0 or not sharded)
        check_scheduler(folder, state["scheduler"], scheduler.state_dict())
        if rank == 0 or not sharded:
            tensors, optimizer_state = _checked_tensors(folder, state, model, optimizer)
    except ResumeStateError as refused:
        if not sharded:
            raise
        error = refused
    if sharded:
        agree_on_refusal(error)
    try:
        scheduler.load_state_dict(state["scheduler"])
        if not sharded:
            optimizer.load_state_dict(optimizer_state)
    except (ValueError, KeyError, TypeError, RuntimeError) as failure:
        raise refusal(folder, f"the optimizer or scheduler state does not fit this run ({failure})") from None
    if sharded:
        _scatter(model, optimizer, tensors, optimizer_state, state["optimizer"]["param_names"])
    else:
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
