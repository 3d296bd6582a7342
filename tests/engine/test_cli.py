"""The ``unilm-nav`` console script, called as users call it."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
from PIL import Image
from unilm_nav.engine.cli import main


def _cli(*args, stdin: str = ""):
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    return subprocess.run(
        [sys.executable, "-m", "unilm_nav.engine.cli", *args],
        input=stdin,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def test_importing_the_engine_loads_no_heavy_library():
    code = (
        "import sys, unilm_nav.engine, unilm_nav.engine.backends, unilm_nav.engine.formats, unilm_nav.checkpoints.registry;"
        "heavy = [m for m in ('torch', 'transformers', 'vllm', 'mujoco') if m in sys.modules];"
        "print(','.join(heavy))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ""


def test_parse_prints_pixels_and_fails_with_a_typed_error():
    ok = _cli(
        "parse",
        "--format",
        "qwen3-vl",
        "--width",
        "480",
        "--height",
        "640",
        stdin='```json\n[{"point_2d": [500, 250], "label": "cup"}]\n```',
    )
    assert ok.returncode == 0, ok.stderr
    result = json.loads(ok.stdout)
    assert result["points"] == [[240.0, 160.0]]
    bad = _cli("parse", "--format", "view-id", "--num-views", "5", stdin="I cannot tell.")
    assert bad.returncode != 0
    assert "FormatParseError" in bad.stderr or "reason" in bad.stderr


def test_checkpoints_list_and_make_tiny_and_generate(tmp_path, capsys):
    assert main(["checkpoints", "list"]) == 0
    listing = capsys.readouterr().out
    assert "qwen3-vl-8b-thinking" in listing and "robobrain2.5-4b" in listing
    out = tmp_path / "tiny"
    assert main(["checkpoints", "make-tiny", "--arch", "qwen3_vl", "--out", str(out), "--seed", "3"]) == 0
    assert (out / "model.safetensors").exists() and (out / "tokenizer.json").exists()
    image = tmp_path / "view.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (120, 90, 3), dtype=np.uint8)).save(image)
    schema = tmp_path / "schema.json"
    schema.write_text(
        json.dumps(
            {
                "type": "object",
                "properties": {"ID": {"enum": [0, 1, 2]}},
                "required": ["ID"],
                "additionalProperties": False,
            }
        )
    )
    capsys.readouterr()
    main(
        [
            "generate",
            "--model",
            str(out),
            "--image",
            str(image),
            "--prompt",
            "Which view?",
            "--schema",
            str(schema),
        ]
    )
    assert json.loads(capsys.readouterr().out.strip())["ID"] in (0, 1, 2)


def test_a_missing_checkpoint_or_episode_is_one_line_and_exit_2(tmp_path, capsys):
    from unilm_nav.engine.cli import main

    assert main(["generate", "--model", str(tmp_path / "no-model"), "--prompt", "hi"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err
        == f"unilm-nav generate: {tmp_path / 'no-model'}: no such directory (a checkpoint is a directory, "
        "a registry name or a Hugging Face id such as Qwen/Qwen3-VL-4B-Instruct)"
    )
    assert main(["run", str(tmp_path), "--backend", "replay", "--answers", str(tmp_path / "a.jsonl")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("unilm-nav run: ") and "episode.json" in err[0]


def test_a_user_error_from_any_command_is_one_line_and_debug_shows_the_traceback(tmp_path):
    # `run` on a folder that is no episode: the EpisodeError names the file, exit status 2, no traceback
    missing = tmp_path / "not-an-episode"
    missing.mkdir()
    plain = _cli("run", str(missing), "--backend", "replay", "--answers", str(tmp_path / "a.jsonl"))
    assert plain.returncode == 2, plain.stderr
    assert "Traceback" not in plain.stderr
    assert len(plain.stderr.strip().splitlines()) == 1
    assert plain.stderr.startswith("unilm-nav run: ")
    debug = _cli(
        "run", str(missing), "--backend", "replay", "--answers", str(tmp_path / "a.jsonl"), "--debug"
    )
    assert debug.returncode == 1 and "Traceback" in debug.stderr
    assert plain.stderr.strip().splitlines()[0].removeprefix("unilm-nav run: ") in debug.stderr


def test_version_is_the_installed_distributions():
    from importlib.metadata import version

    shown = _cli("--version")
    assert shown.returncode == 0 and shown.stdout.strip() == f"unilm-nav {version('unilm-nav')}"
