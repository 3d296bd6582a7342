"""One rule for presets, backends and stage models across ``demo``, ``run`` and ``eval``
(``engine.recommended.resolve_method_settings``), and run folders written only once the configuration
has loaded: a wrong model name leaves nothing behind, and the corrected command runs into the same
``--out``; a folder written before the rule still resumes with the settings it was run with."""

from __future__ import annotations

import json
import shutil

import pytest
from unilm_nav.engine.cli import build_parser, main
from unilm_nav.engine.episode import save_episode
from unilm_nav.engine.run_command import run_config
from unilm_nav.engine.synthetic_episode import make_episode
from unilm_nav.eval.cli import eval_config
from unilm_nav.eval.demo import demo_config

EVAL = ["--split", "smoke", "--episodes", "1", "--image-scale", "0.5", "--no-progress", "--device", "cpu"]


def _recommending(tmp_path, source: str, block: dict) -> str:
    """A copy of the tiny checkpoint whose unilm_nav.json recommends ``block``."""
    copy = tmp_path / "recommending"
    shutil.copytree(source, copy)
    (copy / "unilm_nav.json").write_text(json.dumps({"grammar": "qwen3-vl", "recommended": block}))
    return str(copy)


def _three_commands(model: str, flags: list[str], tmp_path) -> dict:
    """(preset, backend, stage models, recommended fields) as each command resolves them from its flags."""
    parse = build_parser().parse_args
    # each command's own config builder, as its handler calls it (flags left out are None there, so a
    # --config file can set them; the builders apply the defaults)
    demo = demo_config(parse(["demo", "--model", model, *flags]))
    run = run_config(parse(["run", str(tmp_path), "--model", model, *flags]))
    cfg = eval_config(parse(["eval", "--model", model, "--out", str(tmp_path / "e"), *flags]))
    ran = {
        "demo": (demo.method_config(), demo.settings().taken),
        "eval": (cfg.method, tuple(cfg.recommended["recommended_fields"])),
    }
    got = {name: (m.preset, m.backend, m.stage_models, taken) for name, (m, taken) in ran.items()}
    s = run.settings()
    got["run"] = (s.preset, s.backend, s.stage_models, s.taken)
    return got


@pytest.mark.parametrize(
    "flags, expected",
    [
        (
            [],
            ("affordance_zoom_pick", "transformers-pointer", "STAGES", ("preset", "backend", "stage_models")),
        ),
        (["--preset", "default"], ("default", "transformers-pointer", "STAGES", ("backend", "stage_models"))),
        (
            ["--backend", "transformers"],
            ("affordance_zoom_pick", "transformers", "STAGES", ("preset", "stage_models")),
        ),
        (
            ["--stage-model", "affordance=unilm-nav-tiny-base"],
            ("affordance_zoom_pick", "transformers-pointer", "BASE", ("preset", "backend")),
        ),
        (["--no-recommended"], ("default", "transformers", (), ())),
        (
            ["--no-recommended", "--preset", "no_view_selection"],
            ("no_view_selection", "transformers", (), ()),
        ),
    ],
)
def test_demo_run_and_eval_resolve_the_same_settings(tmp_path, tiny_qwen3_vl, flags, expected):
    model = _recommending(
        tmp_path,
        tiny_qwen3_vl,
        {
            "preset": "affordance_zoom_pick",
            "backend": "transformers-pointer",
            "stage_models": {"affordance": tiny_qwen3_vl},
        },
    )
    stages = (("affordance", tiny_qwen3_vl),)
    named = {"STAGES": stages, "BASE": (("affordance", "unilm-nav-tiny-base"),)}
    expected = tuple(named.get(value, value) if isinstance(value, str) else value for value in expected)
    got = _three_commands(model, flags, tmp_path)
    assert got == {"demo": expected, "run": expected, "eval": expected}


def test_a_checkpoint_without_a_recommendation_runs_the_plain_method_everywhere(tmp_path, tiny_qwen3_vl):
    got = _three_commands(tiny_qwen3_vl, [], tmp_path)
    assert set(got.values()) == {("default", "transformers", (), ())}


