"""Bad inputs to ``parse``, ``generate``, ``bench engine`` and ``checkpoints``, run as a user runs them.

Each case was a traceback or silently accepted before issue 28; now it is exit status 2, no
traceback, and a last stderr line that names the flag or file. Flag values are refused by argparse
(its usage line, then ``error: argument --flag: ...``); files and stdin by a ``UserError`` (one line).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image


def _cli(*args: str, stdin: bytes = b"") -> subprocess.CompletedProcess:
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "unilm_nav.engine.cli", *args],
        input=stdin,
        capture_output=True,
        env=env,
        timeout=300,
    )


def _refused(result: subprocess.CompletedProcess, *named: str, one_line: bool = False) -> str:
    """Assert the clean refusal; returns the last stderr line."""
    err = result.stderr.decode("utf-8", "replace")
    assert result.returncode == 2, (result.returncode, err)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    if one_line:
        assert len(lines) == 1, lines
    for name in named:
        assert name in lines[-1], (name, lines[-1])
    return lines[-1]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("bad-inputs")
    (folder / "not-utf8.json").write_bytes(b'{"type": \xff}')
    (folder / "broken.json").write_text("{bad")
    (folder / "list.json").write_text("[1, 2]")
    (folder / "not-an-image.png").write_text("hello")
    (folder / "a-file").write_text("")
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(folder / "ok.png")
    return folder


# --- parse -------------------------------------------------------------------------------------------

PARSE = ["parse", "--format", "qwen3-vl", "--width", "640", "--height", "480"]


@pytest.mark.parametrize(
    "flags, flag",
    [
        (["--width", "0", "--height", "10"], "--width"),
        (["--width", "10", "--height", "-5"], "--height"),
        (
            ["--width", "10", "--height", "10", "--resized-width", "0", "--resized-height", "5"],
            "--resized-width",
        ),
        (["--num-views", "0"], "--num-views"),
        (["--width", "ten", "--height", "10"], "--width"),
    ],
)
def test_parse_refuses_bad_sizes_at_parse_time(flags, flag):
    line = _refused(_cli("parse", "--format", "qwen3-vl", *flags, stdin=b"[(1, 2)]"), flag)
    assert "unilm-nav parse: error: argument" in line


def test_parse_refuses_stdin_that_is_not_utf8():
    """Was parsed as text: Python's stdin turned the bytes into lone surrogates."""
    line = _refused(_cli(*PARSE, stdin=b"\xff\xfe[(500, 500)]"), "stdin", "not UTF-8", "0xff", one_line=True)
    assert json.loads(line)["error"] == "CommandInputError"


def test_parse_of_a_megabyte_answer_fails_short():
    """Was 4-5 s and the whole megabyte echoed into the error."""
    result = _cli(*PARSE, stdin=b'"' * 1_000_000)
    line = _refused(result, "MAX_ANSWER_CHARS", one_line=True)
    payload = json.loads(line)
    assert payload["raw_length"] == 1_000_000 and len(line) < 1000


# --- generate ----------------------------------------------------------------------------------------

GENERATE = ["generate", "--model", "unused-model", "--prompt", "hi"]


@pytest.mark.parametrize(
    "flag, value",
    [
        ("--temperature", "-1"),  # was accepted: sampled with a negative temperature
        ("--temperature", "nan"),  # was a transformers ValueError traceback
        ("--max-new-tokens", "0"),  # was a transformers ValueError traceback
        ("--max-new-tokens", "-3"),
        ("--backend", "bogus"),  # was a KeyError traceback from the registry lookup
        ("--device", "bogus"),  # was a torch RuntimeError traceback
    ],
)
def test_generate_refuses_bad_flags_at_parse_time(flag, value):
    line = _refused(_cli(*GENERATE, flag, value), flag)
    assert line.startswith("unilm-nav generate: error: argument") and value in line


@pytest.mark.parametrize(
    "flag, name, says",
    [
        ("--image", "missing.png", "no such file"),  # was exit 1 (SystemExit)
        ("--image", "not-an-image.png", "not a readable image"),
        ("--schema", "missing.json", "no such file"),
        ("--schema", "broken.json", "not valid JSON"),
        ("--schema", "not-utf8.json", "not UTF-8"),  # was a UnicodeDecodeError traceback
        ("--schema", "list.json", "a JSON schema is a JSON object"),  # was an xgrammar ValueError traceback
    ],
)
def test_generate_refuses_bad_files_before_loading_a_model(files, flag, name, says):
    path = str(files / name)
    _refused(_cli(*GENERATE, flag, path), f"unilm-nav generate: {flag} {path}", says, one_line=True)


# --- bench engine ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "flag, value",
    [
        ("--requests", "0"),  # was: max() arg is an empty sequence
        ("--batch-size", "0"),  # was an IndexError
        ("--image-width", "0"),  # was a ZeroDivisionError
        ("--image-height", "-4"),
        ("--repeats", "0"),  # was an UnboundLocalError
        ("--max-new-tokens", "0"),
        ("--seed", "-1"),
    ],
)
def test_bench_engine_refuses_bad_numbers_before_loading_a_model(flag, value):
    line = _refused(_cli("bench", "engine", "--model", "unused-model", flag, value), flag, one_line=True)
    assert line.startswith("unilm-nav bench: ")


# --- checkpoints -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "flags, named",
    [
        (["--arch", "qwen3_vl", "--out", "{files}/a-file"], "--out"),  # was a FileExistsError traceback
        (["--arch", "qwen3_vl", "--out", "{files}/a-file/inside"], "--out"),
        (["--like", "{files}/a-file", "--out", "{files}/t"], "--like"),  # was a NotADirectoryError traceback
        (["--like", "{files}/missing", "--out", "{files}/t"], "--like"),
    ],
)
def test_make_tiny_refuses_files_where_folders_belong(files, flags, named):
    args = [flag.format(files=files) for flag in flags]
    _refused(_cli("checkpoints", "make-tiny", *args), f"make-tiny: {named}", one_line=True)
    assert not (files / "t").exists()
