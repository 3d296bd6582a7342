"""The ``openai`` backend's flags, shared by every command that builds a backend (``run``, ``eval``,
``demo``, ``generate``) and by ``Navigator.load``.

Why one place: the four parsers would otherwise each copy five flags and the rule that ties them
to ``--backend openai``. ``add_backend_flags(parser)`` adds them; ``client_settings_from_args``
reads them into a :class:`ClientSettings` and checks them against the backend, raising
:class:`BackendFlagError` (a ``UserError``: one line, exit status 2) for ``--backend openai``
without ``--base-url``, or any of these flags with another backend. ``ClientSettings.apply``
writes them into a ``BackendConfig`` (``backends/base.py`` holds their defaults and meaning).

Why a separate dataclass rather than more ``BackendConfig`` fields on each command's config: how
to reach a server (its URL, token variable, timeouts, retries, concurrency) never changes an
answer, so ``eval`` keeps it out of the resolved config that a resume or a shard merge compares:
a sweep resumed against a restarted server, or shards run against one server per machine, are
still one run.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

from unilm_nav.errors import UserError

from .cli_types import non_negative_int, positive_float, positive_int

OPENAI = "openai"
# field -> the flag that sets it (the names errors use)
FLAGS = {
    "base_url": "--base-url",
    "api_key_env": "--api-key-env",
    "request_timeout_s": "--request-timeout-s",
    "max_retries": "--max-retries",
    "max_in_flight": "--max-in-flight",
}


class BackendFlagError(UserError, ValueError):
    """A server flag that does not fit the backend: ``--backend openai`` without ``--base-url``, or
    ``--base-url`` (or another of them) with a backend that runs the model in this process."""


@dataclass(frozen=True)
class ClientSettings:
    """How the ``openai`` backend reaches its server; ``None`` keeps ``BackendConfig``'s default.

    ``base_url``: ``http(s)://HOST:PORT`` with or without ``/v1``; ``api_key_env``: the environment
    variable holding the bearer token (read where the backend is built, e.g. in each eval worker);
    ``request_timeout_s``: seconds per request; ``max_retries``: retries on 429/5xx and lost
    connections; ``max_in_flight``: requests one backend has open at once."""

    base_url: str | None = None
    api_key_env: str | None = None
    request_timeout_s: float | None = None
    max_retries: int | None = None
    max_in_flight: int | None = None

    def given(self) -> dict:
        """The fields that were set."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    def check(self, backend: str | None, python: bool = False) -> ClientSettings:
        """Raise ``BackendFlagError`` unless these settings fit ``backend``; returns ``self``.

        ``python``: name the keyword arguments (``base_url``) instead of the CLI flags (``--base-url``)."""
        name = (lambda key: key) if python else FLAGS.get
        backend_is = (lambda kind: f"backend={kind!r}") if python else (lambda kind: f"--backend {kind}")
        given = self.given()
        if backend == OPENAI:
            if not self.base_url:
                raise BackendFlagError(
                    f"{backend_is(OPENAI)} needs {name('base_url')} http://HOST:PORT (the server's URL)"
                )
            if not self.base_url.startswith(("http://", "https://")):
                raise BackendFlagError(
                    f"{name('base_url')} {self.base_url!r}: expected an http:// or https:// URL, "
                    "e.g. http://127.0.0.1:8000"
                )
        elif given:
            shown = ", ".join(name(k) for k in FLAGS if k in given)
            other = f", not {backend_is(backend)}" if backend else ""
            raise BackendFlagError(
                f"{shown}: only for {backend_is(OPENAI)} (a server's client){other}; "
                f"drop it or pass {backend_is(OPENAI)}"
            )
        return self

    def apply(self, config):
        """``config`` (a ``BackendConfig``) with the fields set here replaced."""
        return dataclasses.replace(config, **self.given())


def add_backend_flags(parser: argparse.ArgumentParser) -> None:
    """Add the ``openai`` backend's flags to ``parser`` (defaults: ``BackendConfig``'s)."""
    group = parser.add_argument_group(
        "server (--backend openai: unilm-nav serve or vllm serve; docs/serve.md)"
    )
    group.add_argument(
        "--base-url", help="the server's URL, http://HOST:PORT (required with --backend openai)"
    )
    group.add_argument(
        "--api-key-env", metavar="VAR", help="environment variable holding the server's bearer token"
    )
    group.add_argument("--request-timeout-s", type=positive_float, help="seconds per request (default 300)")
    group.add_argument(
        "--max-retries", type=non_negative_int, help="retries on 429, 5xx and lost connections (default 3)"
    )
    group.add_argument(
        "--max-in-flight", type=positive_int, help="requests open at once per backend (default 16)"
    )


def client_settings_from_args(
    args: argparse.Namespace, backend: str | None, check: bool = True
) -> ClientSettings:
    """The flags of ``add_backend_flags`` in ``args``, checked against ``backend`` (``BackendFlagError``)
    unless ``check`` is false (the caller refuses them itself, e.g. for a baseline)."""
    settings = ClientSettings(**{field: getattr(args, field, None) for field in FLAGS})
    return settings.check(backend) if check else settings


def backend_config_from_args(args: argparse.Namespace, backend: str | None, config):
    """``config`` (a ``BackendConfig``) with the checked server flags of ``args`` applied."""
    return client_settings_from_args(args, backend).apply(config)


__all__ = [
    "FLAGS",
    "OPENAI",
    "BackendFlagError",
    "ClientSettings",
    "add_backend_flags",
    "backend_config_from_args",
    "client_settings_from_args",
]
