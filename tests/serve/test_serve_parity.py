"""The openai backend against a real `unilm-nav serve` answers as the in-process transformers backend."""

from __future__ import annotations

import json

import httpx
import pytest
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.formats.types import ImageGeometry
from unilm_nav.engine.pipeline import Pipeline
from unilm_nav.engine.pipeline_config import get_preset
from unilm_nav.engine.serve.protocol import Limits, encode_episode, last_mile_episode
from unilm_nav.engine.synthetic_episode import make_episode


def _metrics(server) -> dict:
    response = httpx.get(
        server.url + "/metrics",
        params={"format": "json"},
        headers={"Authorization": f"Bearer {getattr(server, 'token', '')}"},
        timeout=10,
    )
    response.raise_for_status()
    return response.json()


def test_client_reads_the_servers_resize_rule(client, reference):
    assert client.rule.source == "server"
    assert (client.rule.arch, client.rule.budget) == (reference.checkpoint.arch, reference.budget)
    assert client.coordinate_format == reference.coordinate_format == "qwen2.5-vl"
    assert client.resized_size(333, 250) == reference.resized_size(333, 250) != (333, 250)


@pytest.mark.parametrize("stage", ["view_selection", "affordance"])
def test_greedy_answer_equals_in_process(client, reference, stage_requests, stage):
    request = stage_requests[stage]
    local, remote = reference.generate([request])[0], client.generate([request])[0]
    assert remote.text == local.text
    assert (remote.prompt_tokens, remote.completion_tokens, remote.finish_reason) == (
        local.prompt_tokens,
        local.completion_tokens,
        local.finish_reason,
    )
    assert remote.original_sizes == local.original_sizes and remote.resized_sizes == local.resized_sizes
    assert remote.sampling == local.sampling
    if stage == "affordance":  # absolute pixels of the resized image map back to the same original pixel
        fmt = get_format("qwen2.5-vl")
        geometry = [
            ImageGeometry.from_sizes(g.original_sizes[0], g.resized_sizes[0]) for g in (local, remote)
        ]
        assert fmt.parse(remote.text, geometry[1]).points == fmt.parse(local.text, geometry[0]).points
    else:
        assert get_format("view-id").parse(remote.text, num_views=3).view_id in range(3)


def test_concurrent_requests_share_backend_calls(served, client, reference, stage_requests):
    before = _metrics(served)["batch_sizes"]
    batch = [stage_requests["view_selection"]] * 6
    remote = client.generate(batch)
    after = _metrics(served)["batch_sizes"]
    formed = {int(size): n - before.get(size, 0) for size, n in after.items() if n > before.get(size, 0)}
    assert sum(size * n for size, n in formed.items()) == 6, formed  # each request ran exactly once
    assert max(formed) > 1, f"no batching: {formed}"
    assert [g.text for g in remote] == [g.text for g in reference.generate(batch)]


def test_pipeline_through_the_server_equals_in_process(client, reference):
    episode = make_episode("stretch", "pick", num_views=3, episode_id="parity")
    preset = get_preset("default")
    local, remote = Pipeline(reference, preset).run(episode), Pipeline(client, preset).run(episode)
    assert [(s.name, s.status, s.raw_texts) for s in remote.stages] == [
        (s.name, s.status, s.raw_texts) for s in local.stages
    ]
    assert (remote.status, remote.selected_view, remote.world_pose) == (
        local.status,
        local.selected_view,
        local.world_pose,
    )


def test_last_mile_returns_the_stamped_goal_of_the_in_process_run(served, reference):
    from unilm_nav.engine.api import Navigator

    episode = make_episode("stretch", "place", num_views=3, episode_id="robot-7")
    body = encode_episode(episode, depth="png")
    body["world_frame"] = "odom"
    body["views"] = [dict(v, stamp=[1700000000 + k, 250_000_000]) for k, v in enumerate(body["views"])]
    response = httpx.post(
        served.url + "/v1/last-mile",
        json=body,
        timeout=120,
        headers={"Authorization": f"Bearer {served.token}"},
    )
    assert response.status_code == 200, response.text
    result = response.json()
    expected = (
        Navigator(Pipeline(reference, get_preset("default")))
        .run(last_mile_episode(json.loads(json.dumps(body)), Limits(10**7, 16)))
        .to_dict()
    )
    assert result["status"] == "ok", result["failure"]
    goal = result["nav_goal"]["pose_stamped"]
    assert goal["header"] == {"frame_id": "odom", "stamp": {"sec": 1700000002, "nanosec": 250_000_000}}
    assert goal == expected["nav_goal"]["pose_stamped"]
    assert result["world_pose"] == pytest.approx(expected["world_pose"])
    assert [s["raw_texts"] for s in result["stages"]] == [s["raw_texts"] for s in expected["stages"]]


def test_last_mile_refuses_a_broken_episode_naming_the_field(served):
    body = encode_episode(make_episode("stretch", "pick", num_views=1), depth="png")
    body["views"][0]["T_world_cam"][0][3] += 3.0  # the camera 3 m from where the base pose and mount put it
    response = httpx.post(
        served.url + "/v1/last-mile",
        json=body,
        timeout=30,
        headers={"Authorization": f"Bearer {served.token}"},
    )
    assert response.status_code == 400
    assert "views[0].T_world_cam" in response.json()["error"]["message"]
