"""The pipeline as a chain of steps (``engine.pipeline_steps``): the chain every preset composes, the
settings each step receives, the progress names a run announces, and chains of the caller's own."""

from __future__ import annotations

import dataclasses
import json
from typing import ClassVar

import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.geometry.point_snap import SnapConfig
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import PRESETS, PipelineConfig, get_preset
from unilm_nav.engine.pipeline_result import StageRecord
from unilm_nav.engine.pipeline_steps import (
    AffordanceSnap,
    AffordanceZoom,
    FloorPoint,
    Heading,
    HeadingConfig,
    LastView,
    LiftConfig,
    Lifting,
    PoseRepair,
    Step,
    VerifyPose,
    ViewSelection,
    ZoomConfig,
    steps_for,
)
from unilm_nav.engine.pose_repair import RepairConfig
from unilm_nav.engine.synthetic_episode import make_episode

GROUND = ["view_selection", "affordance"]
POSE = ["lifting", "base_pose", "heading", "world"]
# preset -> (the chain's step names, the names its run announces to ``progress``)
CHAINS = {
    "default": (GROUND + POSE, GROUND + ["base_pose"]),
    "no_view_selection": (GROUND + POSE, GROUND + ["base_pose"]),
    "no_base_pose_reasoning": (
        GROUND + ["lifting", "floor_point", "heading", "world"],
        GROUND + ["base_pose"],
    ),
    "no_last_mile": (GROUND + ["lifting", "base_pose", "world"], GROUND + ["base_pose"]),
    "mllm_heading": (GROUND + POSE, GROUND + ["base_pose"]),
    "merged_view_affordance": (["merged"] + POSE, ["merged", "base_pose"]),
    "cot": (GROUND + POSE, GROUND + ["base_pose"]),
    "thinking_base_pose": (GROUND + POSE, GROUND + ["base_pose"]),
    "affordance_refinement": (GROUND + POSE + ["refinement"], GROUND + ["base_pose", "refinement"]),
    "affordance_zoom": (GROUND + ["affordance_zoom"] + POSE, GROUND + ["affordance_zoom", "base_pose"]),
    "affordance_zoom_pick": (GROUND + ["affordance_zoom"] + POSE, GROUND + ["affordance_zoom", "base_pose"]),
    "affordance_snap": (GROUND + ["affordance_snap"] + POSE, GROUND + ["affordance_snap", "base_pose"]),
    "affordance_zoom_pick_snap": (
        GROUND + ["affordance_zoom", "affordance_snap"] + POSE,
        GROUND + ["affordance_zoom", "affordance_snap", "base_pose"],
    ),
    "pose_repair": (GROUND + POSE + ["pose_repair"], GROUND + ["base_pose", "pose_repair"]),
    "zoom_snap_repair": (
        GROUND + ["affordance_zoom", "affordance_snap"] + POSE + ["pose_repair"],
        GROUND + ["affordance_zoom", "affordance_snap", "base_pose", "pose_repair"],
    ),
    "verify_pose": (GROUND + POSE + ["verify_pose"], GROUND + ["base_pose", "verify_pose"]),
    "self_consistency": (GROUND + POSE, GROUND + ["base_pose"]),
}
ANSWERS = {
    "view_selection": '{"ID": 2}',
    "affordance": '[{"point_2d": [500, 700], "label": "cup"}]',
    "affordance_zoom": '[{"point_2d": [500, 500]}]',
    "merged": '{"ID": 2, "point_2d": [500, 700]}',
    "base_pose": json.dumps({"x": 0.5, "y": 0.8, "theta": 0.3, "arm_reach": 0.4, "arm_lift": 0.9}),
    "floor_point": '[{"point_2d": [500, 900]}]',
}


def _replay(tmp_path, copies: int = 12):
    """Every stage's answer ``copies`` times, taken in stage order."""
    rows = [{"_meta": {"grammar": "qwen3-vl"}}]
    rows += [{"stage": stage, "text": text} for stage, text in ANSWERS.items() for _ in range(copies)]
    path = tmp_path / "answers.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return create_backend("replay", BackendConfig(answers=str(path)))


def _comparable(result) -> dict:
    """``result.json`` without its times and the config that made it."""
    payload = result.to_dict()
    for key in ("total_latency_s", "pipeline_config", "preset"):
        payload.pop(key)
    for stage in payload["stages"]:
        stage.pop("latency_s"), stage.pop("model_time_s")
    return payload


def test_every_preset_has_its_chain_here():
    assert set(CHAINS) == set(PRESETS)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_each_preset_composes_its_chain_and_announces_its_stages(tmp_path, name):
    """The chain's names in order, and a run (recorded answers) announces exactly the old progress names."""
    preset = get_preset(name)
    names, announced = CHAINS[name]
    assert [step.name for step in steps_for(preset)] == names
    backend = _replay(tmp_path)
    heard = []
    result = Pipeline({"default": backend, "thinking": backend}, preset).run(
        make_episode("stretch", "pick"), progress=heard.append
    )
    assert heard == announced
    assert result.ok or preset.cot, (name, result.failed_stage, result.failure)


