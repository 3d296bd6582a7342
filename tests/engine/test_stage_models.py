"""``--stage-model STAGE=MODEL``: parsing (fuzzed), the grounding followers, and real runs where one
stage is answered by another embedded checkpoint."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st
from unilm_nav.engine.episode import save_episode
from unilm_nav.engine.pipeline_config import STAGES, get_preset
from unilm_nav.engine.run_command import RunConfig, run
from unilm_nav.engine.stage_models import (
    StageModelError,
    backend_key,
    expand_stage_models,
    parse_stage_model,
    stage_model_names,
    with_stage_models,
)
from unilm_nav.engine.synthetic_episode import make_episode


def test_a_pair_parses_and_bad_pairs_name_the_text():
    assert parse_stage_model(" affordance = runs/g/model ") == ("affordance", "runs/g/model")
    assert parse_stage_model("base_pose=a=b") == ("base_pose", "a=b")  # only the first '=' splits
    for text in ("affordance", "affordance=", "=model", "grasp=model"):
        with pytest.raises(StageModelError, match="--stage-model"):
            parse_stage_model(text)


@given(st.text(max_size=40))
def test_any_text_parses_to_a_known_stage_or_raises_the_typed_error(text):
    try:
        stage, model = parse_stage_model(text)
    except StageModelError:
        return
    assert stage in STAGES and model and model == model.strip()


def test_affordance_brings_its_second_looks_unless_they_are_named():
    assert expand_stage_models([("affordance", "g")]) == (
        ("affordance", "g"),
        ("affordance_zoom", "g"),
        ("refinement", "g"),
    )
    assert expand_stage_models([("affordance_zoom", "z"), ("affordance", "g")]) == (
        ("affordance", "g"),
        ("affordance_zoom", "z"),
        ("refinement", "g"),
    )
    assert expand_stage_models([("base_pose", "p")]) == (("base_pose", "p"),)
    with pytest.raises(StageModelError, match="two models"):
        expand_stage_models([("base_pose", "p"), ("base_pose", "q")])
    assert stage_model_names(expand_stage_models([("affordance", "g"), ("base_pose", "p")])) == ("g", "p")


def test_a_named_stage_replaces_the_presets_assignment():
    preset = with_stage_models(get_preset("thinking_base_pose"), [("base_pose", "p")])
    assert (
        preset.backend_key("base_pose") == backend_key("p")
        and preset.backend_key("view_selection") == "default"
    )
    assert with_stage_models(get_preset("default"), []) == get_preset("default")


def _stage_records(out) -> dict:
    return {
        s["name"]: s
        for s in json.loads((out / "result.json").read_text())["stages"]
        if s["status"] != "skipped"
    }


@pytest.mark.slow
def test_the_affordance_stage_runs_on_the_other_checkpoint(tmp_path):
    """The drilled default with the base answering the grounding calls (its zoom too); then the same
    stage-to-model map with the other model as default: every answer is the same, so each stage
    really ran on the model it was given."""
    save_episode(make_episode("stretch", "pick"), tmp_path / "episode")
    common = dict(
        episode_dir=str(tmp_path / "episode"),
        device="cpu",
        backend="transformers-pointer",
        preset="affordance_zoom",
        picture=False,
    )
    run(
        RunConfig(
            model="unilm-nav-tiny",
            out=str(tmp_path / "a"),
            stage_models=(("affordance", "unilm-nav-tiny-base"),),
            **common,
        )
    )
    run(
        RunConfig(
            model="unilm-nav-tiny-base",
            out=str(tmp_path / "b"),
            stage_models=(("view_selection", "unilm-nav-tiny"), ("base_pose", "unilm-nav-tiny")),
            **common,
        )
    )
    first, second = _stage_records(tmp_path / "a"), _stage_records(tmp_path / "b")
    assert first["view_selection"]["backend"] == "default" and first["base_pose"]["backend"] == "default"
    assert (
        first["affordance"]["backend"]
        == first["affordance_zoom"]["backend"]
        == backend_key("unilm-nav-tiny-base")
    )
    assert second["affordance"]["backend"] == "default"
    for stage in ("view_selection", "affordance", "affordance_zoom", "base_pose"):
        assert first[stage]["raw_texts"] == second[stage]["raw_texts"], stage
    # the base alone answers its own view and pose: were those the same, the test above proved nothing
    run(RunConfig(model="unilm-nav-tiny-base", out=str(tmp_path / "c"), **common))
    alone = _stage_records(tmp_path / "c")
    assert (alone["view_selection"]["raw_texts"], alone["base_pose"]["raw_texts"]) != (
        first["view_selection"]["raw_texts"],
        first["base_pose"]["raw_texts"],
    )


def test_the_benchmark_names_stage_models_and_refuses_them_where_they_cannot_run():
    from unilm_nav.engine.cli import build_parser
    from unilm_nav.eval.cli import eval_config
    from unilm_nav.eval.methods import MethodConfig

    args = build_parser().parse_args(
        [
            "eval",
            "--model",
            "unilm-nav-tiny",
            "--backend",
            "transformers-pointer",
            "--preset",
            "default",
            "--out",
            "x",
            "--stage-model",
            "affordance=runs/grounder/model/",
        ]
    )
    method = eval_config(args).method
    assert method.stage_models == (("affordance", "runs/grounder/model/"),)
    assert method.name == "default/unilm-nav-tiny+pointer+affordance=model"
    with pytest.raises(SystemExit):  # argparse: a usage error, exit 2
        build_parser().parse_args(["eval", "--model", "m", "--stage-model", "grasp=m"])
    with pytest.raises(ValueError, match="replay"):
        MethodConfig(backend="replay", answers="a.jsonl", stage_models=(("affordance", "m"),))
    with pytest.raises(ValueError, match="baseline"):
        MethodConfig(baseline="oracle", stage_models=(("affordance", "m"),))
    with pytest.raises(StageModelError):
        MethodConfig(model="m", stage_models=(("affordance", "m"), ("affordance", "n")))


def test_stage_backends_are_refused_on_replay_and_none_are_made_for_no_pairs():
    from unilm_nav.engine.backends import BackendConfig
    from unilm_nav.engine.stage_models import create_stage_backends

    with pytest.raises(StageModelError, match="replay"):
        create_stage_backends("replay", BackendConfig(answers="a.jsonl"), [("affordance", "m")])
    assert create_stage_backends("replay", BackendConfig(answers="a.jsonl"), []) == {}
