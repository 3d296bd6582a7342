"""Scene families by name, imported on first use (``"module:ATTRIBUTE"`` strings, as vLLM's model
registry does), so ``import unilm_nav.data_gen.scenes`` neither imports MuJoCo nor opens a GL context.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from unilm_nav.registry import UnknownNameError, lookup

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


class UnknownFamilyError(UnknownNameError):
    """A scene family name that is not registered (a ``KeyError``)."""

    def describe(self) -> str:  # the wording scene-family errors had
        hint = f" Did you mean {self.suggestion!r}?" if self.suggestion else ""
        return f"unknown scene family {self.name!r}.{hint} Valid: {', '.join(self.valid)}"


def get_family(name: str) -> FamilyConfig:
    """The ``FamilyConfig`` registered as ``name``; a typo raises ``UnknownFamilyError`` with the valid names."""
    module, attribute = lookup(name, _FAMILIES, "scene family", error=UnknownFamilyError).split(":")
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
