"""What every in-process backend does the same way before its model runs: render the chat prompt,
prepare the images once, pick the pixel budget, the stop tokens and the sampling settings. One copy,
so the transformers and vLLM backends cannot drift apart (their parity test would catch it, but only
where vLLM is installed).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..images import PixelBudget, prepare_image
from ..types import Generation, ImageSize, Request, SamplingParams
from .base import BackendError


@dataclass(frozen=True)
class EncodedRequest:
    """A request rendered to prompt text (generation prefix included), with its prepared images."""

    prompt: str
    images: tuple
    original_sizes: tuple[ImageSize, ...]
    resized_sizes: tuple[ImageSize, ...]


def encode_request(
    processor, arch: str, budget: PixelBudget, request: Request, suffix: str = ""
) -> EncodedRequest:
    """Images resized once for ``arch`` (``engine.images``); the chat template renders the prompt, and
    ``suffix`` (the checkpoint's ``generation_suffix``, e.g. RoboBrain 2.0's ``<think></think><answer>``)
    follows its generation prompt, as the model's official inference sends it."""
    prepared = [prepare_image(image, arch, budget) for image in request.images]
    content = [{"type": "image"} for _ in prepared] + [{"type": "text", "text": request.text}]
    messages = [{"role": "system", "content": request.system}] if request.system else []
    messages.append({"role": "user", "content": content})
    prompt = processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True) + suffix
    return EncodedRequest(
        prompt=prompt,
        images=tuple(p.image for p in prepared),
        original_sizes=tuple(p.original for p in prepared),
        resized_sizes=tuple(p.resized for p in prepared),
    )


def prompt_token_count(tokenizer, image_processor, encoded: EncodedRequest) -> int:
    """The prompt's length in tokens once each image placeholder is expanded, without running the
    image processor: a Qwen-VL image of ``W x H`` (already resized to multiples of patch x merge)
    becomes ``(W / (patch merge)) (H / (patch merge))`` tokens in place of its one ``<|image_pad|>``.
    Why: a too-long request must be refused before it is batched, not after it padded the batch."""
    text_tokens = len(tokenizer(encoded.prompt, add_special_tokens=False)["input_ids"])
    factor = int(getattr(image_processor, "patch_size", 14)) * int(getattr(image_processor, "merge_size", 2))
    image_tokens = sum((size.width // factor) * (size.height // factor) for size in encoded.resized_sizes)
    return text_tokens - len(encoded.resized_sizes) + image_tokens


def context_length(model_config) -> int | None:
    """The model's context (``max_position_embeddings``, on the text config of a vision-language model)."""
    text = getattr(model_config, "text_config", None) or model_config
    value = getattr(text, "max_position_embeddings", None) or getattr(
        model_config, "max_position_embeddings", None
    )
    return int(value) if value else None


def too_long(
    prompt_tokens: int, new_tokens: int, context: int | None, limit: str = "max_position_embeddings"
) -> str:
    """Why a request cannot fit the context ("" when it can); ``limit`` names the setting that sets it."""
    if context is None or prompt_tokens + new_tokens <= context:
        return ""
    return (
        f"the prompt is {prompt_tokens} tokens and up to {new_tokens} new ones may follow, more than the "
        f"model's context of {context} ({limit}): shorten the text or use fewer or smaller images"
    )


_ERROR_CHARS = 400  # an error's text kept in a failed Generation (an out-of-memory message can be long)


def failed_generation(encoded: EncodedRequest | None, prompt_tokens: int, why: str) -> Generation:
    """The answer of a request that could not be served: no text, ``finish_reason`` "error", and why."""
    why = why if len(why) <= _ERROR_CHARS else why[: _ERROR_CHARS - 3] + "..."
    return Generation(
        text="",
        prompt_tokens=prompt_tokens,
        completion_tokens=0,
        original_sizes=encoded.original_sizes if encoded else (),
        resized_sizes=encoded.resized_sizes if encoded else (),
        finish_reason="error",
        error=why,
    )


def check_grammar(checkpoint) -> None:
    """Refuse, before any weight loads, a checkpoint whose answer grammar (its ``unilm_nav.json``'s
    ``grammar`` or its registry entry's) is no answer format: the run would otherwise load the model
    and fail at its first grounding stage without naming the file."""
    from unilm_nav.checkpoints.resolve import CheckpointError

    from ..formats.errors import UnknownFormatError
    from ..formats.registry import get_format

    try:
        get_format(checkpoint.grammar)
    except UnknownFormatError as error:
        raise CheckpointError(f"{checkpoint.path / 'unilm_nav.json'}: grammar: {error}") from None


def pixel_budget(checkpoint, config, processor) -> PixelBudget:
    """The user's budget, else the checkpoint's (``ResolvedCheckpoint``: its ``unilm_nav.json``, its
    registry entry or its family's), else the processor's own ``size``."""
    size = getattr(processor.image_processor, "size", {}) or {}
    min_pixels = config.min_pixels or checkpoint.min_pixels or size.get("shortest_edge")
    max_pixels = config.max_pixels or checkpoint.max_pixels or size.get("longest_edge")
    return PixelBudget(int(min_pixels), int(max_pixels))


def effective_sampling(sampling: SamplingParams, max_new_tokens: int) -> dict:
    """Every decoding setting a backend applies, stated in full (``Generation.sampling``).

    Why in full: a checkpoint's ``generation_config.json`` (Qwen2.5-VL: ``repetition_penalty`` 1.05,
    ``do_sample`` true) would otherwise fill in whatever the engine leaves unset, differently in
    transformers and vLLM. Both backends build their settings from this dict and nothing else."""
    greedy = sampling.greedy
    return {
        "do_sample": not greedy,
        "temperature": 0.0 if greedy else float(sampling.temperature),
        "top_p": 1.0 if greedy else float(sampling.top_p),
        "top_k": 0 if greedy else int(sampling.top_k),
        "repetition_penalty": float(sampling.repetition_penalty),
        "max_new_tokens": int(max_new_tokens),
        "seed": None if greedy else int(sampling.seed),
    }


def stop_token_ids(tokenizer, eos_token_id, where: str) -> list[int]:
    """``<|im_end|>`` first, then the checkpoint's end-of-sequence ids; an error if there are none."""
    ids = [eos_token_id] if isinstance(eos_token_id, int) else list(eos_token_id or [])
    im_end = tokenizer.convert_tokens_to_ids("<|im_end|>")
    if im_end is not None and im_end not in ids:
        ids.insert(0, im_end)
    if not ids:
        raise BackendError(f"{where}: no end-of-sequence token id (generation_config.json)")
    return ids
