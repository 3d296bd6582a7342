"""The answer-format registry: name -> ``"module:Class"``, imported on first use.

A backend's checkpoint entry names the format it speaks (``"qwen3-vl"``); prompts, the pipeline,
``data_gen`` and the CLI all look it up here. Every entry is covered by the registry-wide contract
test (``tests/engine/test_formats.py``), so a new format only needs a line below and its module.
"""

from __future__ import annotations

import importlib
from functools import cache

from unilm_nav.registry import nearest

from .base import AnswerFormat
from .errors import UnknownFormatError

_FORMATS: dict[str, str] = {
    "qwen3-vl": "qwen3_vl:Qwen3VLFormat",
    "qwen2.5-vl": "qwen2_5_vl:Qwen25VLFormat",
    "robobrain2.0": "robobrain2_0:RoboBrain20Format",
    "robobrain2.5": "robobrain2_5:RoboBrain25Format",
    "normalized": "normalized:NormalizedFormat",
    "view-id": "view_id:ViewIdFormat",
    "base-pose": "base_pose:BasePoseFormat",
}


def format_names() -> tuple[str, ...]:
    """All registered format names, sorted."""
    return tuple(sorted(_FORMATS))


def register_format(name: str, target: str) -> None:
    """Add ``name`` -> ``"package.module:Class"`` (absolute, or relative to this package)."""
    if ":" not in target:
        raise ValueError(f"register_format target must be 'module:Class', got {target!r}")
    if name in _FORMATS and _FORMATS[name] != target:
        raise ValueError(f"answer format {name!r} is already registered as {_FORMATS[name]!r}")
    _FORMATS[name] = target
    _instance.cache_clear()


def get_format(name: str) -> AnswerFormat:
    """The shared instance of the format called ``name`` (case-insensitive).

    Raises ``UnknownFormatError`` listing the valid names, with the closest one as a suggestion.
    """
    key = name.strip().lower() if isinstance(name, str) else name
    if key not in _FORMATS:
        valid = format_names()
        raise UnknownFormatError(str(name), valid, nearest(key, valid, cutoff=0.5))
    return _instance(key)


@cache
def _instance(key: str) -> AnswerFormat:
    module_name, class_name = _FORMATS[key].split(":")
    package = None if "." in module_name and not module_name.startswith(".") else __package__
    module = importlib.import_module(
        module_name if package is None else "." + module_name.lstrip("."), package
    )
    instance = getattr(module, class_name)()
    if instance.name != key:
        raise RuntimeError(
            f"registry entry {key!r} -> {_FORMATS[key]} builds a format named {instance.name!r}"
        )
    return instance
