"""The runner end to end on smoke episodes: outputs, resume after a torn write, CLI, compare, the
replay backend driving the real pipeline from label answers, and worker-count independence."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest
from unilm_nav.eval.methods import MethodConfig
from unilm_nav.eval.runner import EvalConfig, run, specs_of

SCALE = 0.5


def _cfg(tmp_path, name="run", episodes=2, **method):
    from unilm_nav.eval.episodes import EpisodeSettings

    return EvalConfig(
        method=MethodConfig(**(method or {"baseline": "oracle"})),
        out=str(tmp_path / name),
        split="smoke",
        episodes=episodes,
        batch=2,
        settings=EpisodeSettings(image_scale=SCALE),
        progress=False,
    )


def _scored(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k != "latency_s"}


def test_run_writes_every_output_and_resumes_after_a_torn_line(tmp_path):
    cfg = _cfg(tmp_path, episodes=3)
    metrics = run(cfg)
    out = tmp_path / "run"
    for name in (
        "config.json",
        "predictions.jsonl",
        "metrics.json",
        "report.md",
        "stage_rates.png",
        "failure_breakdown.png",
        "timing.json",
    ):
        assert (out / name).exists(), name
    assert metrics["episodes"] == 3 and metrics["success_rates"]["all"] == 1.0
    assert "| oracle |" in (out / "report.md").read_text()
    lines = (out / "predictions.jsonl").read_text().splitlines(keepends=True)
    assert len(lines) == 3
    # A killed run: the last line half written, metrics not yet written.
    (out / "predictions.jsonl").write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    (out / "metrics.json").unlink()
    resumed = run(cfg)
    assert _scored(resumed) == _scored(metrics)
    assert json.loads((out / "timing.json").read_text())["episodes"] == 1  # only the torn episode was redone
    assert len((out / "predictions.jsonl").read_text().splitlines()) == 3
    with pytest.raises(ValueError, match="another --out"):
        run(dataclasses.replace(cfg, method=MethodConfig(baseline="random")))


def test_replay_backend_drives_the_pipeline_like_the_oracle(tmp_path):
    from unilm_nav.eval.answers import write_answers

    oracle = run(_cfg(tmp_path, "oracle", episodes=4))
    cfg = _cfg(tmp_path, "replay", episodes=4, backend="replay", answers=str(tmp_path / "answers.jsonl"))
    write_answers(tmp_path / "answers.jsonl", specs_of(cfg), cfg.settings)
    replay = run(cfg)
    assert replay["method"] == "default/replay"
    assert replay["success_rates"] == oracle["success_rates"] and replay["chained"] == oracle["chained"]
    assert replay["diagnostics"]["parse_failures_per_episode"] == 0
    rows = [json.loads(line) for line in (tmp_path / "replay" / "predictions.jsonl").read_text().splitlines()]
    assert all(set(r["stage_latency_s"]) >= {"view_selection", "affordance", "base_pose"} for r in rows)
    assert all(leg["raw"].get("view_selection") for r in rows for leg in r["legs"])
    # every setting the pipeline ran with is saved beside the resolved config: snap and repair too
    saved = json.loads((tmp_path / "replay" / "config.json").read_text())
    assert saved["pipeline"]["name"] == "default" and saved["pipeline"]["repair"]["fractions"] == [
        0.75,
        0.65,
        0.85,
    ]
    assert json.loads((tmp_path / "oracle" / "config.json").read_text())["pipeline"] is None


def test_cli_eval_and_compare(tmp_path, capsys):
    from unilm_nav.engine.cli import main

    common = ["--split", "smoke", "--episodes", "1", "--image-scale", str(SCALE), "--no-progress"]
    assert main(["eval", "--baseline", "random", *common, "--out", str(tmp_path / "random")]) == 0
    assert main(["eval", "--baseline", "no_last_mile", *common, "--out", str(tmp_path / "nlm")]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                "eval",
                "compare",
                str(tmp_path / "random"),
                str(tmp_path / "nlm"),
                "--out",
                str(tmp_path / "cmp"),
            ]
        )
        == 0
    )
    table = capsys.readouterr().out
    assert "| random |" in table and "| no_last_mile |" in table
    assert (tmp_path / "cmp" / "compare_stage_rates.png").exists()
    assert (
        main(["eval", "compare", str(tmp_path / "random"), str(tmp_path / "nlm"), "--names-from-folders"])
        == 0
    )
    assert "| nlm |" in capsys.readouterr().out
    failed = json.loads((tmp_path / "random" / "predictions.jsonl").read_text().splitlines()[0])
    assert not failed["success"] and failed["failure_stage"] in ("view_selection", "affordance", "base_pose")
    assert (tmp_path / "random" / "failure_gallery.png").exists()
    # neither --baseline nor --model, and a folder without a finished run: one line each, exit status 2
    assert main(["eval", "--split", "smoke", "--out", str(tmp_path / "none")]) == 2
    assert "unilm-nav eval: give either --baseline NAME or --model M" in capsys.readouterr().err
    assert main(["eval", "--baseline", "random", *common]) == 2
    assert "--out DIR is required" in capsys.readouterr().err
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "predictions.jsonl").write_text((tmp_path / "random" / "predictions.jsonl").read_text())
    assert main(["eval", "compare", str(tmp_path / "random"), str(unfinished)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert re.search(r"unfinished/metrics.json does not exist.*not a finished evaluation run", err)
    (unfinished / "metrics.json").write_text("{")
    assert main(["eval", "compare", str(tmp_path / "random"), str(unfinished)]) == 2
    assert "unfinished/metrics.json is not valid JSON" in capsys.readouterr().err


@pytest.mark.slow
def test_two_workers_give_the_same_outcomes_as_one(tmp_path):
    one = run(_cfg(tmp_path, "one", episodes=4, baseline="heuristic"))
    two = run(dataclasses.replace(_cfg(tmp_path, "two", episodes=4, baseline="heuristic"), workers=2))
    assert _scored(one) == _scored(two)
    strip = lambda path: [  # noqa: E731
        {k: v for k, v in json.loads(line).items() if k != "details"}
        for line in path.read_text().splitlines()
    ]
    assert strip(tmp_path / "one" / "predictions.jsonl") == strip(tmp_path / "two" / "predictions.jsonl")


def test_tiny_checkpoint_runs_through_the_benchmark(tmp_path, tiny_qwen3_vl):
    cfg = _cfg(tmp_path, "tiny", episodes=1, model=tiny_qwen3_vl, device="cpu", dtype="float32")
    metrics = run(cfg)
    assert metrics["episodes"] == 1
    row = json.loads((tmp_path / "tiny" / "predictions.jsonl").read_text())
    assert row["method"] == "default/qwen3_vl" and row["kind"] == "pick"
    assert row["success"] or row["failure_stage"] in (
        "view_selection",
        "affordance",
        "base_pose",
        "manipulation",
    )
    assert row["stage_latency_s"] and row["legs"][0]["goal"]["failed_stage"] in (
        "",
        "view_selection",
        "affordance",
        "lifting",
        "base_pose",
    )


@pytest.mark.slow
def test_the_pointer_readout_runs_through_the_benchmark_and_is_named_in_the_method(tmp_path):
    """The embedded default (trained with a pointer head) on ``--backend transformers-pointer``: the
    run's method name says so, the leg keeps the model's own answer and notes the head's reading."""
    from unilm_nav.engine.cli import build_parser
    from unilm_nav.eval.cli import eval_config

    args = build_parser().parse_args(
        [
            "eval",
            "--model",
            "unilm-nav-tiny",
            "--backend",
            "transformers-pointer",
            "--preset",
            "default",
            "--split",
            "smoke",
            "--episodes",
            "1",
            "--image-scale",
            str(SCALE),
            "--out",
            str(tmp_path / "p"),
            "--no-progress",
            "--device",
            "cpu",
        ]
    )
    cfg = eval_config(args)
    assert cfg.method.name == "default/unilm-nav-tiny+pointer"
    assert run(cfg)["episodes"] == 1
    row = json.loads((tmp_path / "p" / "predictions.jsonl").read_text().splitlines()[0])
    assert row["method"] == "default/unilm-nav-tiny+pointer"
    leg = row["legs"][0]
    assert leg["raw"]["affordance"].startswith('[{"point_2d": [') and leg["goal"]["pixel"] is not None
    assert "point read by pointer-head" in leg["notes"]["affordance"]


@pytest.mark.slow
def test_pointer_views_reach_the_benchmark_and_are_named_in_the_method(tmp_path):
    """``--backend transformers-pointer-views``: the leg's view is the head's reading (noted beside the
    model's own answer), and the method name says so."""
    from unilm_nav.engine.cli import build_parser
    from unilm_nav.eval.cli import eval_config

    args = build_parser().parse_args(
        [
            "eval",
            "--model",
            "unilm-nav-tiny",
            "--backend",
            "transformers-pointer-views",
            "--preset",
            "default",
            "--split",
            "smoke",
            "--episodes",
            "1",
            "--image-scale",
            str(SCALE),
            "--out",
            str(tmp_path / "v"),
            "--no-progress",
            "--device",
            "cpu",
        ]
    )
    cfg = eval_config(args)
    assert cfg.method.name == "default/unilm-nav-tiny+pointer+views"
    assert run(cfg)["episodes"] == 1
    leg = json.loads((tmp_path / "v" / "predictions.jsonl").read_text().splitlines()[0])["legs"][0]
    assert "view read by pointer-head" in leg["notes"]["view_selection"]
