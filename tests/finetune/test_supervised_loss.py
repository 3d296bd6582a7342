"""The loss from the supervised positions only equals transformers' full ``labels=`` loss, in value and
in every trained parameter's gradient, on checkpoints shaped like the real ones (151,936-token
vocabulary, real configs shrunk): LoRA with an attention loss under eager attention, and full tuning."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(scope="module")
def mixed_large(tmp_path_factory) -> str:
    """Records of all three stages; view selection with 3 views, so prompts differ in length and the
    batch is right-padded."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    return str(
        write_synthetic_records(
            tmp_path_factory.mktemp("records") / "mixed_large",
            SyntheticConfig(train=6, val=3, stages=("affordance", "view_selection", "base_pose"), seed=2),
        )
    )


def _batch(checkpoint_dir: str, data_dir: str):
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.batches import collate
    from unilm_nav.finetune.config import DataConfig, LoopConfig
    from unilm_nav.finetune.engine_view import EngineView, load_processor
    from unilm_nav.finetune.run_data import build_run_data

    checkpoint = resolve_checkpoint(checkpoint_dir)
    data = build_run_data(
        data_dir,
        DataConfig(),
        LoopConfig(batch_size=3),
        EngineView(checkpoint, load_processor(checkpoint)),
    )
    stages = data.train["stage"]
    picked = [stages.index(s) for s in ("affordance", "view_selection", "base_pose")]
    return checkpoint, collate([data.train_samples[i] for i in picked], data.pad_token_id)


def _attention_loss(attentions) -> torch.Tensor:
    """A loss on one head's attention weights, as an auxiliary loss on attention (lab's pointer loss)
    would be: it reaches the lower layers only through ``output_attentions``."""
    return attentions[-1][:, 0].float().pow(2).sum(-1).mean()


def _gradients(model) -> dict[str, torch.Tensor]:
    grads = {
        name: p.grad.detach().clone()
        for name, p in model.named_parameters()
        if p.requires_grad and p.grad is not None
    }
    model.zero_grad(set_to_none=True)
    return grads


def _assert_same(reference: dict, ours: dict) -> None:
    assert reference.keys() == ours.keys() and reference
    for name, grad in reference.items():
        scale = float(grad.abs().max())
        assert scale > 0, f"{name} got no gradient: the comparison could not fail"
        torch.testing.assert_close(ours[name], grad, rtol=1e-4, atol=1e-5 * scale, msg=name)


def test_lora_with_an_attention_loss_matches_the_full_logits_loss(realistic_checkpoints, mixed_large):
    from unilm_nav.finetune.config import AdapterConfig
    from unilm_nav.finetune.model import load_base_model, prepare_for_tuning
    from unilm_nav.finetune.supervised_loss import supervised_forward, supervised_positions

    checkpoint, batch = _batch(realistic_checkpoints["Qwen3-VL-4B-Instruct"], mixed_large)
    assert (batch["attention_mask"] == 0).any(), "the batch should be padded"
    torch.manual_seed(0)
    model = prepare_for_tuning(
        load_base_model(checkpoint, "float32", "eager"),
        AdapterConfig(method="lora", r=8, alpha=16.0, dropout=0.0),
    )
    for name, parameter in model.named_parameters():  # LoRA B starts at zero: give every adapter weight a say
        if parameter.requires_grad:
            torch.nn.init.normal_(parameter, std=0.05)
    assert model.get_output_embeddings().weight.shape[0] == 151936

    full = model(**batch, output_attentions=True)
    (full.loss + _attention_loss(full.attentions)).backward()
    reference = _gradients(model)
    output, loss = supervised_forward(model, batch, output_attentions=True)
    (loss + _attention_loss(output.attentions)).backward()
    ours = _gradients(model)

    positions = supervised_positions(batch["labels"])
    assert output.logits.shape == (positions.count, 151936)
    assert positions.count < batch["labels"].numel() / 5  # the point: few positions carry labels
    torch.testing.assert_close(loss, full.loss, rtol=1e-6, atol=1e-6)
    _assert_same(reference, ours)


@pytest.mark.slow
def test_full_tuning_with_an_untied_head_matches_the_full_logits_loss(realistic_checkpoints, mixed_large):
    """Qwen2.5-VL-7B's head is its own parameter (not tied): its gradient rows must match too."""
    from unilm_nav.finetune.config import AdapterConfig
    from unilm_nav.finetune.model import load_base_model, prepare_for_tuning
    from unilm_nav.finetune.supervised_loss import supervised_forward

    checkpoint, batch = _batch(realistic_checkpoints["Qwen2.5-VL-7B-Instruct"], mixed_large)
    model = prepare_for_tuning(load_base_model(checkpoint, "float32", "sdpa"), AdapterConfig(method="full"))
    head = model.get_output_embeddings().weight
    assert head.requires_grad and head is not model.get_input_embeddings().weight

    full = model(**batch)
    full.loss.backward()
    reference = _gradients(model)
    _, loss = supervised_forward(model, batch)
    loss.backward()
    torch.testing.assert_close(loss, full.loss, rtol=1e-6, atol=1e-6)
    _assert_same(reference, _gradients(model))


def test_positions_follow_the_causal_shift():
    """Position t is kept when token t+1 has a label; the last position never is."""
    from unilm_nav.finetune.supervised_loss import supervised_positions

    labels = torch.tensor([[-100, -100, 5, 6, -100], [-100, 7, -100, -100, 8]])
    positions = supervised_positions(labels)
    assert positions.keep.tolist() == [[False, True, True, False, False], [True, False, False, True, False]]
    assert positions.targets.tolist() == [5, 6, 7, 8]


def test_eval_loss_is_the_same_on_both_paths(realistic_checkpoints, mixed_large):
    from accelerate import Accelerator
    from unilm_nav.finetune.evaluate import eval_loss
    from unilm_nav.finetune.model import load_base_model

    checkpoint, batch = _batch(realistic_checkpoints["Qwen3-VL-4B-Thinking"], mixed_large)
    model = load_base_model(checkpoint)
    accelerator = Accelerator(cpu=True)
    try:
        ours = eval_loss(model, [batch], accelerator)
        reference = eval_loss(model, [batch], accelerator, logits="all")
    finally:
        from accelerate.state import AcceleratorState, GradientState

        AcceleratorState._reset_state(reset_partial_state=False)
        GradientState._reset_state()
    assert ours == pytest.approx(reference, rel=1e-6)
