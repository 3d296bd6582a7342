"""The packages import one way only: each from the layers below it, never from its own level's
neighbours or from above, and nothing installed from ``lab/``.

Why a test: an upward import (the registry reaching into the engine, data generation into the
benchmark) makes every lower layer load the upper one and ties its changes to theirs; the layers
are ``unilm_nav.errors`` / ``unilm_nav.registry`` < ``checkpoints`` < ``engine`` < ``data_gen`` < ``finetune`` | ``eval``.
Every import counts, also those inside functions (the lazy ones that keep start-up fast).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"errors": 0, "registry": 0, "checkpoints": 1, "engine": 2, "data_gen": 3, "finetune": 4, "eval": 4}
PACKAGES = ("checkpoints", "engine", "data_gen", "finetune", "eval", "unilm_nav")


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """``(line, dotted module)`` for every import in ``path``, relative ones made absolute."""
    package = list(path.relative_to(ROOT).with_suffix("").parts)
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level]
                found.append((node.lineno, ".".join(base + ([node.module] if node.module else []))))
            elif node.module:
                found.append((node.lineno, node.module))
    return found


def part_of(module: str) -> str | None:
    """The layer a module belongs to (``unilm_nav.engine.x`` and ``engine.x`` -> ``engine``), if ours."""
    parts = module.split(".")
    if parts[0] == "unilm_nav":
        parts = parts[1:] or ["unilm_nav"]
    if parts[0] == "lab":
        return "lab"
    return parts[0] if parts[0] in LAYERS else None


def violations(package: str) -> list[str]:
    own = (
        "errors" if package == "unilm_nav" else package
    )  # unilm_nav/errors.py and registry.py: the lowest layer
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, module in imported_modules(path):
            target = part_of(module)
            if target is None or target == own:
                continue
            if (
                target == "lab"
                or (own == "errors" and target not in ("errors", "registry"))
                or (own != "errors" and LAYERS[target] >= LAYERS[own])
            ):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module} ({own} -> {target})")
    return bad


@pytest.mark.parametrize("package", PACKAGES)
def test_no_package_imports_upward_sideways_or_from_lab(package):
    # unilm_nav/__init__.py names the public API: it may point at any part (lazily), nothing else there may
    found = [v for v in violations(package) if not v.startswith("unilm_nav/__init__.py")]
    assert found == [], "\n".join(found)


def test_the_checker_sees_an_upward_import(tmp_path, monkeypatch):
    """A planted upward import (the registry reaching into the engine, inside a function) is caught."""
    import tests.test_layers as layers

    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "bad.py").write_text(
        "def f():\n    from unilm_nav.engine.types import Request\n"
    )
    (tmp_path / "checkpoints" / "fine.py").write_text("from .sampling import SamplingParams\n")
    monkeypatch.setattr(layers, "ROOT", tmp_path)
    assert layers.violations("checkpoints") == [
        "checkpoints/bad.py:2 imports unilm_nav.engine.types (checkpoints -> engine)"
    ]
