"""Fixtures for the vLLM parity tests: tiny checkpoints vLLM's CPU kernels accept, LoRA adapters, and
one vLLM engine alive at a time (each reserves a share of RAM and two CPU processes).

vLLM's CPU attention supports head sizes 32, 64, 80, ... only; the default ``TinyConfig`` (hidden 64,
2 query heads, 1 key/value head) has head size 32, so these are plain default tiny checkpoints.
"""

from __future__ import annotations

import pytest


def _tiny(tmp_path_factory, name: str, **fields) -> str:
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    path = tmp_path_factory.mktemp("vllm_tiny") / name
    return str(make_tiny_checkpoint(path, TinyConfig(**fields)))


@pytest.fixture(scope="session")
def vllm_tiny_qwen3_vl(tmp_path_factory) -> str:
    return _tiny(tmp_path_factory, "qwen3_vl", arch="qwen3_vl")


@pytest.fixture(scope="session")
def vllm_tiny_qwen2_5_vl(tmp_path_factory) -> str:
    return _tiny(tmp_path_factory, "qwen2_5_vl", arch="qwen2_5_vl")


@pytest.fixture(scope="session")
def vllm_tiny_thinking(tmp_path_factory) -> str:
    return _tiny(tmp_path_factory, "qwen3_vl_thinking", arch="qwen3_vl", thinking=True, seed=1)


def make_lora_adapter(model_path: str, out_dir, target_modules: str, seed: int = 0) -> str:
    """A peft LoRA adapter with random, nonzero A and B (``init_lora_weights=False``), saved to disk."""
    import torch
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForImageTextToText

    torch.manual_seed(seed)
    model = AutoModelForImageTextToText.from_pretrained(model_path, local_files_only=True)
    config = LoraConfig(
        r=8, lora_alpha=16, target_modules=target_modules, init_lora_weights=False, lora_dropout=0.0
    )
    peft_model = get_peft_model(model, config)
    peft_model.save_pretrained(str(out_dir))
    return str(out_dir)


LANGUAGE_TARGETS = r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)"
VISION_TARGETS = r".*visual\.blocks.*\.(qkv|proj|linear_fc1|linear_fc2)"


@pytest.fixture(scope="session")
def language_lora(vllm_tiny_qwen3_vl, tmp_path_factory) -> str:
    return make_lora_adapter(
        vllm_tiny_qwen3_vl, tmp_path_factory.mktemp("lora") / "language", LANGUAGE_TARGETS
    )


@pytest.fixture(scope="session")
def vision_lora(vllm_tiny_qwen3_vl, tmp_path_factory) -> str:
    return make_lora_adapter(
        vllm_tiny_qwen3_vl, tmp_path_factory.mktemp("lora") / "vision", VISION_TARGETS, seed=1
    )


class EngineCache:
    """Keeps at most one backend per kind alive; asking for another closes the previous one."""

    def __init__(self, name: str):
        self.name = name
        self.key = None
        self.backend = None

    def get(self, model: str, adapter: str | None = None, extra: tuple = ()):
        from unilm_nav.engine.backends import BackendConfig, create_backend

        key = (model, adapter, extra)
        if key != self.key:
            self.close()
            config = BackendConfig(model=model, adapter=adapter, max_batch_size=16, extra=extra)
            if self.name == "transformers" and adapter:
                self.backend = transformers_with_adapter(config)
            else:
                self.backend = create_backend(self.name, config)
            self.key = key
        return self.backend

    def close(self) -> None:
        if self.backend is not None:
            self.backend.close()
        self.backend, self.key = None, None


def transformers_with_adapter(config):
    """The transformers backend with the adapter attached by peft itself (``PeftModel.from_pretrained``):
    the reference is what peft computes, independent of our own adapter loading code."""
    import dataclasses

    from peft import PeftModel
    from unilm_nav.engine.backends import create_backend

    backend = create_backend("transformers", dataclasses.replace(config, adapter=None))
    backend.model = PeftModel.from_pretrained(backend.model, config.adapter).eval()
    return backend


@pytest.fixture(scope="session")
def vllm_engines():
    cache = EngineCache("vllm")
    yield cache
    cache.close()


@pytest.fixture(scope="session")
def hf_engines():
    cache = EngineCache("transformers")
    yield cache
    cache.close()
