"""Training samples: the engine's prompt and resize path, loss on the answer only, correct batching."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from unilm_nav.engine.types import Request
from unilm_nav.finetune.batches import collate
from unilm_nav.finetune.data import load_split
from unilm_nav.finetune.samples import IGNORE_INDEX, RecordText, SampleEncoder, SampleError, record_text


def _rows(data_dir, split="train"):
    return list(load_split(data_dir, split))


def test_labels_mask_everything_but_the_answer_and_im_end(qwen3_view, affordance_records):
    encoder = SampleEncoder(qwen3_view)
    record = record_text(_rows(affordance_records)[0])
    sample = encoder.encode(record)
    labels, ids = sample["labels"], sample["input_ids"]
    kept = labels != IGNORE_INDEX
    first = int(kept.nonzero()[0])
    assert kept[first:].all() and not kept[:first].any(), "the answer is one contiguous suffix"
    assert torch.equal(labels[kept], ids[kept])
    tokenizer = qwen3_view.tokenizer
    assert tokenizer.decode(ids[kept]) == record.answer + "<|im_end|>"
    prompt = qwen3_view.encode(Request(text=record.prompt, images=record.images)).prompt
    collapsed = re.sub(r"(<\|image_pad\|>)+", "<|image_pad|>", tokenizer.decode(ids[:first]))
    assert collapsed == prompt, "the prompt tokens are the engine's prompt (image pads expanded)"
    assert prompt.endswith("<|im_start|>assistant\n"), "the generation prefix the engine sends"


def test_training_resize_path_equals_the_engine_backend(qwen3_backend, qwen3_view, mixed_records):
    """Same pixel_values / image_grid_thw / prompt ids as TransformersBackend.model_inputs."""
    encoder = SampleEncoder(qwen3_view)
    for row in _rows(mixed_records)[:3]:
        record = record_text(row)
        sample = encoder.encode(record)
        encoded = qwen3_backend.encode(Request(text=record.prompt, images=record.images))
        engine = qwen3_backend.model_inputs([encoded.prompt], [encoded.images])
        prompt_len = engine["input_ids"].shape[1]
        assert torch.equal(sample["input_ids"][:prompt_len], engine["input_ids"][0].cpu())
        assert torch.equal(sample["pixel_values"], engine["pixel_values"].cpu())
        assert torch.equal(sample["image_grid_thw"], engine["image_grid_thw"].cpu())
        assert torch.equal(sample["mm_token_type_ids"][:prompt_len], engine["mm_token_type_ids"][0].cpu())


def test_resize_path_on_qwen2_5_vl(tiny_qwen2_5_vl, mixed_records):
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.finetune.engine_view import EngineView

    backend = create_backend("transformers", BackendConfig(model=tiny_qwen2_5_vl, device="cpu"))
    torch.set_grad_enabled(True)  # the backend switches autograd off process-wide
    view = EngineView(backend.checkpoint, backend.processor)
    record = record_text(_rows(mixed_records)[0])
    sample = SampleEncoder(view).encode(record)
    encoded = backend.encode(Request(text=record.prompt, images=record.images))
    engine = backend.model_inputs([encoded.prompt], [encoded.images])
    assert torch.equal(sample["pixel_values"], engine["pixel_values"].cpu())
    assert view.budget == backend.budget


def test_view_selection_sample_carries_every_view(qwen3_view, mixed_records):
    row = next(r for r in _rows(mixed_records) if r["stage"] == "view_selection")
    sample = SampleEncoder(qwen3_view).encode(record_text(row))
    grid = sample["image_grid_thw"]
    assert grid.shape == (3, 3)
    assert sample["pixel_values"].shape[0] == int(grid.prod(dim=1).sum())
    image_pad = qwen3_view.tokenizer.convert_tokens_to_ids("<|image_pad|>")
    assert int((sample["input_ids"] == image_pad).sum()) == int(grid.prod(dim=1).sum()) // 4


def test_collate_pads_right_and_concatenates_images_in_order(qwen3_view, mixed_records):
    encoder = SampleEncoder(qwen3_view)
    samples = [encoder.encode(record_text(r)) for r in _rows(mixed_records)[:3]]
    batch = collate(samples, pad_token_id=0)
    length = max(s["input_ids"].shape[0] for s in samples)
    assert batch["input_ids"].shape == (3, length)
    for i, s in enumerate(samples):
        n = s["input_ids"].shape[0]
        assert torch.equal(batch["input_ids"][i, :n], s["input_ids"])
        assert (batch["labels"][i, n:] == IGNORE_INDEX).all() and (batch["attention_mask"][i, n:] == 0).all()
    assert torch.equal(batch["pixel_values"], torch.cat([s["pixel_values"] for s in samples]))
    assert torch.equal(batch["image_grid_thw"], torch.cat([s["image_grid_thw"] for s in samples]))
    left = collate(samples, pad_token_id=0, padding_side="left")
    n = samples[0]["input_ids"].shape[0]
    assert torch.equal(left["input_ids"][0, length - n :], samples[0]["input_ids"])


def test_batched_loss_equals_per_sample_losses(tiny_qwen3_vl, qwen3_view, mixed_records):
    """Right padding and image concatenation change nothing: each row's loss is its own."""
    from unilm_nav.finetune.model import load_base_model

    model = load_base_model(qwen3_view.checkpoint).eval()
    encoder = SampleEncoder(qwen3_view)
    samples = [encoder.encode(record_text(r)) for r in _rows(mixed_records)[:3]]
    with torch.no_grad():
        logits = model(**{k: v for k, v in collate(samples, 0).items() if k != "labels"}).logits
        for i, sample in enumerate(samples):
            alone = model(**collate([sample], 0)).loss
            labels = collate(samples, 0)["labels"][i]
            in_batch = torch.nn.functional.cross_entropy(
                logits[i, :-1], labels[1:], ignore_index=IGNORE_INDEX
            )
            assert torch.allclose(alone, in_batch, atol=1e-4)


