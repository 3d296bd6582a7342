"""Every ``docs/<name>.md`` the code, the README or the docs point a user to exists (a --help line once
sent users to a docs/backends.md that was never written)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("engine", "eval", "data_gen", "finetune", "checkpoints", "unilm_nav", "docs", "scripts")
REFERENCE = re.compile(r"docs/[A-Za-z0-9_]+\.md")


def _texts():
    yield ROOT / "README.md"
    for folder in SOURCES:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix in (".py", ".md") and path.is_file():
                yield path


def test_every_docs_page_referenced_exists():
    missing = sorted(
        f"{path.relative_to(ROOT)}: {ref}"
        for path in _texts()
        for ref in set(REFERENCE.findall(path.read_text(encoding="utf-8", errors="replace")))
        if not (ROOT / ref).is_file()
    )
    assert not missing, "\n".join(missing)


def test_the_check_finds_a_missing_page(tmp_path):
    text = "see docs/backends.md and docs/usage.md"
    assert [r for r in REFERENCE.findall(text) if not (ROOT / r).is_file()] == ["docs/backends.md"]
