"""Frozen dataclasses at the engine's boundaries: what a backend is asked and what it answers.

Images travel as ``numpy`` arrays (H x W x 3, uint8, RGB) in the size the caller stored them; the
engine resizes once (``engine.images``) and records both sizes in every ``Generation`` so that answers
in absolute pixels of the *resized* image map back exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from unilm_nav.checkpoints.sampling import SamplingParams


@dataclass(frozen=True)
class ImageSize:
    """Width and height in pixels."""

    width: int
    height: int


@dataclass(frozen=True)
class Grammar:
    """An output constraint: a JSON schema (dict), a regular expression or an EBNF grammar (str)."""

    kind: str  # "json_schema" | "regex" | "ebnf"
    value: Any

    def __post_init__(self) -> None:
        if self.kind not in ("json_schema", "regex", "ebnf"):
            raise ValueError(f"Grammar.kind must be json_schema, regex or ebnf, got {self.kind!r}")


@dataclass(frozen=True)
class Request:
    """One model call: zero or more images (in prompt order) and the user text.

    ``stage`` names the pipeline stage (view_selection, affordance, base_pose, ...) for logs and the
    replay backend; ``grammar`` optionally constrains the answer.
    """

    text: str
    images: tuple[np.ndarray, ...] = ()
    stage: str = "generic"
    sampling: SamplingParams = field(default_factory=SamplingParams)
    grammar: Grammar | None = None
    system: str | None = None
    request_id: str = ""

    def __post_init__(self) -> None:
        for index, image in enumerate(self.images):
            if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
                shape = getattr(image, "shape", type(image).__name__)
                raise ValueError(f"Request.images[{index}] must be an H x W x 3 array, got {shape}")
            if image.dtype != np.uint8:
                raise ValueError(f"Request.images[{index}] must be uint8 RGB, got dtype {image.dtype}")

    def with_text(self, text: str) -> "Request":
        return dataclasses.replace(self, text=text)


@dataclass(frozen=True)
class Reading:
    """What a backend read from its model besides the text: a grounding ``point`` (original-image
    pixels) or a ``view`` index, and ``source``, what read it.

    Why: a backend plug-in may know the answer by other means than the digits its model wrote (the
    embedded model's pointer head: ``backends/transformers_pointer.py``). It hands that over as a
    value, never as rewritten text: the pipeline takes ``point`` for the first point of the parsed
    answer and ``view`` for the parsed view, the text stays the model's own, and the stage record
    notes the source.
    """

    point: tuple[float, float] | None = None
    view: int | None = None
    source: str = ""


@dataclass(frozen=True)
class Generation:
    """A backend's answer with the facts needed to interpret it.

    ``original_sizes``/``resized_sizes`` are per image, in prompt order; ``resized_sizes`` is what the
    vision encoder saw (absolute-pixel grammars answer in it). Times are seconds. A request that cannot
    be served (a prompt longer than the model's context, a batch that ran out of memory even alone)
    comes back with ``finish_reason == "error"``, no text and ``error`` saying why: one bad request
    never costs the others in its batch their answers.
    """

    text: str
    prompt_tokens: int
    completion_tokens: int
    original_sizes: tuple[ImageSize, ...] = ()
    resized_sizes: tuple[ImageSize, ...] = ()
    finish_reason: str = "stop"  # "stop" | "length"
    latency_s: float = 0.0
    model_time_s: float = 0.0
    reasoning: str = ""
    token_ids: tuple[int, ...] = ()
    reading: Reading | None = None  # what the backend read besides ``text`` (``Reading``)
    error: str = (
        ""  # why this request alone failed (finish_reason "error"); the others in its batch are answered
    )
    sampling: dict = field(
        default_factory=dict
    )  # the decoding settings applied (prompting.effective_sampling)


__all__ = ["Generation", "Grammar", "ImageSize", "Reading", "Request", "SamplingParams"]
