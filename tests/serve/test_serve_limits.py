"""What a server refuses, and what one client's trouble costs the others: 401, 413, 429, disconnects,
retries, and the client's typed errors. Every wait is bounded."""

from __future__ import annotations

import base64
import io
import socket
import threading
import time

import httpx
import pytest
from PIL import Image
from unilm_nav.engine.backends import BackendConfig, BackendError, create_backend
from unilm_nav.engine.backends.openai_backend import ServerRequestError


def _auth(server) -> dict:
    return {"Authorization": f"Bearer {server.token}"} if getattr(server, "token", None) else {}


def _metrics(server) -> dict:
    return httpx.get(
        server.url + "/metrics", params={"format": "json"}, headers=_auth(server), timeout=10
    ).json()


def _body(client, request) -> dict:
    return client.body(request)[0]


def _post_all(server, bodies, timeout=60.0) -> list[int]:
    """Send every body at once (one thread each, released together); their HTTP statuses in order."""
    statuses: list = [None] * len(bodies)
    barrier = threading.Barrier(len(bodies))

    def send(i):
        barrier.wait(10)
        statuses[i] = httpx.post(
            server.url + "/v1/chat/completions", json=bodies[i], headers=_auth(server), timeout=timeout
        ).status_code

    threads = [threading.Thread(target=send, args=(i,)) for i in range(len(bodies))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout + 15)
    return statuses


def _wait_until(predicate, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.02)


def test_token_required_everywhere_but_health(served, client, stage_requests):
    body = _body(client, stage_requests["view_selection"])
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": served.token}):
        response = httpx.post(served.url + "/v1/chat/completions", json=body, headers=headers, timeout=30)
        assert response.status_code == 401 and response.headers["www-authenticate"] == "Bearer"
        assert response.json()["error"]["type"] == "authentication_error"
    assert httpx.get(served.url + "/metrics", timeout=10).status_code == 401
    assert httpx.get(served.url + "/health", timeout=10).json()["status"] == "ok"
    with pytest.raises(ServerRequestError) as caught:
        create_backend("openai", BackendConfig(base_url=served.url + "/v1"))  # no --api-key-env
    assert caught.value.status == 401 and caught.value.url == served.url + "/v1/models"


def test_oversize_body_and_image_get_413(served, client, stage_requests):
    declared = 9 << 20  # over the 8 MiB limit: refused from the header, before a byte of the body is read
    with socket.create_connection(("127.0.0.1", int(served.url.rsplit(":", 1)[1])), timeout=10) as sock:
        sock.sendall(
            f"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {served.token}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {declared}\r\n\r\n".encode()
        )
        head = sock.recv(4096).decode()
    assert head.startswith("HTTP/1.1 413")
    buffer = io.BytesIO()
    Image.new("RGB", (1100, 1000)).save(buffer, format="PNG")  # 1.1 Mpx, a few kB: over the 1 Mpx image limit
    body = _body(client, stage_requests["view_selection"])
    body["messages"][0]["content"][0]["image_url"]["url"] = (
        "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode()
    )
    response = httpx.post(served.url + "/v1/chat/completions", json=body, headers=_auth(served), timeout=30)
    assert response.status_code == 413 and "1100x1000" in response.json()["error"]["message"]


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda b: b.update(n=2), "n=1"),
        (lambda b: b.update(stream=True), "stream"),
        (
            lambda b: b["messages"][0]["content"][0]["image_url"].update(url="http://example.invalid/a.png"),
            "fetches nothing",
        ),
        (
            lambda b: b.update(structured_outputs={"grammar": "root ::= [", "regex": "a"}),
            "one output constraint",
        ),
        (lambda b: b.update(model="another-model"), "not served here"),
    ],
)
def test_malformed_chat_requests_are_refused_by_field(served, client, stage_requests, change, words):
    body = _body(client, stage_requests["view_selection"])
    change(body)
    response = httpx.post(served.url + "/v1/chat/completions", json=body, headers=_auth(served), timeout=30)
    assert response.status_code in (400, 404) and words in response.json()["error"]["message"]


