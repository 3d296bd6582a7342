"""The checks ``--resume`` runs on a checkpoint folder before it loads anything (``resume_state``).

Each refuses one way a folder can be wrong by name, with ``ResumeStateError``: a file it does not
know (a ``.pkl``, a ``.bin``, a folder, a symlink), invalid JSON, a missing or altered file (sizes and
sha256 in ``resume_state.json``), a step that disagrees between the folder name, the state, the
scheduler and a process's RNG file, another world size, generator states their ``setstate`` would
not take, and tensors or optimizer settings of other names, shapes or kinds than this run's.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
from pathlib import Path
from typing import Any

from unilm_nav.errors import UserError

FORMAT = 1
STATE_FILE = "resume_state.json"
MODEL_FILE = "model.safetensors"
OPTIMIZER_FILE = "optimizer.safetensors"
_RNG_FILE = re.compile(r"rng-(\d+)\.json")
_STEP_FOLDER = re.compile(r"step-(\d+)")
_PROGRESS_FIELDS = {
    "step": int,
    "epoch": int,
    "batches_done": int,
    "samples_seen": int,
    "losses": list,
    "evals": list,
}
_REDO = "start a fresh run into another --out, or resume from an intact copy"


class ResumeStateError(UserError, RuntimeError):
    """A checkpoint folder cannot be resumed from (missing, altered, foreign or inconsistent state)."""


def rng_file(rank: int) -> str:
    return f"rng-{rank}.json"


def sha256_of(path: Path) -> str:
    with path.open("rb") as handle:
        return hashlib.file_digest(handle, "sha256").hexdigest()


def optimizer_names(model, optimizer) -> list[list[str]]:
    """Each param group's parameter names, in the optimizer's order (how its integer ids map to names)."""
    by_id = {id(parameter): name for name, parameter in model.named_parameters()}
    return [[by_id.get(id(p), "?") for p in group["params"]] for group in optimizer.param_groups]


def _named_in_order(model, names: list[list[str]]) -> list:
    """``(name, parameter)`` for the optimizer's names, flattened over its groups."""
    parameters = dict(model.named_parameters())
    return [(name, parameters.get(name)) for group in names for name in group]


def refusal(folder: Path, what: str) -> ResumeStateError:
    return ResumeStateError(f"--resume: {folder}: {what}; {_REDO}")


def _check_listing(folder: Path) -> None:
    for entry in sorted(folder.iterdir()):
        name = entry.name
        known = name in (STATE_FILE, MODEL_FILE, OPTIMIZER_FILE) or _RNG_FILE.fullmatch(name)
        if known and entry.is_file() and not entry.is_symlink():
            continue
        if entry.suffix in (".pkl", ".bin", ".pt", ".pth", ".pickle"):
            raise refusal(
                folder,
                f"{name} is a pickle file, which resume never loads (it can run code); it was "
                "written by accelerate's save_state (unilm-nav before issue 28) or planted",
            )
        kind = "a symlink" if entry.is_symlink() else "a folder" if entry.is_dir() else "a file"
        raise refusal(
            folder,
            f"{name} is {kind} a resume folder does not hold (only {STATE_FILE}, {MODEL_FILE}, "
            f"{OPTIMIZER_FILE}, rng-<rank>.json)",
        )


