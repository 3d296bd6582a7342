"""``serve_bench`` against real servers on 127.0.0.1: every phase accounted from both sides, and the
books themselves tested on made-up attempts (a checker that cannot fail proves nothing). No timing is
asserted: the machine is shared."""

from __future__ import annotations

import json

import pytest
from unilm_nav.engine.serve import serve_bench
from unilm_nav.engine.serve.bench_ledger import Attempt, Ledger, cross_check

SHORT = [
    "--clients", "4", "--seconds", "1", "--disconnect-seconds", "1.5", "--hang-ups", "1",
    "--hang-up-after-ms", "50", "--hold-window-ms", "600", "--queue-limit", "2", "--max-requests", "300",
]  # fmt: skip


def _check_phases(report: dict) -> dict:
    phases = {p["phase"]: p for p in report["phases"]}
    assert list(phases) == ["sequential", "concurrent", "disconnect", "full_queue"]
    for name, phase in phases.items():
        client = phase["client"]
        assert client["exactly_once"] and all(phase["checks"].values()), (name, client, phase["checks"])
        assert client["lost"] == client["duplicated"] == client["misrouted"] == client["errors"] == 0, name
        assert client["answered"] > 0, name
    assert phases["sequential"]["client"]["refused_429"] == phases["concurrent"]["client"]["refused_429"] == 0
    disconnect = phases["disconnect"]
    assert disconnect["client"]["hung_up"] > 0 and disconnect["server"]["cancelled"] > 0
    assert disconnect["server"]["disconnected"] <= disconnect["client"]["hung_up"]
    full = phases["full_queue"]["client"]
    assert full["refused_429"] > 0 and full["refused_without_retry_after"] == 0
    assert full["requests"] == full["answered"] == 4 and full["gave_up"] == 0
    assert full["retried_through"] > 0  # a refused request got through on a retry
    assert report["every_request_answered_once"] is True
    return phases


def test_bench_on_replay_accounts_every_phase_and_writes_its_report(tmp_path, capsys):
    out = tmp_path / "report"
    assert serve_bench.main(["--backend", "replay", *SHORT, "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    phases = _check_phases(report)
    assert phases["concurrent"]["server"]["batch_sizes"] == report["batch_sizes"]
    assert (
        sum(int(s) * n for s, n in report["batch_sizes"].items())
        == phases["concurrent"]["client"]["answered"]
    )
    assert {"speedup", "machine", "command", "servers", "config"} <= set(report)
    assert report["servers"]["full_queue"]["max_queue"] == 2
    assert report["command"].startswith("python -m unilm_nav.engine.serve.serve_bench --backend replay")
    for phase in phases.values():
        assert {"requests_per_s", "p50_s", "p99_s", "elapsed_s"} <= set(phase)
    text = (out / "report.md").read_text()
    assert "| phase | sent | answered | 429 | hung up | lost | duplicated |" in text
    for name in phases:
        assert f"| {name} |" in text
    assert "Every request answered exactly once: yes" in text
    assert text in capsys.readouterr().out


@pytest.mark.slow
def test_bench_on_the_tiny_checkpoint(tiny_qwen3_vl, tmp_path):
    cfg = serve_bench.BenchConfig(
        model=tiny_qwen3_vl,
        clients=4,
        seconds=2,
        disconnect_seconds=2,
        hang_ups=1,
        hold_window_ms=600,
        queue_limit=2,
        max_requests=200,
        out=str(tmp_path),
    )
    _check_phases(serve_bench.run(cfg))
    assert (tmp_path / "report.md").exists()


@pytest.mark.parametrize(
    "settings, words",
    [
        ({"clients": 4, "queue_limit": 4}, "more clients than the queue holds"),
        ({"hang_up_after_ms": 300.0, "hold_window_ms": 300.0}, "no request waits"),
        ({"hang_ups": 16}, "--hang-ups"),
        ({"backend": "vllm"}, "transformers or replay"),
    ],
)
def test_settings_that_would_test_nothing_are_refused(settings, words):
    with pytest.raises(ValueError, match=words):
        serve_bench.BenchConfig(**settings)


def _attempt(rid, attempt=0, status=200, echoed=None, content="ok", **more) -> Attempt:
    echoed = f"{rid}/{attempt}" if echoed is None else echoed
    return Attempt(rid, attempt, status, echoed if status else None, content, 0.01, **more)


def _tally(*attempts, expected=None) -> dict:
    ledger = Ledger("t", 100)
    for a in attempts:
        ledger.record(a)
    return ledger.tally(expected)


def test_the_books_flag_lost_duplicated_misrouted_and_missing_retry_after():
    assert _tally(_attempt("a"), _attempt("b"))["exactly_once"]
    lost = _tally(_attempt("a"), _attempt("b", status=None, content=None, error="RemoteProtocolError"))
    assert lost["lost"] == 1 and not lost["exactly_once"] and lost["errors_seen"] == ["RemoteProtocolError"]
    twice = _tally(_attempt("a"), _attempt("a", attempt=1))
    assert twice["duplicated"] == 1 and not twice["exactly_once"]
    echoed_twice = _tally(_attempt("a"), _attempt("b", echoed="a/0"))
    assert echoed_twice["misrouted"] == 1 and echoed_twice["duplicated"] == 1
    wrong_answer = _tally(_attempt("a", content="for b"), expected=lambda rid: f"for {rid}")
    assert wrong_answer["misrouted"] == 1 and not wrong_answer["exactly_once"]
    retried = _tally(_attempt("a", status=429, content=None, retry_after="1"), _attempt("a", attempt=1))
    assert retried["exactly_once"] and retried["retried_through"] == 1 and retried["refused_429"] == 1
    bare_429 = _tally(_attempt("a", status=429, content=None))
    assert bare_429["refused_without_retry_after"] == 1 and not bare_429["exactly_once"]
    hung_up = _tally(_attempt("a", status=None, content=None, hung_up=True))
    assert hung_up["exactly_once"] and hung_up["hung_up"] == 1 and hung_up["lost"] == 0


def test_the_cross_check_flags_a_server_that_disagrees():
    client = {"sent": 5, "answered": 3, "refused_429": 1, "hung_up": 1}
    server = {
        "received": 5,
        "answered": 3,
        "refused_429": 1,
        "status_499": 1,
        "disconnected": 1,
        "cancelled": 1,
        "ran_anyway": 0,
        "model_ran": 3,
    }
    assert all(cross_check(client, server).values())
    ran_twice = cross_check(client, dict(server, model_ran=4))
    assert ran_twice == dict.fromkeys(ran_twice, True) | {"model ran the answered + ran-anyway only": False}
    assert not cross_check(dict(client, sent=6), server)["server received every attempt sent"]
