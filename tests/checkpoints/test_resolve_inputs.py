"""A checkpoint folder's own files, refused by name before any loader runs (issue 28)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
from unilm_nav.checkpoints.resolve import CheckpointError, resolve_checkpoint


@pytest.fixture
def copy(tiny_qwen3_vl, tmp_path):
    folder = tmp_path / "checkpoint"
    shutil.copytree(tiny_qwen3_vl, folder)
    return folder


def test_a_checkpoint_without_its_tokenizer_is_refused_naming_the_file(copy):
    resolve_checkpoint(str(copy))  # complete: resolves
    (copy / "tokenizer.json").unlink()
    for name in ("vocab.json", "merges.txt"):
        (copy / name).unlink(missing_ok=True)
    with pytest.raises(CheckpointError, match=rf"{copy / 'tokenizer.json'} is missing .*no tokenizer"):
        resolve_checkpoint(str(copy))
    run = subprocess.run(
        [sys.executable, "-m", "unilm_nav.engine.cli", "generate", "--model", str(copy), "--prompt", "hi"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 2 and "Traceback" not in run.stderr and "tokenizer.json" in run.stderr


@pytest.mark.parametrize(
    "content, problem",
    [(b"\xff\xfe{}", "not UTF-8"), (b"[" * 100_000, "nests too deeply"), (b"{", "not valid JSON")],
)
def test_a_config_that_is_not_json_text_is_named(copy, content, problem):
    (copy / "config.json").write_bytes(content)
    with pytest.raises(CheckpointError, match=rf"{copy / 'config.json'}.*{problem}"):
        resolve_checkpoint(str(copy))


@pytest.mark.parametrize(
    "section, key, value",
    [
        ("text_config", "num_hidden_layers", 100_000),
        ("vision_config", "depth", 0),
        ("text_config", "hidden_size", "big"),
        ("text_config", "vocab_size", True),
    ],
)
def test_model_sizes_a_loader_would_build_for_minutes_are_refused_by_name(copy, section, key, value):
    config = json.loads((copy / "config.json").read_text())
    config.setdefault(section, {})[key] = value
    (copy / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=rf"{copy / 'config.json'}: {section}.{key} is "):
        resolve_checkpoint(str(copy))
