"""The vLLM backend's settings: our defaults for a small in-process engine, overridable by ``extra``.

``BackendConfig.extra`` carries ``(key, value)`` pairs. ``max_images`` (images per prompt, vLLM's
``limit_mm_per_prompt``) and ``weights_check`` (``full`` or ``headers``: how the checkpoint's files
are checked before the engine starts, ``VLLMBackend._check_weights``) are ours; every other key is
passed to ``vllm.LLM`` verbatim, so large models get ``tensor_parallel_size``,
``gpu_memory_utilization``, ``max_model_len``, ``quantization`` and the rest without a code change.
Keys ``LLM`` would not accept are rejected here with the nearest name, before a multi-minute
start-up fails on them.

Defaults, and why: ``max_model_len`` 4096 holds five 640x480 views of Qwen3-VL (300 tokens each)
and the prompt, and keeps the KV cache small; on a CPU ``gpu_memory_utilization`` is the share of
RAM vLLM reserves, kept small so the rest of the process fits beside it, and ``enforce_eager`` skips
a torch.compile warm-up that is slow on a few CPU cores and gains nothing on tiny models
(docs/vllm.md, "Use").
"""

from __future__ import annotations

from typing import Any

from unilm_nav.registry import nearest

from .base import BackendConfig, BackendError

OWN_KEYS = {"max_images": 8, "weights_check": "full"}
WEIGHTS_CHECKS = ("full", "headers")  # VLLMBackend._check_weights
# Settings this backend derives itself; overriding them through ``extra`` would break its contract.
RESERVED_KEYS = ("model", "tokenizer", "dtype", "mm_processor_kwargs", "enable_lora", "max_lora_rank")


def backend_options(config: BackendConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split ``config.extra`` into (our options with defaults, ``LLM`` keyword overrides)."""
    own = dict(OWN_KEYS)
    llm: dict[str, Any] = {}
    for key, value in config.extra:
        if key in own:
            own[key] = value
        elif key in RESERVED_KEYS:
            raise BackendError(
                f"BackendConfig.extra[{key!r}]: the vllm backend sets {key} itself "
                "(from --model, --dtype, the pixel budget and --adapter)"
            )
        else:
            llm[key] = value
    if own["weights_check"] not in WEIGHTS_CHECKS:
        raise BackendError(
            f"BackendConfig.extra['weights_check'] = {own['weights_check']!r}; one of {WEIGHTS_CHECKS}"
        )
    if int(own["max_images"]) < 1:
        raise BackendError(f"BackendConfig.extra['max_images'] = {own['max_images']!r}; need at least 1")
    return own, llm


def check_llm_kwargs(overrides: dict[str, Any], valid: frozenset[str]) -> None:
    """Reject ``LLM`` keywords the installed vLLM does not know, naming the closest one."""
    for key in overrides:
        if key not in valid:
            close = nearest(key, sorted(valid))
            hint = f"; did you mean {close!r}?" if close else ""
            raise BackendError(f"BackendConfig.extra[{key!r}] is not an argument of vllm.LLM{hint}")


def default_llm_kwargs(on_gpu: bool, max_batch_size: int) -> dict[str, Any]:
    """Our defaults for ``vllm.LLM`` before ``extra`` overrides them."""
    return {
        "max_model_len": 4096,
        "gpu_memory_utilization": 0.85 if on_gpu else 0.2,
        "tensor_parallel_size": 1,
        "enforce_eager": not on_gpu,
        "max_num_seqs": max(1, int(max_batch_size)),
        "seed": 0,
    }