def test_thinking_checkpoint_target_closes_the_think_block(tiny_qwen3_vl_thinking, affordance_records):
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.engine_view import EngineView, load_processor

    checkpoint = resolve_checkpoint(tiny_qwen3_vl_thinking)
    view = EngineView(checkpoint, load_processor(checkpoint))
    record = record_text(_rows(affordance_records)[0])
    sample = SampleEncoder(view).encode(record)
    kept = sample["input_ids"][sample["labels"] != IGNORE_INDEX]
    assert view.tokenizer.decode(kept) == "</think>\n\n" + record.answer + "<|im_end|>"


def test_boundary_merge_and_overlong_samples_raise_named_errors(qwen3_view):
    image = np.full((96, 128, 3), 120, dtype=np.uint8)
    encoder = SampleEncoder(qwen3_view, max_length=20)
    with pytest.raises(SampleError, match="ep-1/affordance: .* > max_length 20"):
        encoder.encode(RecordText("affordance", "Point at it.", "[1]", (image,), "ep-1/affordance"))

    class MergingTokenizer:
        """Tokenizes the prompt and prompt+answer inconsistently, as a BPE merge across the boundary would."""

        def __init__(self, inner):
            self.inner = inner

        def __call__(self, text, **kwargs):
            ids = self.inner(text, **kwargs)["input_ids"]
            return {"input_ids": ids if text.endswith("assistant\n") else [ids[0] + 1] + ids[1:]}

        def __getattr__(self, name):
            return getattr(self.inner, name)

    merging = SampleEncoder(qwen3_view)
    merging.tokenizer = MergingTokenizer(qwen3_view.tokenizer)
    with pytest.raises(SampleError, match="ep-2/affordance: prompt\\+answer tokenizes differently"):
        merging.encode(RecordText("affordance", "Point at it.", "[1]", (image,), "ep-2/affordance"))
