"""Every pipeline switch end to end on real tiny checkpoints with constrained decoding."""

from __future__ import annotations

import json

import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.episode import save_episode
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import PRESETS, get_preset
from unilm_nav.engine.run_command import RunConfig, run
from unilm_nav.engine.synthetic_episode import make_episode


@pytest.fixture(scope="module")
def backends(qwen3_backend, tiny_qwen3_vl_thinking):
    thinking = create_backend("transformers", BackendConfig(model=tiny_qwen3_vl_thinking))
    return {"default": qwen3_backend, "thinking": thinking}


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_runs_and_gives_a_well_formed_result(backends, preset):
    config = get_preset(preset)
    episodes = [
        make_episode("stretch", "pick", episode_id="a"),
        make_episode("b2z1", "place", episode_id="b"),
    ]
    results = Pipeline(backends, config).run_batch(episodes)
    for result in results:
        payload = json.loads(json.dumps(result.to_dict()))
        assert payload["preset"] == preset
        if config.cot:
            # free-text answers from a random model: parsed or a typed failure, never an exception
            assert result.ok or result.failed_stage in ("view_selection", "affordance", "base_pose", "merged")
            continue
        assert result.ok, (preset, result.failed_stage, result.failure)
        assert len(result.world_pose) == 3 and result.arm_reach is not None
        for stage in result.stages:
            assert stage.status in ("ok", "skipped") and stage.retries == 0, (preset, stage)
    if config.affordance_refinement:
        assert results[0].stage("refinement").status == "skipped"


def test_run_command_writes_result_and_picture(tmp_path, tiny_qwen3_vl):
    save_episode(make_episode("stretch", "place"), tmp_path / "episode")
    result = run(
        RunConfig(episode_dir=str(tmp_path / "episode"), model=tiny_qwen3_vl, out=str(tmp_path / "out"))
    )
    written = json.loads((tmp_path / "out" / "result.json").read_text())
    assert written["status"] == result.status and written["selected_view"] == result.selected_view
    assert {s["name"] for s in written["stages"]} >= {"view_selection", "affordance", "lifting", "base_pose"}
    assert all("latency_s" in s and "raw_texts" in s for s in written["stages"])
    assert (tmp_path / "out" / "result.png").stat().st_size > 10_000
