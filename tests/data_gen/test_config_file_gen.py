"""``unilm-nav gen --config FILE.yaml``: a one-scene dataset from a file has the bytes the same flags
write, with the same resolved config; the folder gets ``config.yaml`` beside ``config.json`` and the
file command resumes there; a dotted override beats the file; ``--print-config`` reads back to itself;
a bad file is one line and exit 2 from the console script (docs/config.md)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml
from unilm_nav.engine.cli import main

SCALE = 0.2  # as tests/data_gen/test_dataset.py
FLAGS = ["--scenes", "1", "--seed", "3", "--tasks", "pick", "--image-scale", str(SCALE), "--no-progress"]
VALUES = {"dataset": {"scenes": 1, "seed": 3, "tasks": ["pick"], "render": {"image_scale": SCALE}}}


def _files(out: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(out)): p.read_bytes()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.name != "config.yaml"
    }


def test_a_yaml_config_writes_the_dataset_the_flags_write_and_resumes(tmp_path, capsys):
    assert main(["gen", *FLAGS, "--out", str(tmp_path / "flags")]) == 0
    config = tmp_path / "gen.yaml"
    config.write_text(yaml.safe_dump({**VALUES, "progress": False}))
    assert main(["gen", "--config", str(config), "--out", str(tmp_path / "file")]) == 0
    assert _files(tmp_path / "flags") == _files(tmp_path / "file")
    written = {n: yaml.safe_load((tmp_path / n / "config.yaml").read_text()) for n in ("flags", "file")}
    assert written["flags"].pop("out") != written["file"].pop("out")
    assert written["flags"] == written["file"]
    assert written["file"]["dataset"]["seed"] == 3 and written["file"]["dataset"]["tasks"] == ["pick"]
    # the folder's config.yaml runs the same job again: a resume, nothing redone
    before = _files(tmp_path / "file")
    capsys.readouterr()
    assert main(["gen", "--config", str(tmp_path / "file" / "config.yaml")]) == 0
    assert "0 shards written, 1 already complete" in capsys.readouterr().out
    assert _files(tmp_path / "file") == before
    # a resume the folder refuses (another seed) leaves its config.yaml as it was
    yaml_before = (tmp_path / "file" / "config.yaml").read_text()
    assert main(["gen", "--config", str(tmp_path / "file" / "config.yaml"), "--dataset.seed", "4"]) == 2
    assert "holds a dataset made with seed=3" in capsys.readouterr().err
    assert (tmp_path / "file" / "config.yaml").read_text() == yaml_before


def test_print_config_reads_back_to_itself_and_flags_and_dotted_keys_win(tmp_path, capsys):
    config = tmp_path / "gen.yaml"
    config.write_text(yaml.safe_dump({**VALUES, "workers": 2, "shard": [1, 2]}))
    command = ["gen", "--config", str(config), "--out", "o", "--seed", "9", "--dataset.render.image_scale"]
    assert main([*command, "0.5", "--dataset.approach.num_views", "3", "--print-config"]) == 0
    printed = capsys.readouterr().out
    resolved = yaml.safe_load(printed)
    dataset = resolved["dataset"]
    assert (dataset["seed"], dataset["render"]["image_scale"], dataset["approach"]["num_views"]) == (
        9,
        0.5,
        3,
    )
    assert (resolved["workers"], resolved["shard"], dataset["scenes"], resolved["out"]) == (2, [1, 2], 1, "o")
    back = tmp_path / "printed.yaml"
    back.write_text(printed)
    assert main(["gen", "--config", str(back), "--print-config"]) == 0
    assert capsys.readouterr().out == printed
    # the flags alone resolve to what the same keys in a file resolve to
    assert main(["gen", *FLAGS, "--out", "o", "--print-config"]) == 0
    from_flags = yaml.safe_load(capsys.readouterr().out)
    file = tmp_path / "same.yaml"
    file.write_text(yaml.safe_dump({**VALUES, "progress": False, "out": "o"}))
    assert main(["gen", "--config", str(file), "--print-config"]) == 0
    assert yaml.safe_load(capsys.readouterr().out) == from_flags
    assert not Path("o").exists()


def test_a_bad_gen_config_is_one_line_and_exit_2_from_the_console_script(tmp_path):
    env = dict(os.environ)
    env.pop("UNILM_NAV_DEBUG", None)
    script = Path(sys.executable).with_name("unilm-nav")
    cases = {
        "dataset:\n  scenes: 1\n  sede: 3\n": ("unknown key 'dataset.sede'", "did you mean 'dataset.seed'"),
        "dataset:\n  scenes: 1\nworkers: two\n": ("workers: expected int, got 'two'",),
        "dataset:\n  scenes: 1\n  families: [spaceship]\n": ("spaceship", "dataset.families"),
        "dataset:\n  scenes: 1\n  render: {image_scale: 1.0e-9}\n": ("dataset.render.image_scale",),
        "dataset:\n  scenes: 1\n  labels: {arm_clearance: null}\n": ("cannot be set", "--no-arm-check"),
    }
    for text, named in cases.items():
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        done = subprocess.run(
            [str(script), "gen", "--config", str(path), "--out", str(tmp_path / "d")],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith("unilm-nav gen: ") and str(path) in lines[0], lines[0]
        for part in named:
            assert part in lines[0], (part, lines[0])
        assert not (tmp_path / "d").exists()
