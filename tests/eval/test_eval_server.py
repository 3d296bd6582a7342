"""``unilm-nav eval --backend openai --base-url URL``: the benchmark as clients of one real
``unilm-nav serve`` on 127.0.0.1 (the replay backend on the label answers, keyed by request id, so
any number of clients in any order get the same answers) scores like the in-process backend; with
``--workers 2`` each spawned worker is a client; a server that is not there fails the run by name."""

from __future__ import annotations

import contextlib
import json
import socket

import pytest
from unilm_nav.engine.cli import main

SCALE = "0.5"
EPISODES = 2


@contextlib.contextmanager
def replay_server(answers: str):
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.serve.app import create_app
    from unilm_nav.engine.serve.config import ServeConfig
    from unilm_nav.engine.serve.server import start_in_thread

    backend = create_backend("replay", BackendConfig(answers=answers))
    running = start_in_thread(
        create_app(
            backend,
            ServeConfig(backend="replay", answers=answers, served_model_name="replayed", batch_window_ms=20),
        )
    )
    try:
        yield running
    finally:
        running.stop()


@pytest.fixture(scope="module")
def label_answers(tmp_path_factory):
    from unilm_nav.eval.answers import write_answers
    from unilm_nav.eval.episodes import EpisodeSettings
    from unilm_nav.eval.splits import get_split, stratified_subset

    return str(
        write_answers(
            tmp_path_factory.mktemp("answers") / "answers.jsonl",
            stratified_subset(get_split("smoke"), EPISODES),
            EpisodeSettings(image_scale=float(SCALE)),
        )
    )


@pytest.fixture(scope="module")
def in_process(label_answers, tmp_path_factory):
    out = tmp_path_factory.mktemp("in_process") / "run"
    assert main(_eval_args(out, "--backend", "replay", "--answers", label_answers)) == 0
    return out


def _eval_args(out, *extra) -> list[str]:
    return [
        "eval",
        "--split",
        "smoke",
        "--episodes",
        str(EPISODES),
        "--image-scale",
        SCALE,
        "--batch",
        "1",
        "--no-progress",
        "--out",
        str(out),
        *extra,
    ]


def _scored(folder) -> dict:
    metrics = json.loads((folder / "metrics.json").read_text())
    return {k: v for k, v in metrics.items() if k not in ("latency_s", "method")}


def _rows(folder) -> list[dict]:
    rows = []
    for line in (folder / "predictions.jsonl").read_text().splitlines():
        row = json.loads(line)
        for key in ("stage_latency_s", "method"):
            row.pop(key)
        row["details"].pop("seconds")
        for leg in row["legs"]:
            leg.pop("stage_latency_s")
        rows.append(row)
    return sorted(rows, key=lambda row: row["key"])


def _same_as_in_process(served, in_process) -> None:
    assert json.loads((served / "metrics.json").read_text())["method"] == "default/openai"
    assert _scored(served) == _scored(in_process)
    assert _scored(served)["success_rates"]["all"] == 1.0  # the label answers through the whole pipeline
    assert _rows(served) == _rows(in_process)  # raw answers, pixels, poses and execution, leg by leg


def test_eval_as_a_client_of_a_server_scores_like_in_process(label_answers, in_process, tmp_path):
    with replay_server(label_answers) as server:
        out = tmp_path / "served"
        assert (
            main(_eval_args(out, "--backend", "openai", "--base-url", server.url, "--max-in-flight", "4"))
            == 0
        )
    _same_as_in_process(out, in_process)
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["base_url"] == server.url and "base_url" not in json.dumps(config["resolved"])


@pytest.mark.slow  # each spawned worker imports torch (the resize rule), as in test_runner.py's 2-worker test
def test_two_workers_are_two_clients_of_one_server(label_answers, in_process, tmp_path):
    with replay_server(label_answers) as server:
        out = tmp_path / "served"
        assert main(_eval_args(out, "--backend", "openai", "--base-url", server.url, "--workers", "2")) == 0
        served_requests = json.loads(
            __import__("httpx").get(server.url + "/metrics?format=json", timeout=10).text
        )
    _same_as_in_process(out, in_process)
    assert json.loads((out / "timing.json").read_text())["workers"] == 2
    assert "/v1/chat/completions" in json.dumps(served_requests)


def test_a_server_that_is_not_there_fails_the_workers_by_name(tmp_path, capsys):
    """A worker that cannot build its backend fails the run (one line, exit 2) instead of being
    restarted forever by the process pool."""
    with socket.socket() as sock:  # a port nobody listens on once closed
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    code = main(
        _eval_args(
            tmp_path / "none",
            "--backend",
            "openai",
            "--base-url",
            url,
            "--max-retries",
            "0",
            "--workers",
            "2",
        )
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "an eval worker could not build 'default/openai'" in err and f"{url}/v1/models: no answer" in err


def test_demo_as_a_client_of_a_server(label_answers, tmp_path, capsys):
    """``unilm-nav demo --backend openai``: the server's model answers; nothing is read from a local checkpoint."""
    with replay_server(label_answers) as server:
        assert (
            main(
                [
                    "demo",
                    "--backend",
                    "openai",
                    "--base-url",
                    server.url,
                    "--image-scale",
                    SCALE,
                    "--out",
                    str(tmp_path / "demo"),
                ]
            )
            == 0
        )
    record = json.loads((tmp_path / "demo" / "result.json").read_text())
    assert record["success"] is True and record["model"]["method"] == "default/openai"
    assert record["config"]["client"]["base_url"] == server.url and record["model"]["recommended_by"] is None
    assert capsys.readouterr().out.startswith("demo smoke/0 stretch pick: SUCCESS")
