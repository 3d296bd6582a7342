"""Benchmark fixtures: a handful of smoke episodes regenerated once per session, at half resolution."""

from __future__ import annotations

import pytest

SCALE = 0.5  # half-resolution robot camera: every Stretch smoke cell still labels, in ~1 s each


@pytest.fixture(scope="session")
def settings():
    from unilm_nav.eval.episodes import EpisodeSettings

    return EpisodeSettings(image_scale=SCALE)


@pytest.fixture(scope="session")
def stretch_specs():
    from unilm_nav.eval.splits import get_split

    return {
        spec.kind + ("-rel" if spec.relational else ""): spec
        for spec in get_split("smoke")
        if spec.robot == "stretch"
    }


@pytest.fixture(scope="session")
def smoke_episodes(stretch_specs, settings):
    """The Stretch smoke episodes by cell: pick, place, place-rel, pick_and_place."""
    from unilm_nav.eval.episodes import regenerate

    return {cell: regenerate(spec, settings) for cell, spec in stretch_specs.items()}
