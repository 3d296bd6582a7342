"""``unilm-nav demo --config FILE.yaml``: the oracle on a smoke episode from a file gives the result the
same flags give, with the same resolved config; ``--out`` gets ``config.yaml`` beside ``result.json``;
a dotted override beats the file; ``--print-config`` reads back to itself; a bad file is one line and
exit 2 from the console script (docs/config.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import yaml
from unilm_nav.engine.cli import main

SCALE = 0.5  # half-resolution robot camera, as tests/eval/test_demo.py


def _result(out: Path) -> dict:
    record = json.loads((out / "result.json").read_text())
    record.pop("seconds")
    assert Path(record["config"].pop("out")) == out
    return record


def test_a_yaml_config_runs_the_demo_as_the_flags_do(tmp_path):
    flags = ["--baseline", "oracle", "--episode", "1", "--image-scale", str(SCALE), "--quiet"]
    assert main(["demo", *flags, "--out", str(tmp_path / "flags")]) == 0
    config = tmp_path / "demo.yaml"
    config.write_text(
        yaml.safe_dump({"baseline": "oracle", "episode": 1, "image_scale": SCALE, "quiet": True})
    )
    assert main(["demo", "--config", str(config), "--out", str(tmp_path / "file")]) == 0
    assert _result(tmp_path / "flags") == _result(tmp_path / "file")
    written = {n: yaml.safe_load((tmp_path / n / "config.yaml").read_text()) for n in ("flags", "file")}
    assert written["flags"].pop("out") != written["file"].pop("out")
    assert written["flags"] == written["file"]
    assert (written["file"]["baseline"], written["file"]["episode"]) == ("oracle", 1)


def test_flags_and_dotted_keys_win_and_print_config_reads_back(tmp_path, capsys):
    config = tmp_path / "demo.yaml"
    config.write_text(
        yaml.safe_dump(
            {"backend": "openai", "split": "val", "episode": 5, "client": {"base_url": "http://a:1"}}
        )
    )
    command = ["demo", "--config", str(config), "--episode", "2", "--client.max_in_flight", "3"]
    assert main([*command, "--print-config"]) == 0
    printed = capsys.readouterr().out
    resolved = yaml.safe_load(printed)
    assert (resolved["split"], resolved["episode"], resolved["model"]) == ("val", 2, "")
    assert resolved["client"] == {
        "base_url": "http://a:1",
        "api_key_env": None,
        "request_timeout_s": None,
        "max_retries": None,
        "max_in_flight": 3,
    }
    back = tmp_path / "printed.yaml"
    back.write_text(printed)
    assert main(["demo", "--config", str(back), "--print-config"]) == 0
    assert capsys.readouterr().out == printed
    # the old flags alone resolve to what the same keys in a file resolve to
    flags = ["--backend", "openai", "--split", "val", "--episode", "2", "--base-url", "http://a:1"]
    assert main(["demo", *flags, "--max-in-flight", "3", "--print-config"]) == 0
    assert capsys.readouterr().out == printed


def test_a_bad_demo_config_is_one_line_and_exit_2_from_the_console_script(tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    script = Path(sys.executable).with_name("unilm-nav")
    cases = {
        "baseline: oracle\nepisod: 3\n": ("unknown key 'episod'", "did you mean 'episode'"),
        "baseline: oracle\nepisode: 99\n": ("split 'smoke' has 8 episodes", ": episode)"),
        "baseline: oracle\nsplit: smok\n": ("did you mean 'smoke'", ": split)"),
        "baseline: oracle\nmodel: x\n": ("not both",),
        "baseline: oracle\nimage_scale: big\n": ("image_scale: expected float",),
    }
    for text, named in cases.items():
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        done = subprocess.run(
            [str(script), "demo", "--config", str(path), "--out", str(tmp_path / "d")],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith("unilm-nav demo: ") and str(path) in lines[0], lines[0]
        for part in named:
            assert part in lines[0], (part, lines[0])
        assert not (tmp_path / "d").exists()
