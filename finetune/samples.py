"""Records → training samples: the exact inference prompt, then the answer, loss on the answer only.

A sample is ``encode(prompt) + answer + <|im_end|>`` where ``encode`` is the engine's own
(``EngineView.encode``: chat template with generation prefix, one resize per image) and the tensors
come from the engine's own processor call (``model_inputs``, ``do_resize=False``). Labels are -100
everywhere except the answer tokens and ``<|im_end|>``, so the model learns to answer and to stop,
never to reproduce the prompt. Thinking checkpoints' generation prefix opens ``<think>``; their
target closes it first (``</think>\\n\\n`` + answer), which is what the engine's two-phase decode
continues from.

The boundary between prompt and answer is found by tokenizing the prompt and prompt+answer and
checking that the first is a prefix of the second; a BPE merge across the boundary would silently
shift the mask, so it raises ``SampleError`` instead.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from typing import Any

from unilm_nav.engine.images import ARCH_PATCH_SIZE, resized_size

from unilm_nav.errors import UserError

IGNORE_INDEX = -100
IM_END = "<|im_end|>"
THINK_CLOSE_PREFIX = "</think>\n\n"
SAMPLE_KEYS = ("input_ids", "attention_mask", "labels", "mm_token_type_ids", "pixel_values", "image_grid_thw")


class SampleError(UserError, ValueError):
    """A record cannot become a training sample (boundary mismatch, too long); names the record."""


@dataclass(frozen=True)
class RecordText:
    """The parts of a record the encoder needs (``images`` as H x W x 3 uint8 arrays)."""

    stage: str
    prompt: str
    answer: str
    images: tuple
    record_id: str = ""
    label: dict | None = None


def record_text(row: dict[str, Any]) -> RecordText:
    from unilm_nav.data_gen.records import row_images

    return RecordText(
        stage=row["stage"],
        prompt=row["prompt"],
        answer=row["answer"],
        images=row_images(row),
        record_id=f"{row.get('episode_id', '?')}/{row['stage']}",
        label=label_of(row),
    )


class SampleEncoder:
    """Builds samples through ``view`` (an ``EngineView``); ``max_length`` caps tokens per sample."""

    def __init__(self, view, max_length: int = 8192, aux_losses=(), base_pose_label: str = "labelled"):
        from .pose_labels import POSE_LABELS

        if base_pose_label not in POSE_LABELS:
            raise ValueError(f"base_pose_label must be one of {POSE_LABELS}, got {base_pose_label!r}")
        self.base_pose_label = base_pose_label
        self.view = view
        self.tokenizer = view.tokenizer
        self.max_length = max_length
        self.im_end_id = self.tokenizer.convert_tokens_to_ids(IM_END)
        self.aux_losses = tuple(aux_losses)  # finetune.aux_loss: their per-sample targets

    def target_text(self, answer: str) -> str:
        """What the model must write after the generation prefix, ending with ``<|im_end|>``."""
        prefix = THINK_CLOSE_PREFIX if self.view.thinking and "</think>" not in answer else ""
        return prefix + answer + IM_END

    def _ids(self, text: str) -> list[int]:
        return self.tokenizer(text, add_special_tokens=False)["input_ids"]

    def encode(self, record: RecordText) -> dict:
        """Tensors for one sample (no batch dimension except ``pixel_values`` / ``image_grid_thw``)."""
        from unilm_nav.engine.types import Request

        from .aux_loss import add_sample_targets
        from .pose_labels import relabel_base_pose

        record = relabel_base_pose(record, self.base_pose_label)
        encoded = self.view.encode(
            Request(text=record.prompt, images=tuple(record.images), stage=record.stage)
        )
        full_text = encoded.prompt + self.target_text(record.answer)
        prompt_ids, full_ids = self._ids(encoded.prompt), self._ids(full_text)
        if full_ids[: len(prompt_ids)] != prompt_ids:
            at = next(i for i, (a, b) in enumerate(zip(prompt_ids, full_ids)) if a != b) if prompt_ids else 0
            raise SampleError(
                f"record {record.record_id}: prompt+answer tokenizes differently from the prompt "
                f"at token {at}; the answer mask would be shifted"
            )
        answer_len = len(full_ids) - len(prompt_ids)
        inputs = self.view.model_inputs([full_text], [encoded.images])
        input_ids = inputs["input_ids"][0].cpu()
        if input_ids[-answer_len:].tolist() != full_ids[-answer_len:]:
            raise SampleError(
                f"record {record.record_id}: the processor's tokens end differently from the "
                f"tokenizer's answer tokens"
            )
        if input_ids.shape[0] > self.max_length:
            raise SampleError(
                f"record {record.record_id}: {input_ids.shape[0]} tokens > max_length "
                f"{self.max_length}; raise DataConfig.max_length or lower the pixel budget"
            )
        labels = input_ids.clone()
        labels[: input_ids.shape[0] - answer_len] = IGNORE_INDEX
        sample = {
            "input_ids": input_ids,
            "attention_mask": inputs["attention_mask"][0].cpu(),
            "labels": labels,
        }
        if "mm_token_type_ids" in inputs:
            sample["mm_token_type_ids"] = inputs["mm_token_type_ids"][0].cpu()
        if "pixel_values" in inputs:
            sample["pixel_values"] = inputs["pixel_values"].cpu()
            sample["image_grid_thw"] = inputs["image_grid_thw"].cpu()
        if self.aux_losses:
            add_sample_targets(self.aux_losses, sample, record, self)
        return sample


def image_size_from_bytes(image: Any) -> tuple[int, int]:
    """(width, height) of a stored image without decoding its pixels (PNG header only)."""
    from PIL import Image

    if isinstance(image, dict):
        with Image.open(io.BytesIO(image["bytes"])) as opened:
            return opened.size
    return image.size


def approximate_length(row: dict[str, Any], tokenizer, arch: str, budget, merge_size: int = 2) -> int:
    """Tokens of a sample from its text and image sizes, without resizing or processing pixels.

    Used to group batches by length; within a few template tokens of the exact length.
    """
    text_tokens = len(tokenizer(row["prompt"] + row["answer"], add_special_tokens=False)["input_ids"])
    patch = ARCH_PATCH_SIZE[arch]
    image_tokens = 0
    for image in row["images"]:
        width, height = image_size_from_bytes(image)
        size = resized_size(width, height, arch, budget)
        image_tokens += (size.width // patch) * (size.height // patch) // (merge_size * merge_size) + 2
    return text_tokens + image_tokens + 8


def label_of(row: dict[str, Any]) -> dict[str, Any]:
    label = row.get("label") or "{}"
    return json.loads(label) if isinstance(label, str) else dict(label)
