"""Concurrent requests into one backend call: a collection window, a maximum batch, a bounded queue.

Why one thread owns the backend: transformers and vLLM models are not safe to call from several
threads, and one ``generate`` over many requests is what makes them fast (left-padded batches in
transformers, one scheduler step in vLLM). The routes submit ``Request`` objects and wait on
futures; the worker waits until the oldest waiting request is ``window_s`` old or ``max_batch_size``
are waiting, and calls ``backend.generate`` once on them.

What is refused and what is kept apart:
- ``max_queue`` bounds requests admitted and not yet answered; a submission past it raises
  :class:`QueueFull` (the routes answer 429), never a growing backlog.
- A request whose client left is cancelled: skipped if not yet started, its slot freed at once.
- A batch that raises is retried one request at a time, so one bad request (a grammar that does not
  compile) fails alone and the rest of its batch still get their answers. That assumes a ``generate``
  that raises has consumed nothing (the replay backend puts back the answers it took).
- Every admitted request's future ends exactly once (an answer, an error, or cancelled): a backend
  that returns fewer or more generations than it was asked for fails the whole batch, never leaves a
  request waiting forever.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, wait
from dataclasses import dataclass

from ..backends.base import Backend, BackendError
from ..types import Generation, Request
from .metrics import Metrics


class QueueFull(Exception):
    """The queue holds ``limit`` requests already; retry later (HTTP 429)."""

    def __init__(self, limit: int):
        self.limit = limit
        super().__init__(f"the server's queue is full ({limit} requests waiting or running); retry later")


@dataclass
class _Job:
    request: Request
    future: Future
    arrived: float


class Batcher:
    """Owns ``backend``; :meth:`submit` from any thread, one worker thread calls ``generate``."""

    def __init__(
        self,
        backend: Backend,
        *,
        max_batch_size: int = 8,
        window_s: float = 0.01,
        max_queue: int = 64,
        metrics: Metrics | None = None,
    ):
        if max_batch_size < 1 or max_queue < 1 or window_s < 0:
            raise ValueError(
                f"Batcher needs max_batch_size >= 1, max_queue >= 1, window_s >= 0; got {max_batch_size}, "
                f"{max_queue}, {window_s}"
            )
        self.backend = backend
        self.max_batch_size, self.window_s, self.max_queue = max_batch_size, window_s, max_queue
        self.metrics = metrics or Metrics()
        self._cond = threading.Condition()
        self._waiting: deque[_Job] = deque()
        self._admitted = 0  # submitted and not done (waiting, running); cancellation frees a slot at once
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name="unilm-nav-batcher", daemon=True)
        self._thread.start()

    @property
    def depth(self) -> int:
        with self._cond:
            return self._admitted

    def submit(self, requests: Sequence[Request], *, admitted: bool = False) -> list[Future]:
        """One future per request, all admitted or none (``QueueFull``). ``admitted=True`` skips the
        limit: the stage calls of an episode already let in must not be refused half-way."""
        futures = []
        with self._cond:
            if self._closed:
                raise BackendError("the server is shutting down")
            if not admitted and self._admitted + len(requests) > self.max_queue:
                raise QueueFull(self.max_queue)
            now = time.monotonic()
            for request in requests:
                future: Future = Future()
                future.add_done_callback(self._release)
                self._waiting.append(_Job(request, future, now))
                futures.append(future)
            self._admitted += len(requests)
            self._cond.notify_all()
        return futures

    def _release(self, _future: Future) -> None:
        with self._cond:
            self._admitted -= 1

    def _next_batch(self) -> list[_Job] | None:
        with self._cond:
            while True:
                while self._waiting and self._waiting[0].future.cancelled():
                    self._waiting.popleft()
                if self._waiting or self._closed:
                    break
                self._cond.wait()
            if not self._waiting:
                return None
            deadline = self._waiting[0].arrived + self.window_s
            while len(self._waiting) < self.max_batch_size and not self._closed:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._cond.wait(remaining)
            count = min(self.max_batch_size, len(self._waiting))
            batch = [self._waiting.popleft() for _ in range(count)]
        return [job for job in batch if job.future.set_running_or_notify_cancel()]

    def _loop(self) -> None:
        while True:
            batch = self._next_batch()
            if batch is None:
                return
            if batch:
                self._run(batch)

    def _run(self, batch: list[_Job]) -> None:
        self.metrics.record_batch(len(batch))
        try:
            generations = self.backend.generate([job.request for job in batch])
            if len(generations) != len(batch):
                raise BackendError(
                    f"{type(self.backend).__name__}.generate returned {len(generations)} answers for "
                    f"{len(batch)} requests"
                )
        except Exception as error:  # noqa: BLE001 - delivered to the waiting routes, never kills the worker
            if len(batch) == 1:
                batch[0].future.set_exception(error)
                return
            for job in batch:  # find the bad one: the others still get their answers
                self._run([job])
            return
        for job, generation in zip(batch, generations):
            job.future.set_result(generation)

    def close(self, timeout_s: float = 10.0) -> None:
        with self._cond:
            self._closed = True
            for job in self._waiting:
                job.future.cancel()
            self._waiting.clear()
            self._cond.notify_all()
        self._thread.join(timeout_s)


class QueuedBackend(Backend):
    """A ``Backend`` whose ``generate`` goes through a :class:`Batcher`, for pipelines run by the server,
    so an episode's stage calls share batches with every other client's requests."""

    name = "queued"

    def __init__(self, batcher: Batcher, cancelled: threading.Event | None = None):
        self.batcher = batcher
        self.inner = batcher.backend
        self.cancelled = cancelled or threading.Event()

    @property
    def coordinate_format(self) -> str | None:
        return self.inner.coordinate_format

    def resized_size(self, width: int, height: int):
        return self.inner.resized_size(width, height)

    def generate(self, requests: Sequence[Request]) -> list[Generation]:
        if self.cancelled.is_set():
            raise BackendError("the client disconnected")
        futures = self.batcher.submit(requests, admitted=True)
        pending = set(futures)
        while pending:  # wake up now and then to notice a client that left
            _, pending = wait(pending, timeout=0.2)
            if pending and self.cancelled.is_set():
                for future in futures:
                    future.cancel()
                raise BackendError("the client disconnected")
        try:
            return [future.result() for future in futures]
        except BackendError:
            raise
        except Exception as error:
            raise BackendError(f"{type(error).__name__}: {error}") from error
