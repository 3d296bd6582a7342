"""The one interface every backend implements, and the lazy registry that finds them.

A backend turns ``Request`` objects into ``Generation`` objects. ``generate`` takes a list so that
backends that can batch (transformers, vLLM) do; the pipeline batches across episodes through it.
The registry maps a name to ``"module:Class"`` and imports on first use, so ``import
unilm_nav.engine`` never imports torch, transformers or vLLM.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Sequence

from unilm_nav.errors import UserError
from unilm_nav.registry import lookup

from ..types import Generation, ImageSize, Request


class BackendError(UserError, RuntimeError):
    """A backend could not serve a request (bad configuration, missing dependency, missing answer)."""


@dataclass(frozen=True)
class BackendConfig:
    """What every backend may be told; each backend reads only the fields it uses.

    ``model`` is a registry name, a Hugging Face id in the local cache, or a directory;
    ``answers`` is the replay backend's recorded-answers file.
    """

    model: str = ""
    adapter: str | None = None
    device: str = "auto"  # "auto" | "cpu" | "cuda" | "cuda:N"
    dtype: str = "auto"  # "auto" | "float32" | "bfloat16" | "float16"
    attn_implementation: str = "sdpa"
    max_batch_size: int = 8
    min_pixels: int | None = None
    max_pixels: int | None = None
    allow_pickle_weights: bool = False
    allow_partial: bool = (
        False  # load a checkpoint with missing or non-finite tensors (warned), not refuse it
    )
    trust_remote_code: bool = False
    answers: str | None = None
    # the openai backend (backends/openai_backend.py): a server's URL, the environment variable holding
    # its bearer token, per-request timeouts (s), retries on 429/5xx, and the bound on requests in flight
    base_url: str | None = None
    api_key_env: str | None = None
    request_timeout_s: float = 300.0
    connect_timeout_s: float = 10.0
    max_retries: int = 3
    max_in_flight: int = 16
    extra: tuple[tuple[str, Any], ...] = ()


class Backend(ABC):
    """Serves requests. Subclasses set ``name`` and implement ``generate``."""

    name: str = "abstract"

    @property
    def coordinate_format(self) -> str | None:
        """The grounding grammar this backend's model speaks natively (registry name), if known."""
        return None

    def resized_size(self, width: int, height: int) -> ImageSize | None:
        """The size the model's vision encoder will see a ``width`` x ``height`` image at, if known.

        Why: absolute-pixel grammars (Qwen2.5-VL) can then bound coordinates by the resized image."""
        return None

    @abstractmethod
    def generate(self, requests: Sequence[Request]) -> list[Generation]:
        """Answer every request, in order."""

    def generate_one(self, request: Request) -> Generation:
        return self.generate([request])[0]

    def close(self) -> None:
        """Release model memory; the default does nothing."""

    def __enter__(self) -> "Backend":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


BACKENDS: dict[str, str] = {
    "transformers": "unilm_nav.engine.backends.transformers_backend:TransformersBackend",
    "replay": "unilm_nav.engine.backends.replay:ReplayBackend",
    "vllm": "unilm_nav.engine.backends.vllm_backend:VLLMBackend",
    "openai": "unilm_nav.engine.backends.openai_backend:OpenAIBackend",
    # the embedded demo model's pointer head: its points (and with -views its view choice) read from
    # one attention head instead of its digits; refuses a checkpoint without that head
    "transformers-pointer": "unilm_nav.engine.backends.transformers_pointer:PointerBackend",
    "transformers-pointer-views": "unilm_nav.engine.backends.transformers_pointer:PointerViewsBackend",
}


def resolve_registry_name(name: str, registry: dict[str, Any], kind: str) -> str:
    """Return ``name`` if registered, else raise ``UnknownNameError`` (a ``KeyError``) listing valid
    names and the nearest (``unilm_nav.registry.lookup``)."""
    lookup(name, registry, kind)
    return name


def load_backend_class(name: str) -> type[Backend]:
    target = BACKENDS[resolve_registry_name(name, BACKENDS, "backend")]
    module_name, class_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise BackendError(f"backend {name!r} needs a package that is not installed: {error}") from error
    return getattr(module, class_name)


def create_backend(name: str, config: BackendConfig) -> Backend:
    """Build the backend registered as ``name`` with ``config``."""
    return load_backend_class(name)(config)
