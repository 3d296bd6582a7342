"""``unilm-nav serve``'s settings: which model, where to listen, and the limits that keep it standing."""

from __future__ import annotations

from dataclasses import dataclass

from unilm_nav.errors import UserError

MiB = 1 << 20


class ServeConfigError(UserError, ValueError):
    """A serve setting out of range; names the setting."""


@dataclass(frozen=True)
class ServeConfig:
    """One server: a backend loaded once, its batching, its limits.

    ``batch_window_ms``: how long the oldest waiting request waits for others to share its backend
    call; ``max_batch_size``: requests per call; ``max_queue``: requests waiting or running before
    new ones get 429. ``max_request_bytes`` (413) bounds a body, ``max_image_pixels`` (413) each
    decoded image, ``max_images`` (413) the images of one request or views of one episode.
    ``token_env`` names an environment variable holding the bearer token every route but ``/health``
    then requires. ``preset`` is the pipeline preset of ``/v1/last-mile``.
    """

    backend: str = "transformers"
    model: str = ""
    answers: str | None = None
    adapter: str | None = None
    device: str = "auto"
    dtype: str = "auto"
    preset: str = "default"
    served_model_name: str = ""
    host: str = "127.0.0.1"
    port: int = 8000
    token_env: str | None = None
    max_batch_size: int = 8
    batch_window_ms: float = 10.0
    max_queue: int = 64
    max_request_bytes: int = 64 * MiB
    max_image_pixels: int = 4096 * 4096
    max_images: int = 16

    def __post_init__(self) -> None:
        for name in ("max_batch_size", "max_queue", "max_request_bytes", "max_image_pixels", "max_images"):
            if getattr(self, name) < 1:
                raise ServeConfigError(f"ServeConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_window_ms < 0:
            raise ServeConfigError(f"ServeConfig.batch_window_ms must be >= 0, got {self.batch_window_ms}")
        if not 0 <= self.port < 65536:
            raise ServeConfigError(f"ServeConfig.port must be in [0, 65535], got {self.port}")
