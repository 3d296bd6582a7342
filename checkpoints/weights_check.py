"""Refuse a checkpoint whose tensors are missing or not finite, naming the folder and the tensor.

Why: transformers fills a tensor the checkpoint lacks with random init and says so in a warning
only, and loads NaN or infinite weights without a word; either way the model then answers with
noise that looks like a bad model rather than a broken download. Two entry points:

- ``check_loaded_weights(model, loading_info, folder)`` after
  ``from_pretrained(..., output_loading_info=True)``: transformers 5.x returns the
  ``LoadStateDictInfo.to_dict()`` sets ``missing_keys``, ``unexpected_keys``, ``mismatched_keys``
  (tied weights already dropped from ``missing_keys``), and the parameters are checked for NaN/inf;
- ``check_weight_files(folder)`` on the safetensors files themselves, for a loader that never hands
  us the model (vLLM): unreadable or truncated files, tensors the index names but no file holds,
  and non-finite values (it reads every tensor once);
- ``check_weight_headers(folder)``: only that every file opens (a truncated file is named), before
  any loader runs.

``allow_partial`` is the escape hatch (``--allow-partial``): nothing is refused and the returned
``WeightsReport`` says what was wrong, for the caller to print as a warning.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .resolve import CheckpointError

INDEX_FILE = "model.safetensors.index.json"
_ESCAPE = "pass --allow-partial to load it anyway"


@dataclass(frozen=True)
class WeightsReport:
    """What a check found; empty tuples mean a complete, finite checkpoint."""

    folder: str
    missing: tuple[str, ...] = ()
    non_finite: tuple[str, ...] = ()
    unexpected: tuple[str, ...] = ()

    @property
    def complete(self) -> bool:
        return not self.missing and not self.non_finite

    def describe(self) -> str:
        """One line for a warning when ``allow_partial`` let a broken checkpoint through."""
        parts = []
        if self.missing:
            parts.append(
                f"{len(self.missing)} missing tensor(s) left at random init (first {self.missing[0]})"
            )
        if self.non_finite:
            parts.append(f"{len(self.non_finite)} tensor(s) with NaN/inf (first {self.non_finite[0]})")
        return f"{self.folder}: " + ("; ".join(parts) or "complete")


def _non_finite_count(tensor) -> int:
    import torch

    if not (tensor.is_floating_point() or tensor.is_complex()) or tensor.numel() == 0:
        return 0
    return int((~torch.isfinite(tensor)).sum())


def _missing_error(
    folder: Path, missing: list[str], unexpected: list[str], total: int | None
) -> CheckpointError:
    of = f" of {total}" if total else ""
    hint = (
        (
            f" (it holds {len(unexpected)} tensor(s) this architecture does not expect, e.g. {unexpected[0]}: "
            "saved from another model class?)"
        )
        if unexpected
        else ""
    )
    return CheckpointError(
        f"{folder}: {len(missing)}{of} tensor(s) missing from the checkpoint, first {missing[0]}"
        f"{hint}; the download or export is incomplete: re-download or re-export it, or "
        f"{_ESCAPE} (random init for those)"
    )


def _non_finite_error(where: str, name: str, bad: int, numel: int) -> CheckpointError:
    return CheckpointError(
        f"{where}: tensor {name} holds {bad} non-finite value(s) (NaN/inf) of {numel}; the "
        f"checkpoint is corrupt: re-download or re-export it, or {_ESCAPE}"
    )


def check_loaded_weights(
    model, loading_info: Mapping, folder: str | Path, allow_partial: bool = False
) -> WeightsReport:
    """Refuse ``model`` (just loaded from ``folder``) if any tensor was missing or is not finite.

    ``loading_info`` is the dict ``from_pretrained(..., output_loading_info=True)`` returns second;
    its ``mismatched_keys`` (only filled with ``ignore_mismatched_sizes=True``) count as missing.
    Raises ``CheckpointError`` naming ``folder`` and the first bad tensor unless ``allow_partial``."""
    folder = Path(folder)
    mismatched = [
        entry[0] if isinstance(entry, (tuple, list)) else entry
        for entry in loading_info.get("mismatched_keys", ())
    ]
    missing = sorted(set(loading_info.get("missing_keys", ())) | set(mismatched))
    unexpected = sorted(loading_info.get("unexpected_keys", ()))
    parameters = dict(model.named_parameters())
    if missing and not allow_partial:
        raise _missing_error(folder, missing, unexpected, len(parameters))
    non_finite = []
    for name, parameter in parameters.items():
        if name in missing:
            continue
        bad = _non_finite_count(parameter.detach())
        if bad:
            if not allow_partial:
                raise _non_finite_error(str(folder), name, bad, parameter.numel())
            non_finite.append(name)
    return WeightsReport(str(folder), tuple(missing), tuple(non_finite), tuple(unexpected))


def _index_weight_map(folder: Path) -> dict[str, str] | None:
    index = folder / INDEX_FILE
    if not index.exists():
        return None
    try:
        weight_map = json.loads(index.read_text()).get("weight_map")
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError) as error:
        raise CheckpointError(f"{index} is not a valid safetensors index ({error}); re-download it") from None
    if not isinstance(weight_map, dict) or not all(isinstance(v, str) for v in weight_map.values()):
        raise CheckpointError(f"{index}: weight_map must map tensor names to file names; re-download it")
    return weight_map


def check_weight_headers(folder: str | Path, files: Iterable[str] | None = None) -> None:
    """Open each safetensors file's header only (no tensor is read): a truncated file, or one that is
    not safetensors, raises ``CheckpointError`` naming it, where transformers would raise a bare
    ``SafetensorError`` ("incomplete metadata") that names no file. Cheap enough to run before every load."""
    from safetensors import SafetensorError, safe_open

    folder = Path(folder)
    names = sorted(files) if files is not None else sorted(p.name for p in folder.glob("*.safetensors"))
    for name in names:
        path = folder / name
        try:
            with safe_open(str(path), framework="pt", device="cpu") as handle:
                handle.keys()
        except (SafetensorError, OSError, RuntimeError) as error:
            raise CheckpointError(
                f"{path} cannot be read as safetensors ({error}); it is truncated or not a "
                "safetensors file: re-download or re-export it"
            ) from None


def check_weight_files(
    folder: str | Path,
    files: Iterable[str] | None = None,
    expected: Iterable[str] | None = None,
    allow_partial: bool = False,
) -> WeightsReport:
    """Read every tensor of ``folder``'s safetensors ``files`` (all ``*.safetensors`` when ``None``).

    Refused, naming the file: one that safetensors cannot open (truncated, not safetensors), a
    tensor the index (``model.safetensors.index.json``) places in a file that lacks it or in a file
    that is not there, a tensor of ``expected`` (names) that no file holds, and a non-finite value.
    An unreadable file is refused even with ``allow_partial``: nothing in it can be loaded."""
    from safetensors import SafetensorError, safe_open

    folder = Path(folder)
    names = sorted(files) if files is not None else sorted(p.name for p in folder.glob("*.safetensors"))
    if not names:
        raise CheckpointError(
            f"{folder} holds no *.safetensors weights; the download or export is incomplete"
        )
    held: dict[str, str] = {}
    non_finite: list[str] = []
    for name in names:
        path = folder / name
        if not path.is_file():
            raise CheckpointError(f"{path} is missing; the download or export is incomplete")
        try:
            with safe_open(str(path), framework="pt", device="cpu") as handle:
                for key in handle.keys():
                    held[key] = name
                    tensor = handle.get_tensor(key)
                    bad = _non_finite_count(tensor)
                    if bad:
                        if not allow_partial:
                            raise _non_finite_error(str(path), key, bad, tensor.numel())
                        non_finite.append(key)
        except CheckpointError:
            raise
        except (SafetensorError, OSError, RuntimeError) as error:
            raise CheckpointError(
                f"{path} cannot be read as safetensors ({error}); it is truncated or not a "
                "safetensors file: re-download or re-export it"
            ) from None
    wanted = dict(_index_weight_map(folder) or {})
    wanted.update({key: "" for key in expected or () if key not in wanted})
    missing = sorted(key for key in wanted if key not in held)
    if missing and not allow_partial:
        where = wanted[missing[0]]
        named = f" (the index places it in {where})" if where else ""
        raise CheckpointError(
            f"{folder}: {len(missing)} of {len(wanted)} tensor(s) missing from the checkpoint, "
            f"first {missing[0]}{named}; the download or export is incomplete: re-download or "
            f"re-export it, or {_ESCAPE}"
        )
    return WeightsReport(str(folder), tuple(missing), tuple(non_finite))


@contextmanager
def own_load_report():
    """Silence transformers' own load report (its warnings about missing or unexpected keys) while a
    checkpoint loads: ``check_loaded_weights`` then refuses the checkpoint in one line naming the first
    bad tensor, or with ``allow_partial`` warns once in our words. The weight-loading progress bar,
    feedback rather than a report, stays."""
    from transformers.utils import logging

    before = logging.get_verbosity()
    logging.set_verbosity_error()
    try:
        yield
    finally:
        logging.set_verbosity(before)
