"""What every in-process backend does the same way before its model runs: render the chat prompt,
prepare the images once, pick the pixel budget and the stop tokens. One copy, so the transformers and
vLLM backends cannot drift apart (their parity test would catch it, but only where vLLM is installed).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..images import PixelBudget, prepare_image
from ..types import ImageSize, Request
from .base import BackendError


@dataclass(frozen=True)
class EncodedRequest:
    """A request rendered to prompt text (generation prefix included), with its prepared images."""

    prompt: str
    images: tuple
    original_sizes: tuple[ImageSize, ...]
    resized_sizes: tuple[ImageSize, ...]


def encode_request(processor, arch: str, budget: PixelBudget, request: Request) -> EncodedRequest:
    """Images resized once for ``arch`` (``engine.images``); the chat template renders the prompt."""
    prepared = [prepare_image(image, arch, budget) for image in request.images]
    content = [{"type": "image"} for _ in prepared] + [{"type": "text", "text": request.text}]
    messages = [{"role": "system", "content": request.system}] if request.system else []
    messages.append({"role": "user", "content": content})
    prompt = processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
    return EncodedRequest(
        prompt=prompt,
        images=tuple(p.image for p in prepared),
        original_sizes=tuple(p.original for p in prepared),
        resized_sizes=tuple(p.resized for p in prepared),
    )


def pixel_budget(checkpoint, config, processor) -> PixelBudget:
    """The user's budget, else the registry entry's, else the processor's own ``size``."""
    entry = checkpoint.entry
    size = getattr(processor.image_processor, "size", {}) or {}
    min_pixels = config.min_pixels or (entry.min_pixels if entry else None) or size.get("shortest_edge")
    max_pixels = config.max_pixels or (entry.max_pixels if entry else None) or size.get("longest_edge")
    return PixelBudget(int(min_pixels), int(max_pixels))


def stop_token_ids(tokenizer, eos_token_id, where: str) -> list[int]:
    """``<|im_end|>`` first, then the checkpoint's end-of-sequence ids; an error if there are none."""
    ids = [eos_token_id] if isinstance(eos_token_id, int) else list(eos_token_id or [])
    im_end = tokenizer.convert_tokens_to_ids("<|im_end|>")
    if im_end is not None and im_end not in ids:
        ids.insert(0, im_end)
    if not ids:
        raise BackendError(f"{where}: no end-of-sequence token id (generation_config.json)")
    return ids
