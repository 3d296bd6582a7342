"""The ASGI app of ``unilm-nav serve``: routes, bearer token, body limits, metrics, disconnects.

Routes: ``POST /v1/chat/completions`` (OpenAI's format, ``protocol``), ``POST /v1/last-mile`` (an
episode in, the result JSON with its stamped goal out), ``GET /v1/models`` (with our resize rule
under ``unilm_nav``, which the openai backend reads), ``GET /health`` (no token needed) and
``GET /metrics`` (Prometheus text; ``?format=json``).

A client that disconnects is noticed while its request waits (the ASGI ``http.disconnect``
message): its queued request is cancelled and its slot freed, an episode's pipeline stops at its
next stage; nobody else's request is touched (``batching``).

Every response carries ``X-Request-Id``: the request's own header echoed, or a fresh id when it sent
none (as vLLM's server does), so a client can match each answer to the request it sent.
"""

from __future__ import annotations

import asyncio
import json
import secrets
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, PlainTextResponse
from starlette.requests import ClientDisconnect

from ..backends.base import Backend, BackendError
from .batching import Batcher, QueuedBackend, QueueFull
from .config import ServeConfig
from .metrics import Metrics
from .protocol import Limits, RequestProblem, chat_request, chat_response, last_mile_episode

OPEN_ROUTES = ("/health",)
DISCONNECTED = 499  # nginx's "client closed request": what the metrics count for a client that left


def describe_backend(backend: Backend) -> dict | None:
    """The resize rule and answer grammar the openai backend needs, from a loaded backend."""
    checkpoint = getattr(backend, "checkpoint", None)
    arch = getattr(checkpoint, "arch", None) or getattr(backend, "arch", None)
    budget = getattr(backend, "budget", None)
    rule = getattr(backend, "rule", None)  # an openai backend served again
    if rule is not None:
        arch, budget = rule.arch, rule.budget
    if arch is None or budget is None:
        return None
    return {
        "arch": arch,
        "min_pixels": budget.min_pixels,
        "max_pixels": budget.max_pixels,
        "coordinate_format": backend.coordinate_format,
        "thinking": bool(getattr(backend, "thinking", False)),
        "grammar_fields": ["structured_outputs", "guided_grammar"],
    }


class _Guard:
    """Pure ASGI middleware: bearer token (401), declared body size (413), per-route metrics, and the
    ``X-Request-Id`` echo."""

    def __init__(self, app, metrics: Metrics, token: str | None, max_request_bytes: int):
        self.app, self.metrics, self.token, self.max_request_bytes = app, metrics, token, max_request_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start, route, status = time.perf_counter(), scope["path"], [500]
        raw_headers = scope.get("headers", [])
        request_id = next((v for k, v in raw_headers if k.lower() == b"x-request-id"), None)
        request_id = request_id or uuid.uuid4().hex.encode()

        async def counted_send(message):
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                message = dict(message, headers=[*message.get("headers", []), (b"x-request-id", request_id)])
            await send(message)

        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in raw_headers}
        problem = None
        if self.token and route not in OPEN_ROUTES:
            given = headers.get("authorization", "")
            if not (
                given.startswith("Bearer ")
                and secrets.compare_digest(given[7:].encode(), self.token.encode())
            ):
                problem = RequestProblem(
                    401, "missing or wrong bearer token (Authorization: Bearer TOKEN)", "authentication_error"
                )
        declared = headers.get("content-length", "")
        if problem is None and declared.isdigit() and int(declared) > self.max_request_bytes:
            problem = _too_large(int(declared), self.max_request_bytes)
        try:
            if problem is not None:
                await _send_json(
                    counted_send,
                    problem.status,
                    problem.to_dict(),
                    [(b"www-authenticate", b"Bearer")] if problem.status == 401 else [],
                )
            else:
                await self.app(scope, receive, counted_send)
        finally:
            self.metrics.record_request(route, status[0], time.perf_counter() - start)


def _too_large(size: int, limit: int) -> RequestProblem:
    return RequestProblem(
        413,
        f"the body is {size} bytes, over this server's limit of {limit} (--max-request-mb)",
        "request_too_large",
    )


async def _send_json(send, status: int, payload: dict, headers: list | None = None) -> None:
    body = json.dumps(payload).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *(headers or []),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


async def _disconnected(receive) -> None:
    """Returns when the client has gone (after the body is read, the next message is the disconnect)."""
    while (await receive())["type"] != "http.disconnect":
        pass


