"""What ``/metrics`` reports: request counts by route and status, latency histograms, batch sizes,
clients that left (and how many of their requests were cancelled before the model ran them).

Why written here rather than with ``prometheus_client``: four counters and two histograms are a
page of code, and the JSON form (``/metrics?format=json``) is what tests and ``serve_bench`` read;
the text form is Prometheus' exposition format (``# TYPE`` lines, cumulative ``_bucket{le=...}``,
``_sum``, ``_count``) so a Prometheus server can scrape it as it is. Thread-safe: the routes (event
loop) and the batcher (its own thread) both record.
"""

from __future__ import annotations

import threading
from collections import Counter, defaultdict
from collections.abc import Callable

LATENCY_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0)
BATCH_BUCKETS = (1, 2, 4, 8, 16, 32, 64, 128)
PREFIX = "unilm_nav_serve"


class Histogram:
    """Observations counted into cumulative buckets (upper bounds), with their sum and count."""

    def __init__(self, buckets: tuple[float, ...]):
        self.buckets = tuple(buckets)
        self.counts = [0] * len(self.buckets)
        self.total = 0.0
        self.count = 0

    def observe(self, value: float) -> None:
        for index, bound in enumerate(self.buckets):
            if value <= bound:
                self.counts[index] += 1
        self.total += value
        self.count += 1

    def to_dict(self) -> dict:
        return {
            "count": self.count,
            "sum": self.total,
            "buckets": {_number(b): c for b, c in zip(self.buckets, self.counts)},
        }

    def exposition(self, name: str, labels: str = "") -> list[str]:
        sep = "," if labels else ""
        lines = [
            f'{name}_bucket{{{labels}{sep}le="{_number(b)}"}} {c}' for b, c in zip(self.buckets, self.counts)
        ]
        lines.append(f'{name}_bucket{{{labels}{sep}le="+Inf"}} {self.count}')
        suffix = f"{{{labels}}}" if labels else ""
        return lines + [f"{name}_sum{suffix} {self.total}", f"{name}_count{suffix} {self.count}"]


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))


class Metrics:
    """The server's counters; ``queue_depth`` is read from the batcher when reported."""

    def __init__(self, queue_depth: Callable[[], int] = lambda: 0):
        self._lock = threading.Lock()
        self.queue_depth = queue_depth
        self.requests: Counter = Counter()  # (route, status) -> count
        self.disconnected: Counter = Counter()  # route -> clients gone before their answer
        self.cancelled: Counter = Counter()  # route -> of those, requests cancelled before the model ran them
        self.latency: dict[str, Histogram] = defaultdict(lambda: Histogram(LATENCY_BUCKETS_S))
        self.batch_sizes: Counter = Counter()  # size -> backend calls of that size
        self.batch_histogram = Histogram(BATCH_BUCKETS)

    def record_request(self, route: str, status: int, seconds: float) -> None:
        with self._lock:
            self.requests[(route, int(status))] += 1
            self.latency[route].observe(seconds)

    def record_disconnect(self, route: str, cancelled: bool = False) -> None:
        with self._lock:
            self.disconnected[route] += 1
            if cancelled:
                self.cancelled[route] += 1

    def record_batch(self, size: int) -> None:
        with self._lock:
            self.batch_sizes[int(size)] += 1
            self.batch_histogram.observe(size)

    def to_dict(self) -> dict:
        with self._lock:
            requests: dict[str, dict[str, int]] = defaultdict(dict)
            for (route, status), count in sorted(self.requests.items()):
                requests[route][str(status)] = count
            return {
                "requests": dict(requests),
                "disconnected": dict(self.disconnected),
                "cancelled": dict(self.cancelled),
                "latency_seconds": {route: h.to_dict() for route, h in sorted(self.latency.items())},
                "batch_sizes": {str(size): n for size, n in sorted(self.batch_sizes.items())},
                "batch_size": self.batch_histogram.to_dict(),
                "queue_depth": int(self.queue_depth()),
            }

    def exposition(self) -> str:
        """The Prometheus text format (version 0.0.4)."""
        with self._lock:
            lines = [
                f"# HELP {PREFIX}_requests_total HTTP requests answered, by route and status.",
                f"# TYPE {PREFIX}_requests_total counter",
            ]
            lines += [
                f'{PREFIX}_requests_total{{route="{r}",status="{s}"}} {n}'
                for (r, s), n in sorted(self.requests.items())
            ]
            lines += [
                f"# HELP {PREFIX}_disconnected_total Clients that left before their answer.",
                f"# TYPE {PREFIX}_disconnected_total counter",
            ]
            lines += [
                f'{PREFIX}_disconnected_total{{route="{r}"}} {n}'
                for r, n in sorted(self.disconnected.items())
            ]
            lines += [
                f"# HELP {PREFIX}_cancelled_total Requests of clients that left, cancelled before the model ran them.",
                f"# TYPE {PREFIX}_cancelled_total counter",
            ]
            lines += [
                f'{PREFIX}_cancelled_total{{route="{r}"}} {n}' for r, n in sorted(self.cancelled.items())
            ]
            lines += [
                f"# HELP {PREFIX}_request_latency_seconds Time from request to answer.",
                f"# TYPE {PREFIX}_request_latency_seconds histogram",
            ]
            for route, histogram in sorted(self.latency.items()):
                lines += histogram.exposition(f"{PREFIX}_request_latency_seconds", f'route="{route}"')
            lines += [
                f"# HELP {PREFIX}_batch_size Requests per backend call.",
                f"# TYPE {PREFIX}_batch_size histogram",
            ]
            lines += self.batch_histogram.exposition(f"{PREFIX}_batch_size")
            lines += [
                f"# HELP {PREFIX}_queue_depth Requests admitted and not yet answered.",
                f"# TYPE {PREFIX}_queue_depth gauge",
                f"{PREFIX}_queue_depth {int(self.queue_depth())}",
            ]
        return "\n".join(lines) + "\n"
