"""The embedded demo model's backends: the transformers backend plus its pointer head's reading.

``transformers-pointer`` answers like ``transformers`` and, for each single-image grounding answer
(affordance, zoom, refinement) that writes a coordinate, hands over where the checkpoint's pointer
head looks as ``Generation.reading.point`` (original-image pixels); ``transformers-pointer-views``
also reads the view the head attends most at a view-selection answer's view ID. The pipeline takes
those values over the parsed answer's (``engine.types.Reading``); the text stays the model's own.

Why a plug-in and not a switch of the core: only checkpoints trained with a pointer loss (the
embedded ``unilm-nav-tiny`` models, ``lab/``) have such a head; every other model's answer is its
text. The head is named by the checkpoint (``pointer_readout.pointer_head_in``), and a checkpoint
without one is refused before its weights load. The reading needs the head's attention weights,
which only eager attention returns, and one extra forward pass over prompt and answer per batch.
"""

from __future__ import annotations

from typing import Sequence

from ..types import Reading, Request
from .base import BackendError
from .pointer_readout import READOUT_STAGES, VIEW_READOUT_STAGES, pointer_head_in, read_heads
from .prompting import EncodedRequest
from .transformers_backend import TransformersBackend

SOURCE = "pointer-head"  # Reading.source: noted in every stage record whose answer it changed


class PointerBackend(TransformersBackend):
    """Reads affordance points from the checkpoint's pointer head (``transformers-pointer``)."""

    name = "transformers-pointer"
    keeps_last_batch = True
    reads_views = False

    def attention_implementation(self) -> str:
        try:
            self.pointer_head = pointer_head_in(self.checkpoint.path)
        except ValueError as error:
            raise BackendError(str(error)) from None
        if self.pointer_head is None:
            raise BackendError(
                f"{self.checkpoint.path}: --backend {self.name} needs a checkpoint trained with a pointer head "
                "(tune_config.json with pointer.weight > 0, or 'pointer_head' in unilm_nav.json); this one has none; "
                "use --backend transformers"
            )
        return "eager"

    def readings(self, requests: Sequence[Request], encoded: Sequence[EncodedRequest]) -> dict[int, Reading]:
        points = {
            i: (e.resized_sizes[0].width, e.resized_sizes[0].height)
            for i, (r, e) in enumerate(zip(requests, encoded))
            if r.stage in READOUT_STAGES and len(e.resized_sizes) == 1
        }
        views = [
            i
            for i, (r, e) in enumerate(zip(requests, encoded))
            if self.reads_views and r.stage in VIEW_READOUT_STAGES and len(e.resized_sizes) > 1
        ]
        if not points and not views:
            return {}
        inputs, output, prompt_len = self.last_batch
        merge = int(getattr(self.processor.image_processor, "merge_size", 2))
        image_token = self.tokenizer.convert_tokens_to_ids("<|image_pad|>")
        decode = lambda ids: self.tokenizer.decode(ids, skip_special_tokens=False)  # noqa: E731
        pointed, chosen = read_heads(
            self.model,
            inputs,
            output,
            prompt_len,
            points,
            views,
            self.pointer_head,
            image_token,
            merge,
            decode,
        )
        read = {
            i: Reading(point=_original_pixels(point, encoded[i]), source=SOURCE)
            for i, point in pointed.items()
        }
        read.update({i: Reading(view=int(view), source=SOURCE) for i, view in chosen.items()})
        return read


class PointerViewsBackend(PointerBackend):
    """``transformers-pointer`` that also reads view selection from the head (``transformers-pointer-views``)."""

    name = "transformers-pointer-views"
    reads_views = True


def _original_pixels(point: tuple[float, float], encoded: EncodedRequest) -> tuple[float, float]:
    """A point in the resized image the model saw, in pixels of the caller's image."""
    original, resized = encoded.original_sizes[0], encoded.resized_sizes[0]
    return point[0] * original.width / resized.width, point[1] * original.height / resized.height


__all__ = ["PointerBackend", "PointerViewsBackend", "SOURCE"]
