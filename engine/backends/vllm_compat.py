"""What the installed vLLM offers, found by looking at its classes rather than at its version number.

vLLM renames its public surface often: output constraints moved from ``GuidedDecodingParams``
(``SamplingParams.guided_decoding``, backend chosen by ``LLM(guided_decoding_backend=...)``) to
``StructuredOutputsParams`` (``SamplingParams.structured_outputs``, ``LLM(structured_outputs_config=
...)``) and the old names were removed in 0.12; LoRA on the vision tower arrived later still. We
detect each feature once and fail with a ``BackendError`` that says what is missing, never by
quietly running unconstrained.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import inspect
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from .base import BackendError

# vLLM model classes per checkpoint architecture (for per-model feature flags such as tower LoRA).
VLLM_MODEL_CLASSES = {
    "qwen3_vl": "vllm.model_executor.models.qwen3_vl:Qwen3VLForConditionalGeneration",
    "qwen3_vl_moe": "vllm.model_executor.models.qwen3_vl_moe:Qwen3VLMoeForConditionalGeneration",
    "qwen2_5_vl": "vllm.model_executor.models.qwen2_5_vl:Qwen2_5_VLForConditionalGeneration",
}
DEFAULT_LORA_RANKS = (8, 16, 32, 64, 128, 256)


@dataclass(frozen=True)
class VLLMApi:
    """The installed vLLM's interface, as far as this backend depends on it."""

    version: str
    constraint_field: str  # "structured_outputs" | "guided_decoding"
    lora_ranks: tuple[int, ...]
    has_tower_lora_flag: bool
    llm_kwargs: frozenset[str]

    def constraint_llm_kwargs(self) -> dict[str, Any]:
        """``LLM(...)`` arguments that pin the grammar engine to xgrammar, as our transformers backend."""
        if self.constraint_field == "structured_outputs":
            return {"structured_outputs_config": {"backend": "xgrammar"}}
        return {"guided_decoding_backend": "xgrammar"}

    def constraint_sampling_kwargs(self, ebnf: str) -> dict[str, Any]:
        """``SamplingParams(...)`` arguments that constrain the answer to the EBNF grammar ``ebnf``."""
        if self.constraint_field == "structured_outputs":
            from vllm.sampling_params import StructuredOutputsParams

            return {"structured_outputs": StructuredOutputsParams(grammar=ebnf)}
        from vllm.sampling_params import GuidedDecodingParams

        return {"guided_decoding": GuidedDecodingParams(grammar=ebnf)}

    def vision_lora_supported(self, arch: str) -> bool:
        """Whether this vLLM applies LoRA weights on ``arch``'s vision tower and merger."""
        if not self.has_tower_lora_flag or arch not in VLLM_MODEL_CLASSES:
            return False
        module_name, class_name = VLLM_MODEL_CLASSES[arch].split(":")
        try:
            model_class = getattr(importlib.import_module(module_name), class_name)
        except (ImportError, AttributeError):
            return False
        return bool(getattr(model_class, "supports_tower_connector_lora", False))


def vllm_installed() -> bool:
    """Whether real vLLM is importable, without importing it. A folder named ``vllm`` on ``sys.path``
    (our ``tests/vllm_backend`` (before its rename) when pytest puts ``tests/`` there) is a namespace package, not vLLM."""
    spec = importlib.util.find_spec("vllm")
    return spec is not None and spec.origin is not None


def _sampling_fields() -> set[str]:
    from vllm import SamplingParams

    fields = getattr(SamplingParams, "__struct_fields__", None)  # msgspec.Struct in current vLLM
    if fields is None:
        fields = inspect.signature(SamplingParams).parameters
    return set(fields)


def _lora_ranks() -> tuple[int, ...]:
    try:
        import typing

        from vllm.config.lora import MaxLoRARanks

        return tuple(sorted(int(r) for r in typing.get_args(MaxLoRARanks)))
    except ImportError:
        return DEFAULT_LORA_RANKS


def _has_tower_lora_flag() -> bool:
    try:
        from vllm.config.lora import LoRAConfig
    except ImportError:
        return False
    names = (
        {f.name for f in dataclasses.fields(LoRAConfig)} if dataclasses.is_dataclass(LoRAConfig) else set()
    )
    return "enable_tower_connector_lora" in names or hasattr(LoRAConfig, "enable_tower_connector_lora")


def _llm_kwargs() -> frozenset[str]:
    """Every keyword ``LLM(...)`` accepts: its own parameters and the ``EngineArgs`` it forwards."""
    from vllm import LLM
    from vllm.engine.arg_utils import EngineArgs

    names = {p for p in inspect.signature(LLM.__init__).parameters if p not in ("self", "kwargs")}
    names |= {f.name for f in dataclasses.fields(EngineArgs)}
    return frozenset(names)


@lru_cache(maxsize=1)
def detect_api() -> VLLMApi:
    """Look at the installed vLLM once; raise ``BackendError`` if it lacks what we need."""
    try:
        import vllm

        if (
            getattr(vllm, "__file__", None) is None
        ):  # a folder named vllm on sys.path (a stray folder named vllm), not vLLM
            raise ImportError(f"'vllm' resolves to a namespace package at {list(vllm.__path__)}")
    except ImportError as error:
        raise BackendError(
            f"the vllm backend needs vLLM, which is not importable here ({error}); on a CPU machine run "
            "scripts/setup_vllm_cpu.sh and use .venv-vllm/bin/python, on a GPU `pip install vllm` (docs/vllm.md)"
        ) from error
    fields = _sampling_fields()
    if "structured_outputs" in fields:
        constraint = "structured_outputs"
    elif "guided_decoding" in fields:
        constraint = "guided_decoding"
    else:
        raise BackendError(
            f"vLLM {vllm.__version__}: SamplingParams has neither structured_outputs nor guided_decoding; "
            "this backend cannot constrain answers with it. Install vllm>=0.10 (docs/vllm.md)"
        )
    return VLLMApi(
        version=str(vllm.__version__),
        constraint_field=constraint,
        lora_ranks=_lora_ranks(),
        has_tower_lora_flag=_has_tower_lora_flag(),
        llm_kwargs=_llm_kwargs(),
    )