def test_run_saves_what_came_from_the_recommendation_and_reports_progress_on_stderr(
    tmp_path, tiny_qwen3_vl, capsys
):
    model = _recommending(tmp_path, tiny_qwen3_vl, {"preset": "no_view_selection"})
    save_episode(make_episode("stretch", "pick"), tmp_path / "episode")
    common = ["run", str(tmp_path / "episode"), "--model", model, "--device", "cpu", "--no-picture"]
    assert main([*common, "--out", str(tmp_path / "a")]) in (0, 3)
    out, err = capsys.readouterr()
    assert out.count("\n") == 1 and f"-> {tmp_path / 'a'}/result.json" in out  # stdout: the result line
    assert "loading" in err and "recommended by the checkpoint: preset" in err and "stage affordance" in err
    saved = json.loads((tmp_path / "a" / "config.json").read_text())["run"]
    assert (saved["preset"], saved["backend"], saved["stage_models"]) == (
        "no_view_selection",
        "transformers",
        [],
    )
    assert saved["recommended_by"] == str(tmp_path / "recommending" / "unilm_nav.json")
    assert saved["recommended_fields"] == ["preset"]
    result = json.loads((tmp_path / "a" / "result.json").read_text())
    assert result["preset"] == "no_view_selection"
    assert main([*common, "--no-recommended", "--quiet", "--out", str(tmp_path / "b")]) in (0, 3)
    out, err = capsys.readouterr()
    assert err == "" and out.count("\n") == 1
    saved = json.loads((tmp_path / "b" / "config.json").read_text())["run"]
    assert (
        saved["preset"] == "default" and saved["recommended_by"] is None and saved["recommended_fields"] == []
    )


def test_a_wrong_model_name_leaves_no_folder_and_the_corrected_command_runs_there(tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["eval", "--model", "qwen3-vl-4b", *EVAL, "--out", str(out)]) == 2
    assert "qwen3-vl-4b" in capsys.readouterr().err
    assert not out.exists()
    save_episode(make_episode("stretch", "pick"), tmp_path / "episode")
    assert (
        main(["run", str(tmp_path / "episode"), "--model", "qwen3-vl-4b", "--out", str(tmp_path / "r")]) == 2
    )
    assert not (tmp_path / "r").exists()
    assert main(["eval", "--model", "unilm-nav-tiny-base", *EVAL, "--out", str(out)]) == 0
    assert len((out / "predictions.jsonl").read_text().splitlines()) == 1


def test_a_checkpoint_that_fails_to_load_leaves_its_folder_as_it_found_it(tmp_path, tiny_qwen3_vl):
    """It passes every check that needs no loading (config.json, weights file, tokenizer there), then
    fails in the loader: the folder this start created is gone; an empty folder given stays, empty."""
    from unilm_nav.eval.runner import run

    broken = tmp_path / "broken"
    shutil.copytree(tiny_qwen3_vl, broken)
    for weights in broken.glob("*.safetensors"):
        weights.write_bytes(b"not a safetensors file")
    parse = build_parser().parse_args
    for out in (tmp_path / "new", tmp_path / "empty"):
        if out.name == "empty":
            out.mkdir()
        with pytest.raises(Exception):  # noqa: B017 - whatever the loader raises: the folder is the point
            run(eval_config(parse(["eval", "--model", str(broken), *EVAL, "--out", str(out)])))
        assert out.exists() == (out.name == "empty") and not (out.exists() and any(out.iterdir()))
    cfg = eval_config(
        parse(["eval", "--model", tiny_qwen3_vl, *EVAL, "--dtype", "float32", "--out", str(out)])
    )
    assert run(cfg)["episodes"] == 1


def test_a_folder_written_before_the_rule_resumes_with_the_settings_it_ran(tmp_path, tiny_qwen3_vl, capsys):
    """A run of ``--preset default`` on ``transformers`` (eval's old defaults) into a folder whose
    config.json predates the ``recommended`` key: the same explicit command (or ``--no-recommended``)
    resumes it; the bare command now takes the checkpoint's recommendation, and is refused with a hint."""
    model = _recommending(tmp_path, tiny_qwen3_vl, {"preset": "no_view_selection"})
    out = tmp_path / "old"
    explicit = ["eval", "--model", model, *EVAL, "--dtype", "float32", "--out", str(out)]
    assert main([*explicit, "--preset", "default", "--backend", "transformers"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert (
        config["resolved"]["method"]["preset"] == "default"
        and config["recommended"]["recommended_fields"] == []
    )
    del config["recommended"]  # as a folder written before this change
    (out / "config.json").write_text(json.dumps(config))
    timing = (out / "timing.json").read_text()
    assert main([*explicit, "--preset", "default", "--backend", "transformers"]) == 0
    assert main([*explicit, "--no-recommended"]) == 0
    assert (out / "timing.json").read_text() == timing  # both resumed: no episode ran again
    assert len((out / "predictions.jsonl").read_text().splitlines()) == 1
    capsys.readouterr()
    assert main(explicit) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "--no-recommended" in err and "preset" in err
