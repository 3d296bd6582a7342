"""Real servers on 127.0.0.1 (uvicorn in a thread, a free port) over tiny random-weight checkpoints.

``served``: the transformers backend on the tiny Qwen2.5-VL checkpoint (absolute-pixel answers, so
the resized sizes matter), a bearer token, a 0.3 s collection window, small body and image limits.
``queue_server``: a second model behind a queue of 3 and a 1.5 s window, so a test can hold requests
in the queue long enough to fill it or to hang up on one. ``reference``: the same checkpoint in-process.
"""

from __future__ import annotations

import os
import secrets

import pytest

TOKEN_ENV = "UNILM_NAV_TEST_SERVE_TOKEN"


@pytest.fixture(scope="session")
def reference(tiny_qwen2_5_vl):
    from unilm_nav.engine.backends import BackendConfig, create_backend

    return create_backend("transformers", BackendConfig(model=tiny_qwen2_5_vl, max_batch_size=8))


def _serve(model: str, token: str | None = None, **settings):
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.serve.app import create_app
    from unilm_nav.engine.serve.config import ServeConfig
    from unilm_nav.engine.serve.server import start_in_thread

    cfg = ServeConfig(model=model, **settings)
    backend = create_backend("transformers", BackendConfig(model=model, max_batch_size=cfg.max_batch_size))
    return start_in_thread(create_app(backend, cfg, token), startup_timeout_s=60), backend


@pytest.fixture(scope="session")
def served(tiny_qwen2_5_vl):
    token = secrets.token_hex(16)
    os.environ[TOKEN_ENV] = token
    running, backend = _serve(
        tiny_qwen2_5_vl,
        token,
        batch_window_ms=300,
        max_batch_size=8,
        max_queue=32,
        max_request_bytes=8 << 20,
        max_image_pixels=1_000_000,
        max_images=8,
    )
    running.token = token
    yield running
    running.stop()
    backend.close()


@pytest.fixture(scope="session")
def queue_server(tiny_qwen2_5_vl):
    running, backend = _serve(tiny_qwen2_5_vl, batch_window_ms=1500, max_batch_size=8, max_queue=3)
    yield running
    running.stop()
    backend.close()


@pytest.fixture(scope="session")
def client(served):
    """The openai backend against ``served``, with its token."""
    from unilm_nav.engine.backends import BackendConfig, create_backend

    backend = create_backend(
        "openai", BackendConfig(base_url=served.url, api_key_env=TOKEN_ENV, request_timeout_s=60)
    )
    yield backend
    backend.close()


@pytest.fixture(scope="session")
def stage_requests(reference):
    """A view-selection request over 3 views and a grounding request on one, both with their grammars,
    built as the pipeline builds them (the grounding grammar bounded by the resized image)."""
    import numpy as np
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.formats.types import ImageGeometry
    from unilm_nav.engine.types import ImageSize, Request, SamplingParams

    rng = np.random.default_rng(7)
    views = tuple(rng.integers(0, 256, (250, 333, 3), dtype=np.uint8) for _ in range(3))  # off the 28-px grid
    geometry = ImageGeometry.from_sizes(ImageSize(333, 250), reference.resized_size(333, 250))
    view = Request(
        text="Which view shows the mug best? Answer with its ID.",
        images=views,
        stage="view_selection",
        grammar=get_format("view-id").grammar(num_views=3),
        sampling=SamplingParams(max_new_tokens=16),
    )
    point = Request(
        text="Point at the mug's handle.",
        images=views[:1],
        stage="affordance",
        grammar=get_format("qwen2.5-vl").grammar(geometry=geometry),
        sampling=SamplingParams(max_new_tokens=24),
    )
    return {"view_selection": view, "affordance": point}
