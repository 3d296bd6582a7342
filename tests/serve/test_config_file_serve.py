"""``unilm-nav serve --config FILE.yaml``: a file resolves to the ``ServeConfig`` the same flags give; a
flag and a dotted override beat the file, a flag left out does not; ``--print-config`` reads back to
itself; a bad file is one line and exit 2 from the console script (docs/config.md). Starting the
server itself is ``test_serve_command.py``'s."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from unilm_nav.engine.cli import build_parser, main
from unilm_nav.engine.serve.command import config_from_args
from unilm_nav.engine.serve.config import MiB, ServeConfig


def _config(*argv: str) -> ServeConfig:
    return config_from_args(build_parser().parse_args(["serve", *argv]))


def test_a_yaml_config_resolves_to_what_the_flags_give(tmp_path):
    flags = _config("--backend", "replay", "--answers", "a.jsonl", "--port", "0", "--max-request-mb", "2")
    config = tmp_path / "serve.yaml"
    values = {"backend": "replay", "answers": "a.jsonl", "port": 0, "max_request_bytes": 2 * MiB}
    config.write_text(yaml.safe_dump(values))
    assert _config("--config", str(config)) == flags
    assert flags.model == "unilm-nav-tiny" and flags.host == "127.0.0.1"  # the flags' defaults
    # a flag given wins over the file; one left out (its default) does not
    assert _config("--config", str(config), "--port", "9000").port == 9000
    assert _config("--config", str(config), "--max-queue", "5").max_request_bytes == 2 * MiB


def test_print_config_reads_back_to_itself_and_dotted_keys_win(tmp_path, capsys):
    config = tmp_path / "serve.yaml"
    config.write_text(yaml.safe_dump({"host": "0.0.0.0", "max_images": 4, "preset": "no_view_selection"}))
    assert main(["serve", "--config", str(config), "--max-images", "6", "--print-config"]) == 0
    printed = capsys.readouterr().out
    resolved = yaml.safe_load(printed)
    assert (resolved["host"], resolved["max_images"], resolved["preset"]) == (
        "0.0.0.0",
        6,
        "no_view_selection",
    )
    back = tmp_path / "printed.yaml"
    back.write_text(printed)
    assert main(["serve", "--config", str(back), "--print-config"]) == 0
    assert capsys.readouterr().out == printed
    # serve has no section: every key has its flag, so a dotted key is one of a file's sections only
    with pytest.raises(SystemExit) as stopped:
        main(["serve", "--config", str(config), "--max.images", "6"])
    assert stopped.value.code == 2
    assert "unknown config key --max.images" in capsys.readouterr().err


def test_a_bad_serve_config_is_one_line_and_exit_2_from_the_console_script(tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    script = Path(sys.executable).with_name("unilm-nav")
    cases = {
        "prot: 80\n": ("unknown key 'prot'", "did you mean 'port'"),
        "max_request_mb: 3\n": (
            "unknown key 'max_request_mb'",
            "'max_request_bytes' (the key of --max-request-mb)",
        ),
        "port: 70000\n": ("ServeConfig.port must be in [0, 65535]", ": port)"),
        "max_queue: lots\n": ("max_queue: expected int, got 'lots'",),
        "port: !!python/object/apply:os.system ['true']\n": ("tag", "refused"),
    }
    for text, named in cases.items():
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        done = subprocess.run(
            [str(script), "serve", "--config", str(path), "--backend", "replay"],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith("unilm-nav serve: ") and str(path) in lines[0], lines[0]
        for part in named:
            assert part in lines[0], (part, lines[0])
