"""``unilm-nav run --config FILE.yaml``: the synthetic episode on the replay backend from a file gives
the result the same flags give, with the same resolved config; ``--out`` gets ``config.yaml`` beside
``config.json``, which runs the same run again; a dotted override beats the file; ``--print-config``
reads back to itself; a bad file is one line and exit 2 from the console script (docs/config.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import yaml
from unilm_nav.engine.cli import main
from unilm_nav.engine.episode import save_episode
from unilm_nav.engine.synthetic_episode import make_episode

ANSWERS = [
    {"_meta": {"grammar": "qwen3-vl"}},
    {"stage": "view_selection", "text": '{"ID": 3}'},
    {"stage": "affordance", "text": '[{"point_2d": [500, 600], "label": "cup"}]'},
    {"stage": "base_pose", "text": '{"x": 0.3, "y": -0.6, "theta": 0.2, "arm_reach": 0.5, "arm_lift": 0.9}'},
]


def _inputs(tmp_path: Path) -> tuple[Path, Path]:
    folder = save_episode(make_episode("stretch", "pick"), tmp_path / "episode")
    answers = tmp_path / "answers.jsonl"
    answers.write_text("".join(json.dumps(row) + "\n" for row in ANSWERS))
    return folder, answers


def _without_timings(value):
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if "latency" not in k and "seconds" not in k}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _result(out: Path) -> dict:
    return _without_timings(json.loads((out / "result.json").read_text()))


def test_a_yaml_config_runs_the_episode_as_the_flags_do(tmp_path, capsys):
    folder, answers = _inputs(tmp_path)
    flags = ["--backend", "replay", "--answers", str(answers), "--no-picture", "--quiet"]
    assert main(["run", str(folder), *flags, "--out", str(tmp_path / "flags")]) == 0
    values = {
        "episode_dir": str(folder),
        "backend": "replay",
        "answers": str(answers),
        "picture": False,
        "quiet": True,
    }
    config = tmp_path / "run.yaml"
    config.write_text(yaml.safe_dump(values))
    assert main(["run", "--config", str(config), "--out", str(tmp_path / "file")]) == 0
    assert _result(tmp_path / "flags") == _result(tmp_path / "file")
    assert _result(tmp_path / "file")["status"] == "ok"
    saved = {n: json.loads((tmp_path / n / "config.json").read_text()) for n in ("flags", "file")}
    assert saved["flags"]["run"].pop("out") != saved["file"]["run"].pop("out")
    assert saved["flags"] == saved["file"]
    written = {n: yaml.safe_load((tmp_path / n / "config.yaml").read_text()) for n in ("flags", "file")}
    assert written["flags"].pop("out") != written["file"].pop("out")
    assert written["flags"] == written["file"]
    assert written["file"]["backend"] == "replay" and written["file"]["client"]["base_url"] is None
    # the folder's config.yaml runs the same run again
    (tmp_path / "file" / "result.json").unlink()
    assert main(["run", "--config", str(tmp_path / "file" / "config.yaml")]) == 0
    assert _result(tmp_path / "file") == _result(tmp_path / "flags")
    capsys.readouterr()


def test_flags_and_dotted_keys_win_and_print_config_reads_back(tmp_path, capsys):
    config = tmp_path / "run.yaml"
    values = {"episode_dir": "E", "device": "cpu", "out": "x", "quiet": True, "backend": "openai"}
    config.write_text(yaml.safe_dump({**values, "client": {"base_url": "http://a:1", "max_retries": 2}}))
    command = ["run", "--config", str(config), "--out", "o", "--client.max_retries", "5", "--print-config"]
    assert main(command) == 0
    printed = capsys.readouterr().out
    resolved = yaml.safe_load(printed)
    assert (resolved["out"], resolved["device"], resolved["client"]["max_retries"]) == ("o", "cpu", 5)
    assert (resolved["episode_dir"], resolved["quiet"], resolved["model"]) == ("E", True, "")
    back = tmp_path / "printed.yaml"
    back.write_text(printed)
    assert main(["run", "--config", str(back), "--print-config"]) == 0
    assert capsys.readouterr().out == printed
    # the old flags alone resolve to what the same keys in a file resolve to
    flags = ["E", "--device", "cpu", "--out", "o", "--quiet", "--backend", "openai"]
    assert main(["run", *flags, "--base-url", "http://a:1", "--max-retries", "5", "--print-config"]) == 0
    assert capsys.readouterr().out == printed
    # a flag and a dotted key that disagree are refused
    assert main(["run", "--config", str(config), "--max-retries", "4", "--client.max_retries", "5"]) == 2
    assert "give one" in capsys.readouterr().err
    assert not Path("o").exists()


def test_a_bad_run_config_is_one_line_and_exit_2_from_the_console_script(tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    env.pop("UNILM_NAV_DEBUG", None)
    script = Path(sys.executable).with_name("unilm-nav")
    cases = {
        "episode_dir: E\nbackedn: replay\n": ("unknown key 'backedn'", "did you mean 'backend'"),
        "episode_dir: E\nclient: {max_retries: many}\n": ("client.max_retries: expected",),
        "episode_dir: E\nclient: 3\n": ("'client' is a section",),
    }
    for text, named in cases.items():
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        done = subprocess.run(
            [str(script), "run", "--config", str(path), "--out", str(tmp_path / "r")],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith("unilm-nav run: ") and str(path) in lines[0], lines[0]
        for part in named:
            assert part in lines[0], (part, lines[0])
        assert not (tmp_path / "r").exists()
