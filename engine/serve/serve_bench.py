"""Load test: ``python -m unilm_nav.engine.serve.serve_bench`` starts servers on 127.0.0.1, drives them, stops them.

Four phases, each bounded in time and in count (``--max-requests`` per phase):

- ``sequential``: one client, one request after another, for ``--seconds``;
- ``concurrent``: ``--clients`` clients at once, for ``--seconds`` (the same server: requests/s and
  their ratio to ``sequential``, p50 / p99 latency, the batch sizes formed);
- ``disconnect``: ``--clients`` clients for ``--disconnect-seconds``, of which ``--hang-ups`` leave each
  request ``--hang-up-after-ms`` after sending it; the rest must all be answered;
- ``full_queue``: ``--clients`` requests at once against a server of ``--queue-limit``; the excess
  gets 429 with ``Retry-After``, and each refused request is sent again after it until answered.

The last two run on their own servers whose collection window is ``--hold-window-ms``, longer than
the hang-up delay, so a client that leaves does so while its request still waits (the case the
server must cancel) and a burst meets a queue that is still full. One model is loaded once and
served by each server in turn. Every phase is accounted twice (``bench_ledger``): from the client
side, by the id each request carries and the server echoes (``X-Request-Id``), and against the
server's ``/metrics``; ``--backend replay`` also checks each answer's content, one recorded answer per
request id. The model is a tiny random-weight checkpoint built on the spot unless ``--model`` names one.
``--out DIR`` writes ``report.json`` and ``report.md``.

Figures from this module belong in docs with the command that produced them, not here.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from .bench_clients import burst_with_retries, loop_clients
from .bench_ledger import Ledger, cross_check, request_id, server_tally
from .bench_report import markdown

PHASES = ("sequential", "concurrent", "disconnect", "full_queue")


@dataclass(frozen=True)
class BenchConfig:
    backend: str = "transformers"  # or "replay": answers written by the bench, one per request id
    model: str = ""  # transformers: empty builds a tiny qwen3_vl checkpoint in a temporary folder
    clients: int = 16
    seconds: float = 10.0
    disconnect_seconds: float = 5.0
    max_requests: int = 2000
    max_batch_size: int = 16
    batch_window_ms: float = 20.0
    max_new_tokens: int = 8
    hang_ups: int = 4
    hang_up_after_ms: float = 50.0
    hold_window_ms: float = 300.0
    queue_limit: int = 4
    retry_attempts: int = 20
    out: str = ""

    def __post_init__(self) -> None:
        if self.backend not in ("transformers", "replay"):
            raise ValueError(f"--backend must be transformers or replay, got {self.backend!r}")
        if self.clients < 2 or not 0 < self.queue_limit < self.clients:
            raise ValueError(
                f"--clients ({self.clients}) must be >= 2 and --queue-limit ({self.queue_limit}) in "
                "[1, clients): the full-queue phase needs more clients than the queue holds"
            )
        if not 0 <= self.hang_ups < self.clients:
            raise ValueError(f"--hang-ups must be in [0, {self.clients}), got {self.hang_ups}")
        if self.hang_up_after_ms >= self.hold_window_ms:
            raise ValueError(
                f"--hang-up-after-ms ({self.hang_up_after_ms}) must be below --hold-window-ms "
                f"({self.hold_window_ms}), or no request waits when its client leaves"
            )


def command_line(cfg: BenchConfig) -> str:
    """The command that reruns ``cfg``: the module and every setting that differs from its default."""
    defaults = BenchConfig()
    flags = [
        f"--{field.name.replace('_', '-')} {getattr(cfg, field.name)}"
        for field in dataclasses.fields(cfg)
        if getattr(cfg, field.name) != getattr(defaults, field.name)
    ]
    return " ".join(["python -m unilm_nav.engine.serve.serve_bench", *flags])


def expected_answer(rid: str) -> str:
    """The replay answer recorded for request ``rid``: names it, so a misrouted answer shows."""
    return json.dumps({"ID": int(rid.rsplit("-", 1)[1]) % 5, "request": rid})


def _write_answers(path: Path, cfg: BenchConfig) -> Path:
    lines = [json.dumps({"_meta": {"grammar": "qwen3-vl", "arch": "qwen3_vl"}})]
    for phase in ("warmup", *PHASES):
        for n in range(cfg.max_requests if phase != "full_queue" else cfg.clients):
            rid = request_id(phase, n)
            lines.append(json.dumps({"request_id": rid, "text": expected_answer(rid)}))
    path.write_text("\n".join(lines) + "\n")
    return path


def _body(size: int, max_new_tokens: int) -> dict:
    import numpy as np

    from ..backends.openai_backend import png_data_url

    image = np.random.default_rng(0).integers(0, 256, (size, size, 3), dtype=np.uint8)
    return {
        "messages": [
            {
                "role": "user",
                "content": [
                    {"type": "image_url", "image_url": {"url": png_data_url(image)}},
                    {"type": "text", "text": "Which view? Answer with its ID."},
                ],
            }
        ],
        "max_tokens": max_new_tokens,
        "temperature": 0.0,
        "structured_outputs": {"regex": r'\{"ID": [0-4]\}'},
    }


def _metrics(url: str) -> dict:
    import httpx

    return httpx.get(url + "/metrics", params={"format": "json"}, timeout=30).json()


def _settled(url: str, before: dict, sent: int, timeout_s: float = 120.0) -> dict:
    """``/metrics`` once the server has answered all ``sent`` attempts (hung-up ones finish late)."""
    deadline = time.monotonic() + timeout_s
    while True:
        after = _metrics(url)
        if server_tally(before, after)["received"] >= sent and after["queue_depth"] == 0:
            return after
        if time.monotonic() > deadline:
            return after  # the cross-check then says what is missing
        time.sleep(0.05)


def _phase(name: str, ledger: Ledger, elapsed_s: float, clients: int, server: dict, cfg: BenchConfig):
    client = ledger.tally(expected_answer if cfg.backend == "replay" else None)
    ordered = sorted(ledger.latencies()) or [float("nan")]
    checks = cross_check(client, server)
    return {
        "phase": name,
        "clients": clients,
        "elapsed_s": elapsed_s,
        "requests_per_s": client["answered"] / elapsed_s if elapsed_s else 0.0,
        "p50_s": statistics.median(ordered),
        "p99_s": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
        "client": client,
        "server": server,
        "checks": checks,
        "ok": client["exactly_once"] and all(checks.values()),
    }


def _serve(backend, cfg: BenchConfig, model: str, **settings):
    from .app import create_app
    from .config import ServeConfig
    from .server import start_in_thread

    serve = ServeConfig(backend=cfg.backend, model=model, port=0, **settings)  # a free port
    return start_in_thread(create_app(backend, serve), startup_timeout_s=60), serve


def _load(cfg: BenchConfig, folder: Path):
    from ..backends.base import BackendConfig, create_backend

    if cfg.backend == "replay":
        answers = _write_answers(folder / "answers.jsonl", cfg)
        return create_backend("replay", BackendConfig(answers=str(answers))), ""
    model = cfg.model
    if not model:
        from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

        model = str(make_tiny_checkpoint(folder / "tiny", TinyConfig(arch="qwen3_vl")))
    return create_backend(
        "transformers", BackendConfig(model=model, max_batch_size=cfg.max_batch_size)
    ), model


def run(cfg: BenchConfig) -> dict:
    """Every phase on servers started here and stopped again; the report (also written to ``cfg.out``)."""
    load_before = os.getloadavg()
    body = _body(224, cfg.max_new_tokens)
    phases, servers = [], {}
    queue = max(64, 2 * cfg.clients)
    with tempfile.TemporaryDirectory(prefix="serve-bench-") as folder:
        backend, model = _load(cfg, Path(folder))
        try:
            throughput = dict(max_batch_size=cfg.max_batch_size, batch_window_ms=cfg.batch_window_ms)
            running, servers["throughput"] = _serve(backend, cfg, model, max_queue=queue, **throughput)
            with running:
                warmup = Ledger("warmup", 2)  # grammar compiled, first batch run
                loop_clients(running.url, body, warmup, 1, 120.0)
                for name, clients in (("sequential", 1), ("concurrent", cfg.clients)):
                    before, ledger = _metrics(running.url), Ledger(name, cfg.max_requests)
                    elapsed = loop_clients(running.url, body, ledger, clients, cfg.seconds)
                    server = server_tally(before, _settled(running.url, before, len(ledger.attempts)))
                    phases.append(_phase(name, ledger, elapsed, clients, server, cfg))
            held = dict(max_batch_size=cfg.max_batch_size, batch_window_ms=cfg.hold_window_ms)
            running, servers["disconnect"] = _serve(backend, cfg, model, max_queue=queue, **held)
            with running:
                before, ledger = _metrics(running.url), Ledger("disconnect", cfg.max_requests)
                elapsed = loop_clients(
                    running.url,
                    body,
                    ledger,
                    cfg.clients,
                    cfg.disconnect_seconds,
                    hang_ups=cfg.hang_ups,
                    hang_up_after_s=cfg.hang_up_after_ms / 1000.0,
                )
                server = server_tally(before, _settled(running.url, before, len(ledger.attempts)))
                phases.append(_phase("disconnect", ledger, elapsed, cfg.clients, server, cfg))
            running, servers["full_queue"] = _serve(backend, cfg, model, max_queue=cfg.queue_limit, **held)
            with running:
                before, ledger = _metrics(running.url), Ledger("full_queue", cfg.clients)
                elapsed = burst_with_retries(running.url, body, ledger, cfg.clients, cfg.retry_attempts)
                server = server_tally(before, _settled(running.url, before, len(ledger.attempts)))
                phases.append(_phase("full_queue", ledger, elapsed, cfg.clients, server, cfg))
        finally:
            backend.close()
    by_name = {p["phase"]: p for p in phases}
    sequential, concurrent = by_name["sequential"], by_name["concurrent"]
    report = {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "command": command_line(cfg),
        "machine": {
            "cpus": os.cpu_count(),
            "load_before": [round(x, 2) for x in load_before],
            "load_after": [round(x, 2) for x in os.getloadavg()],
        },
        "speedup": concurrent["requests_per_s"] / sequential["requests_per_s"]
        if sequential["requests_per_s"]
        else 0.0,
        "batch_sizes": concurrent["server"]["batch_sizes"],
        "phases": phases,
        "every_request_answered_once": all(p["ok"] for p in phases),
        "servers": {name: dataclasses.asdict(serve) for name, serve in servers.items()},
        "config": dataclasses.asdict(cfg),
    }
    if cfg.out:
        out = Path(cfg.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        (out / "report.md").write_text(markdown(report))
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    defaults = BenchConfig()
    for field in dataclasses.fields(BenchConfig):
        default = getattr(defaults, field.name)
        parser.add_argument("--" + field.name.replace("_", "-"), type=type(default), default=default)
    args = parser.parse_args(argv)
    try:
        cfg = BenchConfig(**vars(args))
    except ValueError as error:
        parser.error(str(error))
    report = run(cfg)
    print(markdown(report) if cfg.out else json.dumps(report, indent=2))
    return 0 if report["every_request_answered_once"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
