"""Load test: ``python -m unilm_nav.engine.serve.serve_bench`` starts a server on 127.0.0.1, drives it, stops it.

One client in a loop, then ``--clients`` concurrent clients, each for ``--seconds`` (bounded in time
and in count: ``--max-requests`` per phase). Reports requests/s of each phase and their ratio, p50 /
p99 latency, the batch sizes the server formed (its ``/metrics``), and the accounting that every
request got exactly one answer: every request answered 200, and the requests the backend ran (the
sum of the batch sizes) equal the answers, so none was lost and none ran twice. The model is a tiny
random-weight checkpoint built on the spot
unless ``--model`` names one. (Disconnects and a full queue are tested in ``tests/serve``.)

Figures from this module belong in docs with the command that produced them, not here.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class BenchConfig:
    model: str = ""  # empty: build a tiny qwen3_vl checkpoint in a temporary folder
    clients: int = 16
    seconds: float = 10.0
    max_requests: int = 2000
    max_batch_size: int = 16
    batch_window_ms: float = 20.0
    max_new_tokens: int = 8


@dataclass
class Phase:
    clients: int
    latencies: list[float] = field(default_factory=list)
    statuses: dict[int, int] = field(default_factory=dict)
    elapsed_s: float = 0.0

    @property
    def answered(self) -> int:
        return self.statuses.get(200, 0)

    def summary(self) -> dict:
        ordered = sorted(self.latencies) or [float("nan")]
        return {
            "clients": self.clients,
            "requests": sum(self.statuses.values()),
            "answered": self.answered,
            "statuses": {str(k): v for k, v in sorted(self.statuses.items())},
            "requests_per_s": self.answered / self.elapsed_s if self.elapsed_s else 0.0,
            "p50_s": statistics.median(ordered),
            "p99_s": ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
        }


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


def _drive(url: str, body: dict, clients: int, seconds: float, max_requests: int) -> Phase:
    import httpx

    phase, lock, sent = Phase(clients), threading.Lock(), [0]
    deadline = time.monotonic() + seconds

    def client() -> None:
        with httpx.Client(timeout=120) as http:
            while time.monotonic() < deadline:
                with lock:
                    if sent[0] >= max_requests:
                        return
                    sent[0] += 1
                start = time.perf_counter()
                status = http.post(url + "/v1/chat/completions", json=body).status_code
                with lock:
                    phase.latencies.append(time.perf_counter() - start)
                    phase.statuses[status] = phase.statuses.get(status, 0) + 1

    start = time.perf_counter()
    threads = [threading.Thread(target=client) for _ in range(clients)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(seconds + 180)
    phase.elapsed_s = time.perf_counter() - start
    return phase


def run(cfg: BenchConfig) -> dict:
    import httpx

    from ..backends.base import BackendConfig, create_backend
    from .app import create_app
    from .config import ServeConfig
    from .server import start_in_thread

    with tempfile.TemporaryDirectory(prefix="serve-bench-") as folder:
        model = cfg.model
        if not model:
            from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

            model = str(make_tiny_checkpoint(Path(folder) / "tiny", TinyConfig(arch="qwen3_vl")))
        backend = create_backend(
            "transformers", BackendConfig(model=model, max_batch_size=cfg.max_batch_size)
        )
        serve = ServeConfig(
            model=model,
            max_batch_size=cfg.max_batch_size,
            batch_window_ms=cfg.batch_window_ms,
            max_queue=max(64, 2 * cfg.clients),
        )
        body = _body(224, cfg.max_new_tokens)
        with start_in_thread(create_app(backend, serve)) as running:
            _drive(running.url, body, 1, 60.0, 2)  # warm-up: grammar compiled, first batch run
            before = httpx.get(running.url + "/metrics", params={"format": "json"}, timeout=10).json()
            sequential = _drive(running.url, body, 1, cfg.seconds, cfg.max_requests)
            concurrent = _drive(running.url, body, cfg.clients, cfg.seconds, cfg.max_requests)
            after = httpx.get(running.url + "/metrics", params={"format": "json"}, timeout=10).json()
        backend.close()
    formed = {
        size: n - before["batch_sizes"].get(size, 0)
        for size, n in after["batch_sizes"].items()
        if n > before["batch_sizes"].get(size, 0)
    }
    ran = sum(int(size) * n for size, n in formed.items())
    answered = sequential.answered + concurrent.answered
    report = {
        "sequential": sequential.summary(),
        "concurrent": concurrent.summary(),
        "speedup": (
            concurrent.summary()["requests_per_s"] / sequential.summary()["requests_per_s"]
            if sequential.answered
            else 0.0
        ),
        "batch_sizes": dict(sorted(formed.items(), key=lambda kv: int(kv[0]))),
        "model_calls_for_answers": ran,
        "answers": answered,
        "every_request_answered_once": ran == answered
        and all(set(p.statuses) <= {200} for p in (sequential, concurrent)),
        "config": dataclasses.asdict(cfg),
    }
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    defaults = BenchConfig()
    parser.add_argument("--model", default=defaults.model)
    parser.add_argument("--clients", type=int, default=defaults.clients)
    parser.add_argument("--seconds", type=float, default=defaults.seconds)
    parser.add_argument("--max-requests", type=int, default=defaults.max_requests)
    parser.add_argument("--max-batch-size", type=int, default=defaults.max_batch_size)
    parser.add_argument("--batch-window-ms", type=float, default=defaults.batch_window_ms)
    parser.add_argument("--max-new-tokens", type=int, default=defaults.max_new_tokens)
    args = parser.parse_args(argv)
    report = run(BenchConfig(**vars(args)))
    print(json.dumps(report, indent=2))
    return 0 if report["every_request_answered_once"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
