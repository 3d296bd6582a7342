"""``engine.recommended``: the settings a checkpoint's ``unilm_nav.json`` recommends for the
demo, checked field by field (fuzzed), and the demo taking them only where the user gave none."""

from __future__ import annotations

import json
import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unilm_nav.checkpoints.resolve import CheckpointError
from unilm_nav.engine.recommended import RecommendedSettings, recommended_settings
from unilm_nav.eval.demo import DemoConfig


def _write(folder, block) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "unilm_nav.json").write_text(json.dumps({"grammar": "qwen3-vl", "recommended": block}))


def test_a_block_is_read_and_a_checkpoint_without_one_recommends_nothing(tmp_path):
    _write(
        tmp_path / "a",
        {
            "preset": "affordance_zoom_pick",
            "stage_models": {"affordance": "unilm-nav-tiny-base"},
            "backend": "transformers-pointer",
            "why": "measured",
        },
    )
    got = recommended_settings(tmp_path / "a")
    assert got.preset == "affordance_zoom_pick" and got.stage_models == (
        ("affordance", "unilm-nav-tiny-base"),
    )
    assert got.backend == "transformers-pointer"
    assert got.source == str(tmp_path / "a" / "unilm_nav.json")
    assert recommended_settings(tmp_path / "none") == RecommendedSettings()
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "unilm_nav.json").write_text("{}")
    assert recommended_settings(tmp_path / "plain") == RecommendedSettings()


@pytest.mark.parametrize(
    "block, field",
    [
        ({"preset": "zoom"}, "recommended.preset"),
        ({"preset": 3}, "recommended.preset"),
        ({"backend": "pointer"}, "recommended.backend"),
        ({"backend": ["vllm"]}, "recommended.backend"),
        ({"stage_models": {"grasp": "m"}}, "recommended.stage_models"),
        ({"stage_models": ["affordance", "m"]}, "recommended.stage_models"),
        ({"stage_models": {"affordance": ""}}, "recommended.stage_models"),
        ("fast", "'recommended'"),
    ],
)
def test_a_bad_block_names_the_file_and_the_field(tmp_path, block, field):
    _write(tmp_path, block)
    with pytest.raises(CheckpointError, match="unilm_nav.json") as error:
        recommended_settings(tmp_path)
    assert field in str(error.value)


def test_metadata_that_is_not_json_is_named(tmp_path):
    (tmp_path / "unilm_nav.json").write_text("{recommended")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        recommended_settings(tmp_path)


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=12), inner, max_size=3),
    max_leaves=8,
)


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture], max_examples=60)
@given(
    block=JSON
    | st.fixed_dictionaries(
        {}, optional={"preset": JSON | st.sampled_from(["default", "cot"]), "stage_models": JSON}
    )
)
def test_any_block_gives_settings_or_the_typed_error(tmp_path, block):
    _write(tmp_path, block)
    try:
        got = recommended_settings(tmp_path)
    except CheckpointError:
        return
    assert got.preset is None or isinstance(got.preset, str)
    assert all(isinstance(stage, str) and isinstance(model, str) for stage, model in got.stage_models)


def test_the_demo_takes_the_recommendation_only_where_the_user_gave_none(tmp_path, tiny_qwen3_vl):
    from unilm_nav.engine.cli import build_parser

    copy = tmp_path / "model"
    shutil.copytree(tiny_qwen3_vl, copy)
    _write(copy, {"preset": "affordance_zoom_pick", "stage_models": {"affordance": tiny_qwen3_vl}})
    method = DemoConfig(model=str(copy)).method_config()
    assert method.preset == "affordance_zoom_pick" and method.stage_models == (("affordance", tiny_qwen3_vl),)
    method = DemoConfig(model=str(copy), preset="default", stage_models=()).method_config()
    assert method.preset == "default" and method.stage_models == ()
    method = DemoConfig(model=str(copy), use_recommended=False).method_config()
    assert method.preset == "default" and method.stage_models == ()
    assert DemoConfig(model=tiny_qwen3_vl).method_config().preset == "default"  # recommends nothing
    parse = build_parser().parse_args
    from unilm_nav.eval.demo import demo_config

    assert parse(["demo"]).preset is None and parse(["demo"]).stage_model is None
    left_out = demo_config(parse(["demo"]))  # a flag left out is None, so a --config file can set it
    assert left_out.use_recommended is True and left_out.preset is None and left_out.stage_models is None
    assert demo_config(parse(["demo", "--no-recommended"])).use_recommended is False