def test_a_grammar_that_does_not_compile_fails_alone(served, client, stage_requests):
    good = _body(client, stage_requests["view_selection"])
    bad = dict(good, structured_outputs={"grammar": "root ::= ( unclosed"})
    assert sorted(_post_all(served, [good, bad, good])) == [200, 200, 400]


def test_full_queue_answers_429_and_the_admitted_all_answer(queue_server, client, stage_requests):
    body = _body(client, stage_requests["view_selection"])
    statuses = _post_all(queue_server, [body] * 5)
    assert sorted(statuses) == [200, 200, 200, 429, 429], statuses
    refused = httpx.Client(timeout=30)
    try:
        holders = [
            threading.Thread(
                target=refused.post, args=(queue_server.url + "/v1/chat/completions",), kwargs={"json": body}
            )
            for _ in range(3)
        ]
        for t in holders:
            t.start()
        _wait_until(lambda: httpx.get(queue_server.url + "/health", timeout=5).json()["queue_depth"] == 3)
        no_retry = create_backend("openai", BackendConfig(base_url=queue_server.url, max_retries=0))
        with pytest.raises(ServerRequestError) as caught:
            no_retry.generate([stage_requests["view_selection"]])
        assert caught.value.status == 429 and caught.value.url.endswith("/v1/chat/completions")
        assert isinstance(caught.value, BackendError)
        patient = create_backend(
            "openai",
            BackendConfig(base_url=queue_server.url, max_retries=6, extra=(("retry_backoff_s", 0.2),)),
        )
        before = _metrics(queue_server)["requests"]["/v1/chat/completions"].get("429", 0)
        answer = patient.generate([stage_requests["view_selection"]])[0]  # waits out the queue with backoff
        assert answer.text
        assert _metrics(queue_server)["requests"]["/v1/chat/completions"]["429"] > before
        for t in holders:
            t.join(60)
    finally:
        refused.close()


def test_a_client_that_hangs_up_costs_nobody_their_answer(queue_server, client, reference, stage_requests):
    request = stage_requests["affordance"]
    body = _body(client, request)
    before = _metrics(queue_server)
    with pytest.raises(httpx.ReadTimeout):  # hangs up while its request waits in the 1.5 s window
        httpx.post(queue_server.url + "/v1/chat/completions", json=body, timeout=httpx.Timeout(10, read=0.3))
    _wait_until(
        lambda: (
            _metrics(queue_server)["disconnected"].get("/v1/chat/completions", 0)
            == before["disconnected"].get("/v1/chat/completions", 0) + 1
        )
    )
    others = create_backend("openai", BackendConfig(base_url=queue_server.url, max_retries=0))
    answers = others.generate([request] * 3)  # a queue of 3: the slot of the one that left is free again
    expected = reference.generate([request])[0].text
    assert [a.text for a in answers] == [expected] * 3
    after = _metrics(queue_server)
    ran = sum(
        int(size) * (n - before["batch_sizes"].get(size, 0)) for size, n in after["batch_sizes"].items()
    )
    assert ran == 3  # the request of the client that left never reached the model


def test_no_server_is_a_typed_error_naming_the_url(stage_requests):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # closed again: nothing listens there
    url = f"http://127.0.0.1:{port}"
    with pytest.raises(ServerRequestError) as caught:
        create_backend(
            "openai", BackendConfig(base_url=url, max_retries=2, extra=(("retry_backoff_s", 0.01),))
        )
    assert (
        caught.value.status is None and caught.value.attempts == 3 and caught.value.url == url + "/v1/models"
    )
    assert "ConnectError" in str(caught.value)


def test_missing_settings_are_backend_errors(monkeypatch):
    with pytest.raises(BackendError, match="--base-url"):
        create_backend("openai", BackendConfig())
    monkeypatch.delenv("UNILM_NAV_UNSET_TOKEN", raising=False)
    with pytest.raises(BackendError, match="UNILM_NAV_UNSET_TOKEN"):
        create_backend(
            "openai", BackendConfig(base_url="http://127.0.0.1:9", api_key_env="UNILM_NAV_UNSET_TOKEN")
        )