def test_each_step_holds_the_settings_the_preset_set():
    def step(chain, kind):
        return next(s for s in chain if isinstance(s, kind))

    zoom_pick = steps_for(get_preset("affordance_zoom_pick"))
    assert step(zoom_pick, AffordanceZoom).config == ZoomConfig(2.0, ("pick",))
    assert step(steps_for(get_preset("affordance_zoom")), AffordanceZoom).config == ZoomConfig(
        2.0, ("pick", "place")
    )
    snap = SnapConfig(radius_fraction=0.05, place_margin_m=0.2)
    repair = RepairConfig(fractions=(0.8,))
    config = dataclasses.replace(get_preset("zoom_snap_repair"), snap=snap, repair=repair, depth_window=7)
    chain = steps_for(config)
    assert step(chain, AffordanceSnap).config is snap and step(chain, PoseRepair).config is repair
    assert step(chain, Lifting).config == LiftConfig(7)
    assert step(steps_for(get_preset("mllm_heading")), Heading).config == HeadingConfig("mllm")
    assert step(steps_for(get_preset("default")), Heading).config == HeadingConfig("geometric")
    assert step(steps_for(get_preset("no_base_pose_reasoning")), FloorPoint).config == LiftConfig(5)
    assert isinstance(steps_for(get_preset("no_view_selection"))[0], LastView)
    assert isinstance(steps_for(get_preset("default"))[0], ViewSelection)
    verify = step(steps_for(get_preset("verify_pose")), VerifyPose)
    assert [s.name for s in verify.reask] == ["base_pose", "heading", "world"]
    # a switch that cannot act is no step: verify without base-pose reasoning, repair without a last mile
    both = PipelineConfig(base_pose_reasoning=False, verify_pose=True)
    assert "verify_pose" not in [s.name for s in steps_for(both)]
    assert "pose_repair" not in [s.name for s in steps_for(PipelineConfig(last_mile=False, pose_repair=True))]


def test_a_chain_with_a_step_left_out_runs_as_the_preset_without_it(tmp_path):
    """``affordance_snap``'s chain without its snap step gives the default preset's result, record for record."""
    snap_chain = [s for s in steps_for(get_preset("affordance_snap")) if s.name != "affordance_snap"]
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    episode = make_episode("stretch", "pick")
    left_out = Pipeline(_replay(tmp_path / "a"), get_preset("affordance_snap"), steps=snap_chain).run(episode)
    default = Pipeline(_replay(tmp_path / "b"), get_preset("default")).run(episode)
    assert left_out.ok and "affordance_snap" not in [s.name for s in left_out.stages]
    assert _comparable(left_out) == _comparable(default)


@dataclasses.dataclass(frozen=True)
class NudgeConfig:
    du: float


@dataclasses.dataclass(frozen=True)
class Nudge(Step):
    """A caller's own step: move the affordance pixel; a place leg is refused (a typed failure)."""

    config: NudgeConfig
    name: ClassVar[str] = "nudge"

    def run(self, states, context):
        for s in states:
            if s.episode.task.kind == "place":
                s.result.stages.append(StageRecord(self.name, status="failed", error="no place legs"))
                s.fail(self.name, "no place legs")
                continue
            before = s.pixel
            s.pixel = (before[0] + self.config.du, before[1])
            s.result.stages.append(StageRecord(self.name, parsed={"from": list(before), "to": list(s.pixel)}))


def test_a_step_of_the_callers_own_runs_in_the_chain(tmp_path):
    chain = steps_for(get_preset("default"))
    chain.insert([s.name for s in chain].index("lifting"), Nudge(NudgeConfig(du=20.0)))
    heard = []
    pipeline = Pipeline(_replay(tmp_path), get_preset("default"), steps=chain)
    pick, place = pipeline.run_batch(
        [make_episode("stretch", "pick", episode_id="a"), make_episode("stretch", "place", episode_id="b")],
        progress=heard.append,
    )
    assert heard == ["view_selection", "affordance", "nudge", "base_pose"]
    assert pick.ok, pick.failure
    assert [s.name for s in pick.stages] == ["view_selection", "affordance", "nudge", "lifting", "base_pose"]
    nudge = pick.stage("nudge").parsed
    assert pick.affordance_pixel == tuple(nudge["to"]) and nudge["to"][0] == nudge["from"][0] + 20.0
    lifted = pick.stage("lifting").parsed["target_base"]
    assert lifted == pytest.approx(list(pick.target_base))
    # the refused leg stops at the step, and no later step runs for it
    assert (place.status, place.failed_stage, place.failure) == ("failed", "nudge", "no place legs")
    assert [s.name for s in place.stages] == ["view_selection", "affordance", "nudge"]
    assert place.world_pose is None and place.target_base is None
