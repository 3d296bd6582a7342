"""``unilm-nav eval --config FILE.yaml``: the oracle on two smoke episodes from a file scores what the
same flags score, with the same resolved config; the run folder gets ``config.yaml`` beside
``config.json``, the file command resumes there, a refused start leaves it alone, and
``--print-config`` reads back to itself (docs/config.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import yaml
from unilm_nav.engine.cli import main

SCALE = "0.5"  # half-resolution robot camera, as the other benchmark tests


def _scored(metrics_file) -> dict:
    return {k: v for k, v in json.loads(metrics_file.read_text()).items() if k != "latency_s"}


def test_a_yaml_config_scores_the_oracle_as_the_flags_do_and_resumes(tmp_path, capsys):
    flags = ["--baseline", "oracle", "--split", "smoke", "--episodes", "2", "--batch", "2"]
    flags += ["--image-scale", SCALE, "--no-progress"]
    assert main(["eval", *flags, "--out", str(tmp_path / "flags")]) == 0
    values = {
        "method": {"baseline": "oracle"},
        "split": "smoke",
        "episodes": 2,
        "batch": 2,
        "settings": {"image_scale": float(SCALE)},
        "progress": False,
    }
    config = tmp_path / "eval.yaml"
    config.write_text(yaml.safe_dump(values))
    file_run = ["eval", "--config", str(config), "--out", str(tmp_path / "file")]
    assert main(file_run) == 0
    assert "config.yaml" in capsys.readouterr().out
    assert _scored(tmp_path / "flags" / "metrics.json") == _scored(tmp_path / "file" / "metrics.json")
    saved = {name: json.loads((tmp_path / name / "config.json").read_text()) for name in ("flags", "file")}
    assert saved["flags"]["resolved"] == saved["file"]["resolved"]
    written = {
        name: yaml.safe_load((tmp_path / name / "config.yaml").read_text()) for name in ("flags", "file")
    }
    assert written["flags"].pop("out") != written["file"].pop("out")
    assert written["flags"] == written["file"]
    assert written["file"]["method"]["baseline"] == "oracle" and written["file"]["shard"] == [0, 1]
    # the folder's config.yaml runs the same run again: a resume, nothing redone
    again = ["eval", "--config", str(tmp_path / "file" / "config.yaml")]
    assert main(again) == 0
    assert len((tmp_path / "file" / "predictions.jsonl").read_text().splitlines()) == 2
    before = (tmp_path / "file" / "config.yaml").read_text()
    # a start the folder refuses (another method) leaves its config.yaml as it was
    assert main([*again, "--method.baseline", "random"]) == 2
    assert "holds a run of 'oracle'" in capsys.readouterr().err
    assert (tmp_path / "file" / "config.yaml").read_text() == before


def test_print_config_reads_back_to_itself_and_flags_win_over_the_file(tmp_path, capsys):
    config = tmp_path / "eval.yaml"
    config.write_text(yaml.safe_dump({"method": {"baseline": "heuristic"}, "episodes": 3, "workers": 2}))
    assert main(["eval", "--config", str(config), "--out", "o", "--episodes", "1", "--print-config"]) == 0
    printed = capsys.readouterr().out
    resolved = yaml.safe_load(printed)
    assert (resolved["episodes"], resolved["workers"], resolved["method"]["baseline"]) == (1, 2, "heuristic")
    back = tmp_path / "printed.yaml"
    back.write_text(printed)
    assert main(["eval", "--config", str(back), "--print-config"]) == 0
    assert capsys.readouterr().out == printed


def test_a_bad_eval_config_is_one_line_and_exit_2_from_the_console_script(tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    cases = {
        "method:\n  basline: oracle\n": ("unknown key 'method.basline'", "did you mean 'method.baseline'"),
        "method:\n  baseline: oracel\n": ("unknown baseline 'oracel'", ": method.baseline)"),
        "workers: two\n": ("workers: expected int, got 'two'",),
        "recommended: {}\n": ("'recommended' cannot be set in a config file",),
    }
    for text, named in cases.items():
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "unilm_nav.engine.cli",
                "eval",
                "--config",
                str(path),
                "--out",
                str(tmp_path / "r"),
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith("unilm-nav eval: ") and str(path) in lines[0], lines[0]
        for part in named:
            assert part in lines[0], (part, lines[0])
        assert not (tmp_path / "r").exists()
