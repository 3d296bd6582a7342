"""Scene families by name, imported on first use (``"module:ATTRIBUTE"`` strings, as vLLM's model
registry does), so ``import unilm_nav.data_gen.scenes`` neither imports MuJoCo nor opens a GL context.
"""

from __future__ import annotations

import difflib
import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .families import FamilyConfig
    from .types import Scene

GENERATOR_VERSION = 1  # bump when a change alters any scene a seed produces

_FAMILIES: dict[str, str] = {
    "room": "unilm_nav.data_gen.scenes.families:ROOM",
    "kitchen": "unilm_nav.data_gen.scenes.families:KITCHEN_FAMILY",
    "living_room": "unilm_nav.data_gen.scenes.families:LIVING_ROOM",
    "bedroom": "unilm_nav.data_gen.scenes.families:BEDROOM_FAMILY",
}


def list_families() -> tuple[str, ...]:
    return tuple(sorted(_FAMILIES))


def _unknown(kind: str, name: str, valid) -> KeyError:
    close = difflib.get_close_matches(name, list(valid), n=3)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return KeyError(f"unknown {kind} {name!r}.{hint} Valid: {', '.join(sorted(valid))}")


def get_family(name: str) -> FamilyConfig:
    """The ``FamilyConfig`` registered as ``name``; a typo raises with the valid names."""
    if name not in _FAMILIES:
        raise _unknown("scene family", name, _FAMILIES)
    module, attribute = _FAMILIES[name].split(":")
    return getattr(importlib.import_module(module), attribute)


def build_scene(
    family: str,
    base_seed: int,
    index: int,
    generator_version: int = GENERATOR_VERSION,
    settle_steps: int | None = None,
) -> Scene:
    """Regenerate scene ``index`` of shard seed ``base_seed`` of ``family``: spec, compiled model, settled
    state and ``SceneInfo``. Only the current generator version is reproducible by this code; asking
    for another raises rather than silently producing a different scene."""
    if generator_version != GENERATOR_VERSION:
        raise ValueError(
            f"generator_version={generator_version} is not reproducible by this code (it builds version "
            f"{GENERATOR_VERSION}); check out the release that wrote those scenes"
        )
    if base_seed < 0 or index < 0:
        raise ValueError(f"base_seed and index must be >= 0, got base_seed={base_seed}, index={index}")
    from .generate import generate

    return generate(get_family(family), base_seed, index, settle_steps=settle_steps)
