"""LoRA adapters: check an adapter directory against the model it is meant for, then attach it.

A bad adapter usually does not fail loudly. peft warns and skips keys it cannot place, so an adapter
trained on a text-only class (keys ``model.layers.N...`` instead of ``model.language_model.layers.N...``)
loads "fine" and changes nothing, and vLLM drops such keys without a word. So before peft sees the
files we read them ourselves and raise ``AdapterError`` naming the file, the tensor key and what is
wrong: a missing file, a tensor that is not 2-D, a rank that disagrees with ``r`` (or ``rank_pattern``),
a shape that does not fit the target layer, a module the model does not have. Vision-tower keys are
allowed (the vision tower may be tuned on purpose) but reported, so a user sees what the adapter touches.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from unilm_nav.errors import UserError

ADAPTER_CONFIG = "adapter_config.json"
ADAPTER_WEIGHTS = "adapter_model.safetensors"
PEFT_PREFIX = "base_model.model."
_LORA_KEY = re.compile(
    r"^(?P<module>.+)\.(?P<part>lora_A|lora_B|lora_embedding_A|lora_embedding_B)(?:\.[^.]+)?\.weight$"
)
_LORA_KEY_NO_WEIGHT = re.compile(r"^(?P<module>.+)\.(?P<part>lora_embedding_A|lora_embedding_B)(?:\.[^.]+)?$")
LANGUAGE_MARK = "language_model"
VISION_MARK = "visual"


class AdapterError(UserError, ValueError):
    """An adapter directory cannot be used with this model; ``where`` is the file or tensor key."""

    def __init__(self, path: str | Path, where: str, problem: str):
        self.path, self.where, self.problem = str(path), where, problem
        super().__init__(f"adapter {path}: {where}: {problem}")


@dataclass(frozen=True)
class AdapterReport:
    """What a validated adapter touches: ranks, and which modules of the language model / vision tower."""

    path: str
    rank: int
    alpha: float
    language_modules: tuple[str, ...]
    vision_modules: tuple[str, ...]
    full_tensors: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())

    def summary(self) -> str:
        text = (
            f"LoRA r={self.rank} alpha={self.alpha:g}: {len(self.language_modules)} language-model modules, "
            f"{len(self.vision_modules)} vision-tower modules, {len(self.full_tensors)} fully tuned tensors"
        )
        return text + "".join(f"; {note}" for note in self.notes)


def _read_config(path: Path) -> dict:
    config_file = path / ADAPTER_CONFIG
    if not path.is_dir():
        raise AdapterError(
            path, "directory", "does not exist (expected a folder written by peft's save_pretrained)"
        )
    if not config_file.exists():
        raise AdapterError(
            path,
            ADAPTER_CONFIG,
            "is missing; a peft adapter folder holds adapter_config.json and adapter_model.safetensors",
        )
    try:
        config = json.loads(config_file.read_text())
    except json.JSONDecodeError as error:
        raise AdapterError(path, ADAPTER_CONFIG, f"is not valid JSON: {error}") from None
    if str(config.get("peft_type", "")).upper() != "LORA":
        raise AdapterError(
            path,
            f"{ADAPTER_CONFIG}: peft_type",
            f"{config.get('peft_type')!r} is not supported; the engine serves LoRA adapters",
        )
    rank = config.get("r")
    if isinstance(rank, bool) or not isinstance(rank, int) or rank <= 0:
        raise AdapterError(path, f"{ADAPTER_CONFIG}: r", f"must be a positive integer rank, got {rank!r}")
    return config


def _read_tensors(path: Path) -> dict:
    weights = path / ADAPTER_WEIGHTS
    if not weights.exists():
        pickled = [p.name for p in path.glob("adapter_model*.bin")]
        hint = f"; found {pickled[0]} (pickle): re-save it with safe_serialization=True" if pickled else ""
        raise AdapterError(path, ADAPTER_WEIGHTS, f"is missing{hint}")
    from safetensors import safe_open

    try:
        with safe_open(str(weights), framework="pt") as handle:
            return {key: handle.get_slice(key).get_shape() for key in handle.keys()}  # noqa: SIM118 - safe_open is not iterable
    except Exception as error:  # noqa: BLE001 - any unreadable file is reported the same way
        raise AdapterError(path, ADAPTER_WEIGHTS, f"cannot be read as safetensors: {error}") from None


def _rank_for(module: str, config: dict) -> int:
    """``rank_pattern`` overrides ``r`` for modules whose name matches (peft: suffix/regex match)."""
    for pattern, rank in (config.get("rank_pattern") or {}).items():
        if re.match(rf"(.*\.)?({pattern})$", module):
            return int(rank)
    return int(config["r"])


def _module(model, name: str):
    try:
        return model.get_submodule(name)
    except AttributeError:
        return None


def _is_vision_language_model(model) -> bool:
    inner = getattr(model, "model", None)
    return inner is not None and hasattr(inner, LANGUAGE_MARK) and hasattr(inner, VISION_MARK)


def _check_lora_tensor(
    path: Path, key: str, shape: list[int], module_name: str, part: str, config: dict, model
):
    if len(shape) != 2:
        raise AdapterError(path, key, f"has shape {tuple(shape)}; LoRA tensors are 2-D ({part} of rank r)")
    rank = _rank_for(module_name, config)
    rank_axis = 0 if part in ("lora_A", "lora_embedding_B") else 1
    if shape[rank_axis] != rank:
        raise AdapterError(
            path,
            key,
            f"has shape {tuple(shape)}: its rank axis is {shape[rank_axis]}, but "
            f"{ADAPTER_CONFIG} says r={rank} for {module_name}",
        )
    if model is None:
        return
    module = _module(model, module_name)
    if module is None:
        raise AdapterError(path, key, f"targets {module_name!r}, which {type(model).__name__} does not have")
    in_features, out_features = getattr(module, "in_features", None), getattr(module, "out_features", None)
    if part == "lora_A" and in_features is not None and shape[1] != in_features:
        raise AdapterError(path, key, f"has {shape[1]} input features; {module_name} takes {in_features}")
    if part == "lora_B" and out_features is not None and shape[0] != out_features:
        raise AdapterError(path, key, f"has {shape[0]} output features; {module_name} gives {out_features}")


def validate_adapter(adapter_dir: str | Path, model=None) -> AdapterReport:
    """Check ``adapter_dir`` (against ``model`` when given); raise ``AdapterError`` or return a report."""
    path = Path(adapter_dir).expanduser()
    config = _read_config(path)
    shapes = _read_tensors(path)
    if not shapes:
        raise AdapterError(path, ADAPTER_WEIGHTS, "holds no tensors")
    vlm = model is not None and _is_vision_language_model(model)
    pairs: dict[str, set[str]] = {}
    language, vision, full, notes = set(), set(), [], []
    for key, shape in shapes.items():
        name = key.removeprefix(PEFT_PREFIX)
        match = _LORA_KEY.match(name) or _LORA_KEY_NO_WEIGHT.match(name)
        module_name = match.group("module") if match else name.rsplit(".", 1)[0]
        if (
            vlm
            and LANGUAGE_MARK not in module_name
            and VISION_MARK not in module_name
            and not name.startswith("lm_head")
        ):
            raise AdapterError(
                path,
                key,
                f"carries neither '{LANGUAGE_MARK}' nor '{VISION_MARK}': the adapter was "
                f"trained on a text-only class, so on {type(model).__name__} it would silently do "
                f"nothing (vLLM drops such keys too). Retrain on {type(model).__name__}.",
            )
        if match:
            _check_lora_tensor(path, key, shape, module_name, match.group("part"), config, model)
            pairs.setdefault(module_name, set()).add(match.group("part").replace("embedding_", ""))
            (vision if VISION_MARK in module_name.split(".") else language).add(module_name)
            continue
        # A fully tuned tensor (peft ``modules_to_save``): it must replace a tensor of the same shape.
        if model is not None:
            target = dict(model.named_parameters()).get(name)
            if target is None or tuple(target.shape) != tuple(shape):
                found = "no such parameter" if target is None else f"the model's is {tuple(target.shape)}"
                raise AdapterError(path, key, f"is a full tensor of shape {tuple(shape)}, but {found}")
        full.append(name)
    for module_name, parts in sorted(pairs.items()):
        if parts != {"lora_A", "lora_B"}:
            missing = ({"lora_A", "lora_B"} - parts).pop()
            raise AdapterError(path, f"{module_name}.{missing}", f"is missing (only {sorted(parts)} present)")
    if vision:
        notes.append(f"tunes the vision tower ({len(vision)} modules, e.g. {min(vision)})")
    return AdapterReport(
        path=str(path),
        rank=int(config["r"]),
        alpha=float(config.get("lora_alpha", config["r"])),
        language_modules=tuple(sorted(language)),
        vision_modules=tuple(sorted(vision)),
        full_tensors=tuple(sorted(full)),
        notes=tuple(notes),
    )


def attach_adapter(model, adapter_dir: str | Path, merge: bool = False, report: bool = True):
    """Validate ``adapter_dir`` against ``model``, load it with peft (offline) and return the model.

    ``merge=True`` folds the LoRA deltas into the base weights (``merge_and_unload``): a plain
    transformers model again, as fast as the base; otherwise a ``PeftModel`` whose adapter can be
    switched off (``disable_adapter()``).
    """
    from peft import PeftModel

    checked = validate_adapter(adapter_dir, model)
    if report and checked.notes:
        print(f"unilm-nav: adapter {checked.path}: {checked.summary()}")
    try:
        peft_model = PeftModel.from_pretrained(
            model, str(checked.path), is_trainable=False, strict_adapter_check="error"
        )
    except (RuntimeError, ValueError) as error:
        raise AdapterError(checked.path, ADAPTER_WEIGHTS, f"peft could not load it: {error}") from error
    return peft_model.merge_and_unload() if merge else peft_model
