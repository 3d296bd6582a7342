"""``serve_bench``'s clients: threads of httpx clients that send chat requests and record every attempt.

Two shapes. :func:`loop_clients`: each client sends one request after another until the phase's time
or request count runs out; a client given ``hang_up_after_s`` leaves each request that long after
sending it (httpx's read timeout: the connection is closed, which the server sees as a disconnect) and
sends the next. :func:`burst_with_retries`: every client sends one request at the same moment (a
barrier), and a refused one (429) waits the server's ``Retry-After`` and sends it again, same id.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from .bench_ledger import CHAT, Attempt, Ledger

RETRY_AFTER_CAP_S = 5.0  # a Retry-After past this is waited only this long (the phase stays bounded)


def post(
    http, url: str, body: dict, request_id: str, attempt: int, read_timeout_s: float, hang_up: bool
) -> Attempt:
    """One attempt; ``hang_up``: a read timeout is the client leaving on purpose, not a lost answer."""
    import httpx

    header_id = f"{request_id}/{attempt}"
    start = time.perf_counter()
    try:
        response = http.post(
            url + CHAT,
            json=dict(body, request_id=request_id),
            headers={"X-Request-Id": header_id},
            timeout=httpx.Timeout(60.0, read=read_timeout_s),
        )
    except httpx.ReadTimeout:
        return Attempt(request_id, attempt, None, None, None, time.perf_counter() - start, hung_up=hang_up)
    except httpx.HTTPError as error:
        return Attempt(
            request_id, attempt, None, None, None, time.perf_counter() - start, error=type(error).__name__
        )
    latency = time.perf_counter() - start
    content = None
    if response.status_code == 200:
        content = response.json()["choices"][0]["message"]["content"]
    return Attempt(
        request_id,
        attempt,
        response.status_code,
        response.headers.get("x-request-id"),
        content,
        latency,
        retry_after=response.headers.get("retry-after"),
        error="" if response.status_code in (200, 429) else f"{response.status_code}: {response.text[:160]}",
    )


def loop_clients(
    url: str,
    body: dict,
    ledger: Ledger,
    clients: int,
    seconds: float,
    *,
    hang_ups: int = 0,
    hang_up_after_s: float = 0.05,
    read_timeout_s: float = 120.0,
) -> float:
    """``clients`` threads (the first ``hang_ups`` of them leave each request after ``hang_up_after_s``)
    for ``seconds`` or until ``ledger`` has issued its limit; returns the phase's wall time in seconds."""
    import httpx

    deadline = time.monotonic() + seconds

    def client(leaves: bool) -> None:
        with httpx.Client() as http:
            while time.monotonic() < deadline:
                rid = ledger.next_id()
                if rid is None:
                    return
                timeout = hang_up_after_s if leaves else read_timeout_s
                ledger.record(post(http, url, body, rid, 0, timeout, hang_up=leaves))

    return _run_threads([lambda leaves=i < hang_ups: client(leaves) for i in range(clients)], seconds)


def burst_with_retries(
    url: str, body: dict, ledger: Ledger, clients: int, attempts: int, read_timeout_s: float = 120.0
) -> float:
    """``clients`` requests sent at once; each refused one retried after ``Retry-After``, at most
    ``attempts`` tries in all. Returns the wall time in seconds."""
    import httpx

    barrier = threading.Barrier(clients)

    def client() -> None:
        rid = ledger.next_id()
        if rid is None:
            return
        with httpx.Client() as http:
            try:
                barrier.wait(30)
            except threading.BrokenBarrierError:
                pass  # a client that could not start in time: the others go on, later than together
            for attempt in range(attempts):
                result = post(http, url, body, rid, attempt, read_timeout_s, hang_up=False)
                ledger.record(result)
                if result.status != 429:
                    return
                time.sleep(min(RETRY_AFTER_CAP_S, _seconds(result.retry_after)))

    return _run_threads([client] * clients, attempts * (RETRY_AFTER_CAP_S + 1))


def _seconds(retry_after: str | None) -> float:
    try:
        return max(0.0, float(retry_after or 1))
    except ValueError:
        return 1.0  # an HTTP date: not what our server sends; wait the default


def _run_threads(targets: list[Callable[[], None]], seconds: float) -> float:
    start = time.perf_counter()
    threads = [threading.Thread(target=target, daemon=True) for target in targets]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(seconds + 180)  # the slowest answer of a loaded server, bounded
    return time.perf_counter() - start
