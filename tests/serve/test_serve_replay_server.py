"""A server over the replay backend (fast, exact answers): a failed batch retried one request at a time
still answers every good request; ``X-Request-Id`` is echoed; a client that leaves mid-body is a disconnect.

The first bug this pins: the replay backend popped each request's recorded answer as it went, so when a
later request in the same batch had none and the batch raised, the batcher's one-by-one retry found
the earlier answers gone and failed requests that had answers on file (an answer lost per good request).
"""

from __future__ import annotations

import json
import socket
import threading
import time

import httpx
import pytest


def _start(tmp_path, **settings):
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.serve.app import create_app
    from unilm_nav.engine.serve.config import ServeConfig
    from unilm_nav.engine.serve.server import start_in_thread

    answers = tmp_path / "answers.jsonl"
    lines = [{"_meta": {"grammar": "qwen3-vl", "arch": "qwen3_vl"}}]
    lines += [{"request_id": rid, "text": f'{{"answer for": "{rid}"}}'} for rid in ("good-a", "good-b")]
    lines += [{"stage": "ordered", "text": f'{{"ordered": {n}}}'} for n in (1, 2)]
    answers.write_text("".join(json.dumps(line) + "\n" for line in lines))
    backend = create_backend("replay", BackendConfig(answers=str(answers)))
    return start_in_thread(create_app(backend, ServeConfig(backend="replay", max_queue=8, **settings)))


@pytest.fixture()
def trio_server(tmp_path):
    """Batches of exactly 3: a batch closes when its third request arrives (the 30 s window is only a
    bound), so three requests sent one after another meet in one backend call however slow the machine."""
    with _start(tmp_path, batch_window_ms=30_000, max_batch_size=3) as running:
        yield running


@pytest.fixture()
def replay_server(tmp_path):
    with _start(tmp_path, batch_window_ms=0, max_batch_size=8) as running:
        yield running


def _send_in_order(url: str, bodies: list[dict]) -> list[httpx.Response]:
    """Post ``bodies`` so they queue in this order (each waits until the one before is in the queue)."""
    responses: list = [None] * len(bodies)

    def post(i):
        responses[i] = httpx.post(url + "/v1/chat/completions", json=bodies[i], timeout=30)

    threads = []
    for i in range(len(bodies)):
        threads.append(threading.Thread(target=post, args=(i,)))
        threads[-1].start()
        deadline = time.monotonic() + 10
        while i < len(bodies) - 1 and httpx.get(url + "/health", timeout=5).json()["queue_depth"] < i + 1:
            assert time.monotonic() < deadline, "a request never reached the queue"
            time.sleep(0.01)
    for thread in threads:
        thread.join(40)
    return responses


def _chat(**fields) -> dict:
    return {"messages": [{"role": "user", "content": "which view?"}], "max_tokens": 8, **fields}


def test_a_failed_batch_retried_one_by_one_keeps_the_good_answers(trio_server):
    replay_server = trio_server
    # by request id: the bad request (no answer on file, none for its stage) comes last in the batch
    by_id = _send_in_order(
        replay_server.url,
        [_chat(request_id="good-a"), _chat(request_id="good-b"), _chat(request_id="no-such", stage="none")],
    )
    assert [r.status_code for r in by_id] == [200, 200, 400], [r.text for r in by_id]
    assert [r.json()["choices"][0]["message"]["content"] for r in by_id[:2]] == [
        '{"answer for": "good-a"}',
        '{"answer for": "good-b"}',
    ]
    assert "no recorded answer left for stage 'none'" in by_id[2].json()["error"]["message"]
    # by stage order: the retry must hand out the same answers, in the same order, not the next ones
    ordered = _send_in_order(
        replay_server.url, [_chat(stage="ordered"), _chat(stage="ordered"), _chat(stage="none")]
    )
    assert [r.status_code for r in ordered] == [200, 200, 400], [r.text for r in ordered]
    assert [r.json()["choices"][0]["message"]["content"] for r in ordered[:2]] == [
        '{"ordered": 1}',
        '{"ordered": 2}',
    ]
    batches = httpx.get(replay_server.url + "/metrics", params={"format": "json"}, timeout=5).json()
    assert batches["batch_sizes"]["3"] == 2  # each trio did reach the backend as one batch, and failed there


def test_every_answer_carries_the_request_id(replay_server):
    tagged = httpx.post(
        replay_server.url + "/v1/chat/completions",
        json=_chat(request_id="good-a"),
        headers={"X-Request-Id": "robot-7/0"},
        timeout=30,
    )
    assert tagged.status_code == 200 and tagged.headers["x-request-id"] == "robot-7/0"
    refused = httpx.post(replay_server.url + "/v1/chat/completions", content=b"{", timeout=30)
    assert refused.status_code == 400 and len(refused.headers["x-request-id"]) == 32  # none sent: a fresh one
    assert (
        httpx.get(replay_server.url + "/health", headers={"X-Request-Id": "h"}, timeout=5).headers[
            "x-request-id"
        ]
        == "h"
    )


def test_a_client_that_leaves_mid_body_is_a_disconnect_not_a_server_error(replay_server):
    def metrics():
        return httpx.get(replay_server.url + "/metrics", params={"format": "json"}, timeout=5).json()

    before = metrics()
    host, port = replay_server.url.rsplit("/", 1)[1].split(":")
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall(
            b"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 1000\r\n\r\n" + b'{"messages": ['
        )  # 14 of the 1000 bytes promised, then gone
    deadline = time.monotonic() + 20
    while metrics()["requests"].get("/v1/chat/completions", {}).get("499", 0) == before["requests"].get(
        "/v1/chat/completions", {}
    ).get("499", 0):
        assert time.monotonic() < deadline, metrics()["requests"]
        time.sleep(0.02)
    after = metrics()
    route = "/v1/chat/completions"
    assert after["requests"][route].get("500", 0) == before["requests"].get(route, {}).get("500", 0)
    assert after["disconnected"][route] == before["disconnected"].get(route, 0) + 1
    assert after["cancelled"][route] == before["cancelled"].get(route, 0) + 1
