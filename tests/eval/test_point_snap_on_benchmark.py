"""The depth snap (``geometry.point_snap``) on real MuJoCo benchmark views, judged by the benchmark's own
checks: a point beside the pick target moves onto it, a place point on a receptacle's rim moves to a
spot the placement check accepts, and the ``affordance_snap`` preset does it inside the pipeline.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.engine.geometry.point_snap import snap_point
from unilm_nav.eval.attribution import place_point_valid
from unilm_nav.eval.baselines import lift


def _legs(smoke_episodes, kind):
    return [leg for episode in smoke_episodes.values() for leg in episode.legs if leg.kind == kind]


def _beside(mask: np.ndarray, support: np.ndarray, gap: int) -> tuple[float, float]:
    """A support pixel ``gap`` px or more from ``mask``, the nearest such one to the mask's centre."""
    import cv2

    outside = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)
    rows, cols = np.nonzero(support & (outside >= gap))
    mr, mc = np.nonzero(mask)
    i = int(np.argmin(np.hypot(rows - mr.mean(), cols - mc.mean())))
    return float(cols[i]) + 0.5, float(rows[i]) + 0.5


def test_pick_point_beside_the_object_moves_onto_it(smoke_episodes):
    legs = _legs(smoke_episodes, "pick")
    assert legs
    for leg in legs:
        view = leg.labels.view.best_view
        entities, info = leg.rendered.views[view].entity_image, leg.rendered.info
        target = entities == info.entity_index(leg.object_name)
        support = entities == info.entity_index(leg.receptacle_name)
        u, v = _beside(target, support, gap=4)
        assert not target[int(v), int(u)]  # the start is a miss, on the table beside the object
        obs = leg.episode.observations[view]
        snap = snap_point("pick", u, v, obs.depth, obs.intrinsics, obs.T_world_cam)
        assert snap.moved, (leg.leg_id, snap.reason)
        su, sv = snap.pixel
        assert target[int(sv), int(su)], (leg.leg_id, snap.reason)
        assert abs(snap.support_height - lift(leg, view, (u, v))[2]) < 0.03  # the table it stands on


def test_place_point_on_the_rim_moves_to_a_valid_spot(smoke_episodes):
    from unilm_nav.data_gen.labels.affordance import distance_inside

    legs = [
        leg
        for leg in _legs(smoke_episodes, "place")
        if leg.labels.relation is None or leg.labels.relation.kind == "on"
    ]
    assert legs
    for leg in legs:
        view = leg.labels.view.best_view
        entities, info = leg.rendered.views[view].entity_image, leg.rendered.info
        top = entities == info.entity_index(leg.receptacle_name)
        rim = np.argwhere((distance_inside(top) > 0) & (distance_inside(top) <= 1.5))
        obs = leg.episode.observations[view]
        heights = [lift(leg, view, (c + 0.5, r + 0.5))[2] for r, c in rim[:: max(1, len(rim) // 40)]]
        surface = info.entity(leg.receptacle_name).surface.height
        r, c = next(
            (r, c) for (r, c), h in zip(rim[:: max(1, len(rim) // 40)], heights) if abs(h - surface) < 0.01
        )
        u, v = c + 0.5, r + 0.5
        assert not place_point_valid(leg, lift(leg, view, (u, v)))  # on the rim: no margin
        snap = snap_point("place", u, v, obs.depth, obs.intrinsics, obs.T_world_cam)
        assert snap.moved, (leg.leg_id, snap.reason)
        assert place_point_valid(leg, lift(leg, view, snap.pixel)), (leg.leg_id, snap.reason)
        assert json.loads(json.dumps(snap.to_dict()))["moved"] is True  # the stage record is JSON


def test_pipeline_preset_snaps_the_grounded_point(tmp_path, smoke_episodes):
    """Through the real pipeline (recorded answers): ``affordance_snap`` moves a point beside the target
    onto it and records the move; the default preset keeps the model's point."""
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.pipeline import Pipeline
    from unilm_nav.engine.pipeline_config import get_preset

    leg = _legs(smoke_episodes, "pick")[0]
    view = leg.labels.view.best_view
    entities, info = leg.rendered.views[view].entity_image, leg.rendered.info
    target = entities == info.entity_index(leg.object_name)
    u, v = _beside(target, entities == info.entity_index(leg.receptacle_name), gap=4)
    height, width = target.shape
    point = [round(u / width * 1000), round(v / height * 1000)]
    rows = [
        {"_meta": {"grammar": "qwen3-vl"}},
        {"stage": "view_selection", "text": json.dumps({"ID": view})},
        {"stage": "affordance", "text": json.dumps([{"point_2d": point, "label": "target"}])},
        {
            "stage": "base_pose",
            "text": json.dumps({"x": 0.3, "y": 0.0, "theta": 0.0, "arm_reach": 0.4, "arm_lift": 0.9}),
        },
    ]
    answers = tmp_path / "answers.jsonl"
    answers.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    results = {}
    for preset in ("default", "affordance_snap"):
        backend = create_backend("replay", BackendConfig(answers=str(answers)))
        results[preset] = Pipeline(backend, get_preset(preset)).run(leg.episode)
        assert results[preset].ok, results[preset].failure
    raw, snapped = results["default"].affordance_pixel, results["affordance_snap"].affordance_pixel
    assert not target[int(raw[1]), int(raw[0])] and target[int(snapped[1]), int(snapped[0])]
    record = next(r for r in results["affordance_snap"].stages if r.name == "affordance_snap")
    assert record.parsed["moved"] and record.parsed["from"] == pytest.approx(list(raw))
    assert "affordance_snap" not in [r.name for r in results["default"].stages]
    saved = json.loads(results["affordance_snap"].write_json(tmp_path / "result.json").read_text())
    assert next(r for r in saved["stages"] if r["name"] == "affordance_snap")["parsed"] == json.loads(
        json.dumps(record.parsed)
    )