def create_app(backend: Backend, cfg: ServeConfig, token: str | None = None) -> _Guard:
    """The ASGI app serving ``backend`` (already loaded) with ``cfg``'s batching and limits; it has
    ``batcher``, ``metrics`` and ``close()`` (stops the batcher; the backend stays the caller's)."""
    from ..api import Navigator
    from ..pipeline import Pipeline
    from ..pipeline_config import get_preset

    metrics = Metrics()
    batcher = Batcher(
        backend,
        max_batch_size=cfg.max_batch_size,
        window_s=cfg.batch_window_ms / 1000.0,
        max_queue=cfg.max_queue,
        metrics=metrics,
    )
    metrics.queue_depth = lambda: batcher.depth
    limits = Limits(cfg.max_image_pixels, cfg.max_images)
    preset = get_preset(cfg.preset)
    model_name = cfg.served_model_name or cfg.model or backend.name
    episodes = ThreadPoolExecutor(max_workers=cfg.max_queue, thread_name_prefix="unilm-nav-episode")
    episodes_lock, episodes_running = threading.Lock(), [0]
    app = FastAPI(title="unilm-nav serve", docs_url=None, redoc_url=None, openapi_url=None)

    def problem_response(problem: RequestProblem) -> JSONResponse:
        headers = {"Retry-After": "1"} if problem.status == 429 else None
        return JSONResponse(problem.to_dict(), status_code=problem.status, headers=headers)

    async def read_json(request: Request):
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > cfg.max_request_bytes:
                raise _too_large(size, cfg.max_request_bytes)
            chunks.append(chunk)
        try:
            return json.loads(b"".join(chunks))
        except (ValueError, UnicodeDecodeError) as error:
            raise RequestProblem(400, f"the body is not JSON: {error}") from None

    async def answer_or_gone(request: Request, future, on_gone) -> object:
        """``future``'s result, or ``None`` after ``on_gone()`` if the client left first; ``on_gone``
        returns whether the request was cancelled before it reached the model."""
        answer = asyncio.wrap_future(future)
        gone = asyncio.ensure_future(_disconnected(request.receive))
        await asyncio.wait({answer, gone}, return_when=asyncio.FIRST_COMPLETED)
        if answer.done():
            gone.cancel()
            return answer.result()
        cancelled = bool(on_gone())
        metrics.record_disconnect(request.url.path, cancelled=cancelled)
        return None

    def gone() -> JSONResponse:
        return JSONResponse({"error": {"message": "client disconnected"}}, status_code=DISCONNECTED)

    def failure(error: Exception, route: str) -> JSONResponse:
        if isinstance(error, ClientDisconnect):  # left while its body was read: it never reached the queue
            metrics.record_disconnect(route, cancelled=True)
            return gone()
        if isinstance(error, RequestProblem):
            return problem_response(error)
        if isinstance(error, QueueFull):
            return problem_response(RequestProblem(429, str(error), "rate_limit_error"))
        if isinstance(error, (BackendError, ValueError)):
            return problem_response(RequestProblem(400, f"{type(error).__name__}: {error}", "backend_error"))
        return problem_response(RequestProblem(500, f"{type(error).__name__}: {error}", "server_error"))

    @app.get("/health")
    async def health():
        return {"status": "ok", "model": model_name, "queue_depth": batcher.depth}

    @app.get("/v1/models")
    async def models():
        return {
            "object": "list",
            "data": [
                {
                    "id": model_name,
                    "object": "model",
                    "created": 0,
                    "owned_by": "unilm-nav",
                    "root": cfg.model,
                    "unilm_nav": describe_backend(backend),
                }
            ],
        }

    @app.get("/metrics")
    async def metrics_route(format: str = "prometheus"):
        if format == "json":
            return metrics.to_dict()
        return PlainTextResponse(metrics.exposition(), media_type="text/plain; version=0.0.4")

    @app.post("/v1/chat/completions")
    async def chat(request: Request):
        try:
            body = await read_json(request)
            model = body.get("model") if isinstance(body, dict) else None
            if model not in (None, "", model_name):
                raise RequestProblem(
                    404,
                    f"model {model!r} is not served here; this server serves {model_name!r}",
                    "not_found_error",
                )
            future = batcher.submit([chat_request(body, limits)])[0]
            generation = await answer_or_gone(request, future, future.cancel)
        except Exception as error:  # noqa: BLE001 - every refusal and failure becomes a typed JSON answer
            return failure(error, request.url.path)
        if generation is None:
            return gone()
        if (
            generation.error
        ):  # the backend failed this request alone (Generation.error): its batch was answered
            return problem_response(RequestProblem(400, generation.error, "backend_error"))
        return chat_response(generation, model_name)

    @app.post("/v1/last-mile")
    async def last_mile(request: Request):
        try:
            episode = last_mile_episode(await read_json(request), limits)
            with episodes_lock:
                if episodes_running[0] >= cfg.max_queue or batcher.depth >= cfg.max_queue:
                    raise QueueFull(cfg.max_queue)
                episodes_running[0] += 1
            try:
                queued = QueuedBackend(batcher)
                backends = {"default": queued}
                if any(key == "thinking" for _, key in preset.stage_backends):
                    backends["thinking"] = (
                        queued  # one model for every stage, as `unilm-nav run` without --thinking-model
                    )
                navigator = Navigator(Pipeline(backends, preset))
                future = episodes.submit(navigator.run, episode)
                result = await answer_or_gone(request, future, queued.cancelled.set)
            finally:
                with episodes_lock:
                    episodes_running[0] -= 1
        except Exception as error:  # noqa: BLE001
            return failure(error, request.url.path)
        if result is None:
            return gone()
        return result.to_dict()

    guarded = _Guard(app, metrics, token, cfg.max_request_bytes)
    guarded.batcher, guarded.metrics = batcher, metrics

    def close() -> None:
        batcher.close()
        episodes.shutdown(wait=False, cancel_futures=True)

    guarded.close = close
    return guarded
