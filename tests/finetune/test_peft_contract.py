"""peft's own test contract on a tiny Qwen3-VL: what LoRA promises, checked through our code paths."""

from __future__ import annotations

import pytest
import torch
from unilm_nav.engine.adapters import attach_adapter
from unilm_nav.finetune.batches import collate
from unilm_nav.finetune.config import AdapterConfig
from unilm_nav.finetune.data import load_split
from unilm_nav.finetune.export import save_adapter
from unilm_nav.finetune.model import load_base_model, prepare_for_tuning, trainable_summary
from unilm_nav.finetune.samples import SampleEncoder, record_text


@pytest.fixture(scope="module")
def batch(qwen3_view, mixed_records):
    encoder = SampleEncoder(qwen3_view)
    return collate([encoder.encode(record_text(r)) for r in list(load_split(mixed_records, "train"))[:3]], 0)


def _logits(model, batch):
    model.eval()
    with torch.no_grad():
        return model(**{k: v for k, v in batch.items() if k != "labels"}).logits


@pytest.fixture(scope="module")
def trained(qwen3_view, batch, tmp_path_factory):
    """A LoRA model after 3 AdamW steps, its state before, and its saved adapter folder."""
    torch.manual_seed(0)
    model = prepare_for_tuning(
        load_base_model(qwen3_view.checkpoint), AdapterConfig(r=8, alpha=16, dropout=0.0)
    )
    before = {k: v.clone() for k, v in model.state_dict().items()}
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    model.train()
    with torch.enable_grad():
        for _ in range(3):
            model(**batch).loss.backward()
            optimizer.step()
            optimizer.zero_grad()
    folder = save_adapter(model, tmp_path_factory.mktemp("contract") / "adapter")
    return model, before, folder


def test_lora_wraps_only_the_language_model_of_the_engine_class(qwen3_view, tiny_qwen2_5_vl):
    from peft.tuners.lora import LoraLayer
    from transformers import Qwen2_5_VLForConditionalGeneration, Qwen3VLForConditionalGeneration
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    for checkpoint, cls in (
        (qwen3_view.checkpoint, Qwen3VLForConditionalGeneration),
        (resolve_checkpoint(tiny_qwen2_5_vl), Qwen2_5_VLForConditionalGeneration),
    ):
        model = prepare_for_tuning(load_base_model(checkpoint), AdapterConfig(r=4))
        assert type(model.get_base_model()) is cls
        wrapped = [n for n, m in model.named_modules() if isinstance(m, LoraLayer)]
        assert len(wrapped) == 14 and all(".language_model.layers." in n for n in wrapped), wrapped
        assert all(".visual." not in n for n in trainable_summary(model).names)


def test_only_adapter_weights_change(trained):
    model, before, _ = trained
    after = model.state_dict()
    changed = {k for k in after if not torch.equal(after[k], before[k])}
    assert changed and all(".lora_A." in k or ".lora_B." in k for k in changed)
    assert any(".lora_B." in k for k in changed), "lora_B starts at zero and must have moved"


def test_save_load_round_trip(trained, qwen3_view, batch):
    model, _, folder = trained
    loaded = attach_adapter(load_base_model(qwen3_view.checkpoint), folder)
    assert torch.equal(_logits(loaded, batch), _logits(model, batch))


def test_merged_equals_base_plus_adapter(trained, qwen3_view, batch):
    model, _, folder = trained
    merged = attach_adapter(load_base_model(qwen3_view.checkpoint), folder, merge=True)
    assert not any("lora" in name for name, _ in merged.named_parameters()), "a plain transformers model"
    torch.testing.assert_close(_logits(merged, batch), _logits(model, batch), atol=1e-4, rtol=1e-4)


def test_disabling_the_adapter_restores_the_base(trained, qwen3_view, batch):
    model, _, _ = trained
    base = _logits(load_base_model(qwen3_view.checkpoint), batch)
    assert not torch.allclose(_logits(model, batch), base, atol=1e-3), "the adapter does change outputs"
    with model.disable_adapter():
        assert torch.equal(_logits(model, batch), base)


def test_gradient_checkpointing_gives_the_same_gradients(qwen3_view, batch):
    def lora_gradients(checkpointing):
        torch.manual_seed(0)
        model = prepare_for_tuning(
            load_base_model(qwen3_view.checkpoint),
            AdapterConfig(r=4, dropout=0.0),
            gradient_checkpointing=checkpointing,
        )
        for name, parameter in model.named_parameters():
            if "lora_B" in name:
                torch.nn.init.normal_(parameter, std=0.02)  # non-zero B, so lora_A gets a gradient too
        model.train()
        with torch.enable_grad():
            model(**batch).loss.backward()
        return {n: p.grad.clone() for n, p in model.named_parameters() if p.requires_grad}

    plain, checkpointed = lora_gradients(False), lora_gradients(True)
    assert plain.keys() == checkpointed.keys()
    for name in plain:
        torch.testing.assert_close(checkpointed[name], plain[name], atol=1e-5, rtol=1e-4)
