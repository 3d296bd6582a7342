"""Session fixtures: tiny real-architecture checkpoints, built once per test session."""

from __future__ import annotations

import os

from unilm_nav.engine.offscreen import prepare_offscreen_rendering  # noqa: E402

prepare_offscreen_rendering()  # MUJOCO_GL=egl and Triton before any GL context, for every test module
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def tiny_qwen3_vl(tmp_path_factory) -> str:
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    return str(make_tiny_checkpoint(tmp_path_factory.mktemp("tiny") / "qwen3_vl", TinyConfig(arch="qwen3_vl")))


@pytest.fixture(scope="session")
def tiny_qwen2_5_vl(tmp_path_factory) -> str:
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    return str(make_tiny_checkpoint(tmp_path_factory.mktemp("tiny") / "qwen2_5_vl", TinyConfig(arch="qwen2_5_vl")))


@pytest.fixture(scope="session")
def tiny_qwen3_vl_thinking(tmp_path_factory) -> str:
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    path = tmp_path_factory.mktemp("tiny") / "qwen3_vl_thinking"
    return str(make_tiny_checkpoint(path, TinyConfig(arch="qwen3_vl", thinking=True, seed=1)))


@pytest.fixture(scope="session")
def qwen3_backend(tiny_qwen3_vl):
    from unilm_nav.engine.backends import BackendConfig, create_backend

    return create_backend("transformers", BackendConfig(model=tiny_qwen3_vl, max_batch_size=8))