def _read_json(path: Path, folder: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise refusal(folder, f"{path.name} is missing (an incomplete or foreign checkpoint)") from None
    except (ValueError, UnicodeDecodeError, RecursionError) as error:
        raise refusal(
            folder, f"{path.name} is not valid JSON ({type(error).__name__}: {str(error)[:120]})"
        ) from None


def _field(mapping: Any, key: str, kind: type, where: str, folder: Path) -> Any:
    value = mapping.get(key) if isinstance(mapping, dict) else None
    if isinstance(value, bool) and kind is not bool or not isinstance(value, kind):
        raise refusal(folder, f"{where}: {key} must be {kind.__name__}, got {value!r:.80}")
    return value


def _check_files(folder: Path, listed: Any, world_size: int, hash_tensors: bool) -> None:
    expected = {MODEL_FILE, OPTIMIZER_FILE} | {rng_file(rank) for rank in range(world_size)}
    if not isinstance(listed, dict) or set(listed) != expected:
        names = sorted(listed) if isinstance(listed, dict) else listed
        raise refusal(folder, f"{STATE_FILE} lists files {names!r:.200}, expected {sorted(expected)}")
    for name in sorted(expected):
        path = folder / name
        if not path.is_file():
            raise refusal(folder, f"{name} is missing")
        entry = listed[name] if isinstance(listed[name], dict) else {}
        size = path.stat().st_size
        if entry.get("bytes") != size:
            raise refusal(
                folder,
                f"{name} is {size} bytes, {STATE_FILE} says {entry.get('bytes')!r:.40} "
                "(truncated or replaced)",
            )
        hashed = hash_tensors or name not in (MODEL_FILE, OPTIMIZER_FILE)
        if hashed and entry.get("sha256") != sha256_of(path):
            raise refusal(
                folder, f"{name} does not match its sha256 in {STATE_FILE} (altered after it was saved)"
            )


def _integers(values: Any, low: int, high: int) -> bool:
    return isinstance(values, list) and all(type(v) is int and low <= v < high for v in values)


def _check_rng(state: Any, name: str, step: int, folder: Path) -> None:
    """Every generator state must be one that its ``setstate`` accepts as it is: the right version,
    length and ranges, so nothing is half restored when a value is wrong."""
    import torch

    if _field(state, "step", int, name, folder) != step:
        raise refusal(folder, f"{name} is for step {state['step']}, the checkpoint for step {step}")
    python = _field(state, "python", list, name, folder)
    if (
        len(python) != 3
        or python[0] != random.getstate()[0]
        or not _integers(python[1], 0, 2**32)
        or len(python[1]) != 625
        or not (python[2] is None or type(python[2]) is float)
    ):
        raise refusal(
            folder,
            f"{name}: python must be [{random.getstate()[0]}, 625 integers below 2**32, null or a float]",
        )
    numpy = _field(state, "numpy", list, name, folder)
    if (
        len(numpy) != 5
        or numpy[0] != "MT19937"
        or not _integers(numpy[1], 0, 2**32)
        or len(numpy[1]) != 624
        or type(numpy[2]) is not int
        or not 0 <= numpy[2] <= 624
        or numpy[3] not in (0, 1)
        or type(numpy[4]) not in (int, float)
    ):
        raise refusal(
            folder, f"{name}: numpy must be ['MT19937', 624 integers below 2**32, 0-624, 0 or 1, a float]"
        )
    size = torch.get_rng_state().numel()
    if not _integers(_field(state, "torch", list, name, folder), 0, 256) or len(state["torch"]) != size:
        raise refusal(folder, f"{name}: torch must be the CPU generator's {size} bytes (0-255)")
    cuda = state.get("cuda")
    seen = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if cuda is not None and not (isinstance(cuda, list) and all(_integers(s, 0, 256) for s in cuda)):
        raise refusal(folder, f"{name}: cuda must be null or one list of bytes (0-255) per CUDA device")
    if len(cuda or []) != seen:
        raise refusal(
            folder,
            f"{name} holds {len(cuda or [])} CUDA generator state(s), this process sees {seen} "
            "CUDA device(s): resume on the machine kind the run was saved on",
        )
    if cuda and any(len(s) != torch.cuda.get_rng_state(i).numel() for i, s in enumerate(cuda)):
        raise refusal(folder, f"{name}: a CUDA generator state has the wrong length for this device")


def _is_number(value: Any) -> bool:
    return type(value) in (int, float)


def _same_kind(saved: Any, current: Any) -> bool:
    """Whether a saved optimizer / scheduler value may replace the current one (JSON turns tuples
    into lists; a number stays a number, a flag a flag, a list the same length)."""
    if isinstance(current, bool) or current is None:
        return type(saved) is type(current)
    if _is_number(current):
        return _is_number(saved)
    if isinstance(current, (list, tuple)):
        return (
            isinstance(saved, list)
            and len(saved) == len(current)
            and all(_same_kind(a, b) for a, b in zip(saved, current))
        )
    if isinstance(current, dict):
        return (
            isinstance(saved, dict)
            and set(saved) == set(current)
            and all(_same_kind(saved[k], current[k]) for k in current)
        )
    return type(saved) is type(current)


def _check_progress(folder: Path, progress: dict) -> None:
    where = f"{STATE_FILE} progress"
    if set(progress) != set(_PROGRESS_FIELDS):
        raise refusal(folder, f"{where} must hold {sorted(_PROGRESS_FIELDS)}, got {sorted(progress)!r:.200}")
    for key, kind in _PROGRESS_FIELDS.items():
        _field(progress, key, kind, where, folder)
        if kind is int and progress[key] < 0:
            raise refusal(folder, f"{where}: {key} must be 0 or more, got {progress[key]}")
    if not all(
        isinstance(e, list) and len(e) == 3 and type(e[0]) is int and _is_number(e[1]) and _is_number(e[2])
        for e in progress["losses"]
    ):
        raise refusal(folder, f"{where}: losses must be [step, loss, lr] entries")
    if not all(
        isinstance(e, list) and len(e) == 2 and type(e[0]) is int and isinstance(e[1], dict)
        for e in progress["evals"]
    ):
        raise refusal(folder, f"{where}: evals must be [step, metrics] entries")


def _check_steps(folder: Path, state: dict, world_size: int) -> int:
    if _field(state, "format", int, STATE_FILE, folder) != FORMAT:
        raise refusal(
            folder, f"{STATE_FILE} has format {state['format']}, this unilm-nav reads format {FORMAT}"
        )
    found = _STEP_FOLDER.fullmatch(folder.name)
    step = _field(state, "step", int, STATE_FILE, folder)
    if found and int(found.group(1)) != step:
        raise refusal(folder, f"{STATE_FILE} is for step {step}, the folder name says {int(found.group(1))}")
    if _field(state, "world_size", int, STATE_FILE, folder) != world_size:
        raise refusal(
            folder,
            f"saved by {state['world_size']} process(es), resumed by {world_size}: the data "
            "order and the RNG states are per process; resume with the same number",
        )
    progress = _field(state, "progress", dict, STATE_FILE, folder)
    _check_progress(folder, progress)
    if progress["step"] != step:
        raise refusal(folder, f"{STATE_FILE}: progress.step {progress['step']} disagrees with step {step}")
    saved_scheduler = _field(state, "scheduler", dict, STATE_FILE, folder)
    if "last_epoch" in saved_scheduler and saved_scheduler["last_epoch"] != step:
        raise refusal(
            folder,
            f"{STATE_FILE}: the scheduler is at step {saved_scheduler['last_epoch']!r:.20}, the "
            f"checkpoint at step {step}",
        )
    _field(state, "accelerator_step", int, STATE_FILE, folder)
    return step


def check_scheduler(folder: Path, saved: dict, scheduler_state: dict) -> None:
    if set(saved) != set(scheduler_state):
        raise refusal(
            folder,
            f"{STATE_FILE}: the scheduler state has keys {sorted(saved)}, this run's "
            f"scheduler {sorted(scheduler_state)}",
        )
    if saved.get("lr_lambdas") != scheduler_state.get("lr_lambdas"):
        raise refusal(
            folder,
            f"{STATE_FILE}: scheduler lr_lambdas {saved.get('lr_lambdas')!r:.80} differ from this run's",
        )
    for key, value in scheduler_state.items():
        if key != "lr_lambdas" and not _same_kind(saved[key], value):
            raise refusal(
                folder, f"{STATE_FILE}: scheduler {key} is {saved[key]!r:.60}, not the kind of {value!r:.60}"
            )


def _read_tensors(folder: Path, name: str) -> dict:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        return load_file(str(folder / name), device="cpu")
    except (SafetensorError, OSError, RuntimeError, ValueError) as error:
        raise refusal(folder, f"{name} cannot be read as safetensors ({error})") from None


def checked_model_tensors(folder: Path, model) -> dict:
    tensors = _read_tensors(folder, MODEL_FILE)
    parameters = {n: p for n, p in model.named_parameters() if p.requires_grad}
    missing, extra = sorted(set(parameters) - set(tensors)), sorted(set(tensors) - set(parameters))
    if missing or extra:
        first = f"lacks {missing[0]}" if missing else f"holds {extra[0]}, which this run does not train"
        raise refusal(
            folder,
            f"{MODEL_FILE} {first} ({len(missing)} missing, {len(extra)} extra); was it "
            "written by a run with another adapter config?",
        )
    for key, value in tensors.items():
        if value.shape != parameters[key].shape or value.dtype != parameters[key].dtype:
            raise refusal(
                folder,
                f"{MODEL_FILE}: {key} is {value.dtype} {tuple(value.shape)}, this run's "
                f"{parameters[key].dtype} {tuple(parameters[key].shape)}",
            )
    return tensors


def checked_optimizer_state(folder: Path, saved: Any, model, optimizer) -> dict:
    where = f"{STATE_FILE} optimizer"
    groups = _field(saved, "param_groups", list, STATE_FILE, folder)
    names = _field(saved, "param_names", list, where, folder)
    scalars = _field(saved, "scalars", dict, where, folder)
    if names != optimizer_names(model, optimizer) or len(groups) != len(optimizer.param_groups):
        raise refusal(
            folder,
            f"{where}: the parameters in optimizer order differ from this run's (another "
            "adapter config or freeze pattern)",
        )
    for index, (group, current) in enumerate(zip(groups, optimizer.param_groups)):
        if not isinstance(group, dict) or set(group) != set(current):
            raise refusal(
                folder, f"{where}: param group {index} has other settings than this run's optimizer"
            )
        for key, value in current.items():
            if key != "params" and not _same_kind(group[key], value):
                raise refusal(
                    folder,
                    f"{where}: param group {index} {key} is {group[key]!r:.60}, not the kind "
                    f"of {value!r:.60}",
                )
    count, numbering = 0, []
    for group in names:  # torch's state_dict numbers the parameters 0, 1, ... across the groups in order
        numbering.append(list(range(count, count + len(group))))
        count += len(group)
    if [group.get("params") for group in groups] != numbering:
        raise refusal(folder, f"{where}: param groups must number the parameters 0..{count - 1} in order")
    shapes = [getattr(parameter, "shape", None) for _, parameter in _named_in_order(model, names)]
    state: dict[int, dict] = {}
    for key, value in _read_tensors(folder, OPTIMIZER_FILE).items():
        index, _, name = key.partition(".")
        if not index.isdigit() or int(index) >= count or not name:
            raise refusal(
                folder, f"{OPTIMIZER_FILE}: tensor {key!r:.80} is not <parameter index>.<state name>"
            )
        shape = shapes[int(index)]
        if value.dim() > 0 and shape is not None and value.shape != shape:  # AdamW's moments: the parameter's
            raise refusal(
                folder, f"{OPTIMIZER_FILE}: {key} is {tuple(value.shape)}, its parameter {tuple(shape)}"
            )
        state.setdefault(int(index), {})[name] = value
    for index, values in scalars.items():
        if not index.isdigit() or int(index) >= count or not isinstance(values, dict):
            raise refusal(folder, f"{where}: scalars {index!r:.40} is not a parameter index")
        state.setdefault(int(index), {}).update(values)
    return {"state": state, "param_groups": groups}


def check_resume_folder(
    folder: str | Path, rank: int, world_size: int, hash_tensors: bool = True
) -> tuple[dict, dict]:
    """What can be checked before the model exists (so a broken folder is refused before a large
    model loads): the listing, ``resume_state.json``, every step, every file's size and hash, and this
    process's RNG file. ``hash_tensors=False`` skips hashing the two tensor files (sizes are still
    checked), for an FSDP process that never reads them (rank 0 reads and broadcasts). Returns
    ``(state, rng)`` for ``load_resume_state``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise refusal(folder, "is not a folder")
    _check_listing(folder)
    state = _read_json(folder / STATE_FILE, folder)
    if not isinstance(state, dict):
        raise refusal(folder, f"{STATE_FILE} must hold a JSON object")
    step = _check_steps(folder, state, world_size)
    _check_files(folder, state.get("files"), world_size, hash_tensors)
    rng = _read_json(folder / rng_file(rank), folder)
    _check_rng(rng, rng_file(rank), step, folder)
    return state, rng
