"""``PipelineConfig``'s snap and repair settings: defaults as before, validated, saved with every result,
and the ones the pipeline actually runs with."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.geometry.point_snap import SnapConfig, SnapConfigError
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import PRESETS, PipelineConfig, PipelineConfigError, get_preset
from unilm_nav.engine.pose_repair import RepairConfig, RepairConfigError
from unilm_nav.engine.robots import get_robot
from unilm_nav.engine.synthetic_episode import make_episode

# the pose-repair leg of tests/engine/test_pose_repair.py: a base pose 1.5 m behind the target, out of reach
_FAR_POSE = {"x": -1.5, "y": 0.0, "theta": 0.0, "arm_reach": 0.4, "arm_lift": 0.9}


def _replay(tmp_path, pose=None):
    rows = [
        {"_meta": {"grammar": "qwen3-vl"}},
        {"stage": "view_selection", "text": '{"ID": 2}'},
        {"stage": "affordance", "text": '[{"point_2d": [500, 700], "label": "cup"}]'},
        {"stage": "base_pose", "text": json.dumps(pose or _FAR_POSE)},
    ]
    answers = tmp_path / "answers.jsonl"
    answers.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return create_backend("replay", BackendConfig(answers=str(answers)))


def test_defaults_are_the_settings_the_pipeline_hard_wired_before():
    assert PipelineConfig().snap == SnapConfig() and PipelineConfig().repair == RepairConfig()
    assert SnapConfig().radius_fraction == 0.25 and SnapConfig().place_margin_m == 0.12
    assert RepairConfig().fractions == (0.75, 0.65, 0.85) and RepairConfig().step_deg == 10.0
    for name, preset in PRESETS.items():
        assert preset.snap == SnapConfig() and preset.repair == RepairConfig(), name


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_to_dict_holds_snap_and_repair_and_reads_back(name):
    preset = get_preset(name)
    saved = json.loads(json.dumps(preset.to_dict()))
    assert saved["snap"]["radius_fraction"] == preset.snap.radius_fraction
    assert saved["repair"]["fractions"] == list(preset.repair.fractions)
    assert PipelineConfig.from_dict(saved) == preset


def test_from_dict_refuses_a_field_the_config_does_not_have():
    with pytest.raises(PipelineConfigError, match=r"no field\(s\) \['snapp'\]"):
        PipelineConfig.from_dict({"snapp": {}})


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (
            lambda: PipelineConfig(snap={"radius_fraction": 0.1}),
            PipelineConfigError,
            "PipelineConfig.snap must be a SnapConfig",
        ),
        (
            lambda: PipelineConfig(repair=SnapConfig()),
            PipelineConfigError,
            "PipelineConfig.repair must be a RepairConfig",
        ),
        (lambda: PipelineConfig(sampling=None), PipelineConfigError, "PipelineConfig.sampling"),
        (lambda: PipelineConfig(heading="north"), PipelineConfigError, "PipelineConfig.heading"),
        (
            lambda: PipelineConfig(stage_backends=(("afordance", "x"),)),
            PipelineConfigError,
            r"PipelineConfig.stage_backends: unknown stage 'afordance'; did you mean 'affordance'\?",
        ),
        (lambda: SnapConfig(radius_fraction=0.0), SnapConfigError, "SnapConfig.radius_fraction"),
        (lambda: SnapConfig(horizontal_cos=1.5), SnapConfigError, "SnapConfig.horizontal_cos"),
        (
            lambda: SnapConfig(min_support_height=float("nan")),
            SnapConfigError,
            "SnapConfig.min_support_height",
        ),
        (lambda: SnapConfig(min_object_pixels=2.5), SnapConfigError, "SnapConfig.min_object_pixels"),
        (lambda: RepairConfig(fractions=()), RepairConfigError, "RepairConfig.fractions"),
        (lambda: RepairConfig(fractions=(0.7, 1.2)), RepairConfigError, "RepairConfig.fractions"),
        (lambda: RepairConfig(step_deg=0.0), RepairConfigError, "RepairConfig.step_deg"),
        (lambda: RepairConfig(max_turn_deg=270.0), RepairConfigError, "RepairConfig.max_turn_deg"),
        (lambda: RepairConfig(footprint_margin=-0.1), RepairConfigError, "RepairConfig.footprint_margin"),
        (
            lambda: RepairConfig(footprint_margin=float("inf")),
            RepairConfigError,
            "RepairConfig.footprint_margin",
        ),
    ],
)
def test_bad_values_are_refused_naming_the_field(make, error, match):
    with pytest.raises(error, match=match) as info:
        make()
    assert isinstance(info.value, ValueError)  # callers that caught ValueError still do


def test_the_repair_settings_of_the_config_are_the_ones_the_pipeline_uses(tmp_path):
    robot = get_robot("stretch")
    results = {}
    for fraction in (0.75, 0.85):
        config = PipelineConfig(
            name="pose_repair", pose_repair=True, repair=RepairConfig(fractions=(fraction,))
        )
        result = results[fraction] = Pipeline(_replay(tmp_path), config).run(make_episode("stretch", "pick"))
        assert result.ok, result.failure
        assert result.arm_reach == pytest.approx(fraction * robot.arm.max_reach, abs=1e-6)
        assert result.pipeline_config["repair"]["fractions"] == (fraction,)
    assert results[0.75].world_pose != results[0.85].world_pose


def test_the_snap_settings_of_the_config_reach_snap_point(tmp_path, monkeypatch):
    import unilm_nav.engine.pipeline_steps.affordance_snap as pipeline_module

    seen = []
    real = pipeline_module.snap_point

    def spy(*args):
        seen.append(args[-1])
        return real(*args)

    monkeypatch.setattr(pipeline_module, "snap_point", spy)
    snap = SnapConfig(radius_fraction=0.05, place_margin_m=0.2)
    config = PipelineConfig(name="affordance_snap", affordance_snap=True, snap=snap)
    result = Pipeline(_replay(tmp_path), config).run(make_episode("stretch", "pick"))
    assert seen == [snap]
    assert result.stage("affordance_snap") is not None


def test_every_result_carries_its_whole_config_as_json(tmp_path):
    config = get_preset("zoom_snap_repair")
    result = Pipeline(_replay(tmp_path), config).run(make_episode("stretch", "pick"))
    assert result.pipeline_config == config.to_dict()
    saved = json.loads(json.dumps(result.to_dict()))["pipeline_config"]
    assert PipelineConfig.from_dict(saved) == config
    assert saved["snap"] == json.loads(json.dumps(config.to_dict()["snap"]))
    assert np.isclose(saved["repair"]["footprint_margin"], 0.1)
