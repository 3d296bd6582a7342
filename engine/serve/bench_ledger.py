"""``serve_bench``'s books: every HTTP attempt a client made, tallied from the client's side, and the
server's ``/metrics`` counters for the same phase, checked against each other.

The client side is the one that can tell a lost or misrouted answer: each request carries an id (the
body's ``request_id``, ours in the chat protocol) and each HTTP attempt an ``X-Request-Id`` of
``<id>/<attempt>``, which the server echoes. An attempt is *answered* (200), *refused* (429, with
``Retry-After``), *hung up* (the client left on purpose before an answer came), an *error* (any other
status), or *lost* (no HTTP answer although the client waited). *Misrouted*: an answer carrying
another attempt's id, or (replay backend) another request's recorded answer. *Duplicated*: a request
answered 200 more than once, or one attempt id answered twice.

The server side (a ``/metrics`` difference over the phase) must agree: it saw every attempt sent, the
same 429s, answers plus hang-ups equal on both sides (a client that hangs up just after its answer was
sent is an answer to the server), and the model ran exactly the answered requests plus the hung-up
ones it had already started (``ran_anyway``: disconnected and not cancelled).
"""

from __future__ import annotations

import threading
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass

CHAT = "/v1/chat/completions"


@dataclass(frozen=True)
class Attempt:
    """One HTTP attempt of request ``request_id`` (``attempt`` 0 first, then one per retry after a 429)."""

    request_id: str
    attempt: int
    status: int | None  # None: no HTTP answer (hung up, or lost)
    echoed: str | None  # the answer's X-Request-Id
    content: str | None  # choices[0].message.content of a 200
    latency_s: float
    hung_up: bool = False
    retry_after: str | None = None
    error: str = ""

    @property
    def header_id(self) -> str:
        return f"{self.request_id}/{self.attempt}"


class Ledger:
    """The attempts of one phase, recorded from the client threads; ids ``<phase>-<n>``, ``n < limit``."""

    def __init__(self, phase: str, limit: int):
        self.phase, self.limit = phase, limit
        self._lock = threading.Lock()
        self._issued = 0
        self.attempts: list[Attempt] = []

    def next_id(self) -> str | None:
        """A fresh request id, or ``None`` once ``limit`` were issued (the phase's bound in count)."""
        with self._lock:
            if self._issued >= self.limit:
                return None
            self._issued += 1
            return request_id(self.phase, self._issued - 1)

    def record(self, attempt: Attempt) -> None:
        with self._lock:
            self.attempts.append(attempt)

    def tally(self, expected: Callable[[str], str] | None = None) -> dict:
        """The client's counts; ``expected(request_id)`` is the answer a request must get, when known."""
        attempts = list(self.attempts)
        by_request: dict[str, list[Attempt]] = defaultdict(list)
        for a in attempts:
            by_request[a.request_id].append(a)
        echoes = Counter(a.echoed for a in attempts if a.echoed is not None)
        misrouted = sum(
            a.status is not None
            and (
                a.echoed != a.header_id
                or (a.status == 200 and expected is not None and a.content != expected(a.request_id))
            )
            for a in attempts
        )
        answers = {rid: sum(a.status == 200 for a in tries) for rid, tries in by_request.items()}
        final = {rid: max(tries, key=lambda a: a.attempt) for rid, tries in by_request.items()}
        gave_up = sum(a.status == 429 for a in final.values())
        counts = {
            "sent": len(attempts),
            "requests": len(by_request),
            "answered": sum(a.status == 200 for a in attempts),
            "refused_429": sum(a.status == 429 for a in attempts),
            "refused_without_retry_after": sum(a.status == 429 and not a.retry_after for a in attempts),
            "hung_up": sum(a.hung_up for a in attempts),
            "errors": sum(a.status not in (None, 200, 429) for a in attempts),
            "lost": sum(a.status is None and not a.hung_up for a in attempts),
            "duplicated": sum(n - 1 for n in answers.values() if n > 1)
            + sum(n - 1 for n in echoes.values() if n > 1),
            "misrouted": misrouted,
            "retried_through": sum(
                answers[rid] == 1 and any(a.status == 429 for a in tries) for rid, tries in by_request.items()
            ),
            "gave_up": gave_up,
        }
        counts["exactly_once"] = (
            counts["lost"] == counts["duplicated"] == counts["misrouted"] == counts["errors"] == 0
            and counts["refused_without_retry_after"] == 0
            and all(answers[rid] == 1 or final[rid].hung_up or final[rid].status == 429 for rid in by_request)
        )
        counts["errors_seen"] = sorted({a.error for a in attempts if a.error})[:5]
        return counts

    def latencies(self) -> list[float]:
        return [a.latency_s for a in self.attempts if a.status == 200]


def request_id(phase: str, n: int) -> str:
    return f"{phase}-{n:05d}"


def server_tally(before: dict, after: dict, route: str = CHAT) -> dict:
    """What ``/metrics?format=json`` counted between two readings, for ``route``."""

    def diff(field: str) -> int:
        return after[field].get(route, 0) - before[field].get(route, 0)

    statuses = {
        status: n - before["requests"].get(route, {}).get(status, 0)
        for status, n in after["requests"].get(route, {}).items()
    }
    batches = {
        size: n - before["batch_sizes"].get(size, 0)
        for size, n in after["batch_sizes"].items()
        if n > before["batch_sizes"].get(size, 0)
    }
    disconnected, cancelled = diff("disconnected"), diff("cancelled")
    received = sum(statuses.values())
    return {
        "received": received,
        "answered": statuses.get("200", 0),
        "refused_429": statuses.get("429", 0),
        "status_499": statuses.get("499", 0),
        "other": received - sum(statuses.get(s, 0) for s in ("200", "429", "499")),
        "disconnected": disconnected,
        "cancelled": cancelled,
        "ran_anyway": disconnected - cancelled,
        "model_ran": sum(int(size) * n for size, n in batches.items()),
        "batch_sizes": dict(sorted(batches.items(), key=lambda kv: int(kv[0]))),
    }


def cross_check(client: dict, server: dict) -> dict[str, bool]:
    """The client's and the server's books for one phase, line by line (all must hold)."""
    return {
        "server received every attempt sent": server["received"] == client["sent"],
        "same 429s": server["refused_429"] == client["refused_429"],
        "answers + hang-ups agree": server["answered"] + server["disconnected"]
        == client["answered"] + client["hung_up"],
        "every 499 a disconnect": server["status_499"] == server["disconnected"],
        "model ran the answered + ran-anyway only": server["model_ran"]
        == server["answered"] + server["ran_anyway"],
    }
