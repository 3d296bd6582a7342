"""Bad inputs to ``gen`` and ``episode``, run as a user runs them (issue 28).

Each case was a traceback (``ValueError`` / ``KeyError`` / ``FileExistsError``) or silently accepted
(``--image-scale 1e-9``: 0 records, exit 0); now it is exit status 2, no traceback, and a last stderr
line naming the flag or field.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from unilm_nav.data_gen.config import DatasetConfig, GenConfig, GenConfigError

from unilm_nav.errors import UserError


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "unilm_nav.engine.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def _refused(result: subprocess.CompletedProcess, *named: str, one_line: bool = False) -> str:
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    lines = [
        line for line in result.stderr.strip().splitlines() if "it/s]" not in line and "scene/s" not in line
    ]
    if one_line:
        assert len(lines) == 1, lines
    for name in named:
        assert name in lines[-1], (name, lines[-1])
    return lines[-1]


@pytest.mark.parametrize(
    "flag, value",
    [
        ("--scenes", "0"),
        ("--scenes", "-1"),
        ("--seed", "-1"),
        ("--workers", "0"),
        ("--workers", "-2"),
        ("--shard-size", "0"),
        ("--image-scale", "1e-9"),  # was 8-pixel images, 0 records and exit 0
        ("--image-scale", "0"),
        ("--image-scale", "nan"),
        ("--image-scale", "1.5"),
    ],
)
def test_gen_refuses_bad_numbers_at_parse_time(tmp_path, flag, value):
    args = {"--out": str(tmp_path / "d"), "--scenes": "1", flag: value}
    line = _refused(_cli("gen", *[item for pair in args.items() for item in pair]), flag)
    assert line.startswith(f"unilm-nav gen: error: argument {flag}:")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("flag, value", [("--index", "-1"), ("--seed", "-1"), ("--image-scale", "1e-9")])
def test_episode_refuses_bad_numbers_at_parse_time(tmp_path, flag, value):
    line = _refused(_cli("episode", "--out", str(tmp_path / "e"), flag, value), flag)
    assert line.startswith(f"unilm-nav episode: error: argument {flag}:")


@pytest.mark.parametrize("command", ["gen", "episode"])
@pytest.mark.parametrize("inside", [False, True])
def test_out_that_is_a_file_is_refused(tmp_path, command, inside):
    """Was a ``FileExistsError`` / ``NotADirectoryError`` traceback once the work had begun."""
    (tmp_path / "a-file").write_text("")
    out = tmp_path / "a-file" / "x" if inside else tmp_path / "a-file"
    extra = ["--scenes", "1"] if command == "gen" else ["--index", "0"]
    _refused(_cli(command, "--out", str(out), *extra), "--out", "a file, not a folder")


@pytest.mark.parametrize("command, flag", [("gen", "--families"), ("episode", "--family")])
def test_unknown_scene_family_is_one_line_listing_the_valid_ones(tmp_path, command, flag):
    """Was a ``KeyError`` traceback from the family registry."""
    extra = ["--scenes", "1"] if command == "gen" else ["--index", "0"]
    line = _refused(
        _cli(command, "--out", str(tmp_path / "d"), flag, "bogus", *extra),
        "'bogus'",
        "kitchen",
        one_line=True,
    )
    assert line.startswith(f"unilm-nav {command}: unknown scene family")


def test_gen_that_labels_nothing_fails_and_says_so_again_on_rerun(tmp_path):
    """At scale 0.1 both episodes of scene 0 are rejected: a dataset of 0 records is an error, not exit 0."""
    out = tmp_path / "tiny"
    command = ["gen", "--out", str(out), "--scenes", "1", "--image-scale", "0.1", "--no-progress"]
    first = _refused(_cli(*command), f"--out {out}", "no records", "--image-scale 0.1", one_line=True)
    assert "rejected {" in first
    _refused(_cli(*command), "no records", "earlier run", one_line=True)


def test_config_errors_are_user_errors_and_still_value_errors():
    """The dataclasses' refusals are ``UserError``s (one line from the console script) and stay ValueErrors."""
    with pytest.raises(GenConfigError, match="scenes >= 1") as info:
        DatasetConfig(scenes=0)
    assert isinstance(info.value, UserError) and isinstance(info.value, ValueError)
    with pytest.raises(GenConfigError, match="unknown scene family 'nope'"):
        DatasetConfig(scenes=1, families=("nope",))
    with pytest.raises(GenConfigError, match="--workers"):
        GenConfig(dataset=DatasetConfig(scenes=1), out="x", workers=0)
