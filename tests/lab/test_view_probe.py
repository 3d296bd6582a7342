"""The view probe on real data_gen records: the benchmark's acceptability rule, the model's digit and
its pointer head's view, both checked against the engine's own answers."""

from __future__ import annotations

import json

import pytest

from lab.view_probe import acceptable, lines, main, run

pytest.importorskip("mujoco")


def test_acceptable_is_the_benchmarks_rule():
    label = {"best_view": 1, "scores": [0.79, 1.0, 0.8, 0.9], "reachable": [True, True, True, False]}
    assert [acceptable(label, k) for k in range(4)] == [False, True, True, False]
    assert not acceptable(label, 4) and not acceptable(label, -1)


def test_the_probe_counts_what_the_engine_answers(scene_records, tiny_qwen3_vl, tmp_path):
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.types import Request, SamplingParams
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.samples import record_text

    split = next(
        s
        for s in ("val", "train")
        if any(r["stage"] == "view_selection" for r in load_split(scene_records, s, required=False) or [])
    )
    report = run("unilm-nav-tiny", scene_records, split=split, records=3)
    assert report.records >= 1 and report.pointer_acceptable is not None
    for value in (
        report.digit_acceptable,
        report.pointer_acceptable,
        report.last_view_acceptable,
        report.random_acceptable,
    ):
        assert 0.0 <= value <= 1.0
    # the digit figure is the plain engine's answers scored by the rule (same records: seed 0's order)
    import random

    rows = [r for r in load_split(scene_records, split) if r["stage"] == "view_selection"]
    random.Random(0).shuffle(rows)
    texts = [record_text(r) for r in rows[:3]]
    fmt = get_format("view-id")
    backend = create_backend("transformers", BackendConfig(model="unilm-nav-tiny", device="cpu"))
    answers = backend.generate(
        [
            Request(
                text=t.prompt,
                images=tuple(t.images),
                stage="view_selection",
                grammar=fmt.grammar(len(t.images)),
                sampling=SamplingParams(max_new_tokens=16),
            )
            for t in texts
        ]
    )
    expected = sum(
        acceptable(t.label, fmt.parse(a.text, None, len(t.images)).view_id) for t, a in zip(texts, answers)
    ) / len(texts)
    assert report.digit_acceptable == pytest.approx(expected)
    assert run(tiny_qwen3_vl, scene_records, split=split, records=2).pointer_acceptable is None  # no head
    assert "no pointer head" in lines(run(tiny_qwen3_vl, scene_records, split=split, records=1))[1]
    out = tmp_path / "view.json"
    assert (
        main(
            [
                "--model",
                "unilm-nav-tiny",
                "--data",
                scene_records,
                "--split",
                split,
                "--records",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads(out.read_text())["records"] >= 1
