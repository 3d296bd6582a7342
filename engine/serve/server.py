"""Running the app under uvicorn: in the foreground (``unilm-nav serve``) or in a thread (tests, the bench).

We bind the socket ourselves and hand it to uvicorn, so ``port=0`` gets a free port with no race
between choosing it and listening on it, and the URL is known before the first request.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from dataclasses import dataclass

from typing_extensions import Self

from ..backends.base import BackendConfig, BackendError, create_backend
from .config import ServeConfig


def bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as error:
        sock.close()
        raise BackendError(f"cannot listen on {host}:{port}: {error}") from None
    sock.set_inheritable(True)
    return sock


def url_of(sock: socket.socket) -> str:
    host, port = sock.getsockname()[:2]
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def _uvicorn_server(app):
    import uvicorn

    return uvicorn.Server(
        uvicorn.Config(
            app, log_level="warning", lifespan="off", access_log=False, timeout_graceful_shutdown=5
        )
    )


@dataclass
class RunningServer:
    """A server on a thread; :meth:`stop` ends it (bounded waits) and stops the app's batcher."""

    url: str
    app: object
    server: object
    thread: threading.Thread

    def stop(self, timeout_s: float = 15.0) -> None:
        self.server.should_exit = True
        self.thread.join(timeout_s)
        self.app.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_in_thread(
    app, host: str = "127.0.0.1", port: int = 0, startup_timeout_s: float = 30.0
) -> RunningServer:
    """Serve ``app`` (``create_app``) on ``host:port`` from a daemon thread; returns once it listens."""
    sock = bind(host, port)
    server = _uvicorn_server(app)
    thread = threading.Thread(
        target=server.run, kwargs={"sockets": [sock]}, name="unilm-nav-serve", daemon=True
    )
    thread.start()
    deadline = time.monotonic() + startup_timeout_s
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            sock.close()
            raise BackendError(f"the server on {url_of(sock)} did not start within {startup_timeout_s} s")
        time.sleep(0.01)
    return RunningServer(url_of(sock), app, server, thread)


def load_backend(cfg: ServeConfig):
    return create_backend(
        cfg.backend,
        BackendConfig(
            model=cfg.model,
            answers=cfg.answers,
            adapter=cfg.adapter,
            device=cfg.device,
            dtype=cfg.dtype,
            max_batch_size=cfg.max_batch_size,
        ),
    )


def token_from_env(cfg: ServeConfig) -> str | None:
    if not cfg.token_env:
        return None
    token = os.environ.get(cfg.token_env, "")
    if not token:
        raise BackendError(f"--token-env {cfg.token_env}: that environment variable is not set or empty")
    return token


def run(cfg: ServeConfig) -> int:
    """Load the model once and serve in the foreground until Ctrl-C (SIGINT / SIGTERM)."""
    from .app import create_app

    token = token_from_env(cfg)
    sock = bind(cfg.host, cfg.port)
    backend = load_backend(cfg)
    app = create_app(backend, cfg, token)
    name = cfg.served_model_name or cfg.model or backend.name
    print(
        f"unilm-nav serve: {name} ({cfg.backend}) on {url_of(sock)}"
        f"{' (bearer token from $' + cfg.token_env + ')' if token else ''}",
        flush=True,
    )
    if cfg.host not in ("127.0.0.1", "localhost", "::1") and not token:
        print(
            "unilm-nav serve: listening beyond this machine without --token-env: anyone who reaches the port "
            "can use the model",
            file=sys.stderr,
        )
    try:
        _uvicorn_server(app).run(sockets=[sock])
    except KeyboardInterrupt:
        pass  # uvicorn re-raises the Ctrl-C it shut down on: stopping a server that way is the normal end
    finally:
        app.close()
        backend.close()
    return 0
