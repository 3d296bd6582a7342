"""The memory plan a run states before it loads anything, and the refusal when it cannot fit, on a
realistic 151k-vocabulary checkpoint; parameter counts of the real Qwen3-VL-4B config."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REAL_4B_CONFIG = (
    Path(__file__).parents[1] / "data" / "real_checkpoint_files" / "qwen3_vl_4b_instruct" / "config.json"
)


@pytest.fixture(scope="module")
def view_records(tmp_path_factory) -> str:
    """Affordance and view-selection records: two stages of different lengths."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    return str(
        write_synthetic_records(
            tmp_path_factory.mktemp("records") / "views",
            SyntheticConfig(train=4, val=2, stages=("affordance", "view_selection"), seed=3),
        )
    )


def _config(model: str, data: str, out: Path, **loop):
    from unilm_nav.finetune.presets import resolve_config

    return resolve_config(
        "lora-default",
        {
            "model": model,
            "data_dir": data,
            "out": str(out),
            "loop.progress": False,
            **{f"loop.{k}": v for k, v in loop.items()},
        },
    )


def test_dry_run_states_the_plan_and_loads_nothing(realistic_checkpoints, view_records, tmp_path, capsys):
    from unilm_nav.finetune.train import run

    out = tmp_path / "out"
    result = run(
        _config(realistic_checkpoints["Qwen3-VL-4B-Instruct"], view_records, out, batch_size=2), dry_run=True
    )
    printed = capsys.readouterr().out
    assert "tokens per sample: affordance 2 x mean" in printed and "view_selection 2 x mean" in printed
    assert (
        "estimated peak" in printed
        and "batch 2 x" in printed
        and "fp32, gradient checkpointing off" in printed
    )
    assert "memory budget:" in printed
    assert not out.exists() and result.step == 0 and result.memory.fits
    estimate = result.memory.estimate
    assert set(estimate.parts) == {"weights", "trainable state", "activations", "inputs", "logits", "runtime"}
    # the views stage is the longest; the estimate is for the batch of the longest samples
    views = next(s for s in result.memory.stages if s.stage == "view_selection")
    assert estimate.tokens == views.max > next(s for s in result.memory.stages if s.stage == "affordance").max


def test_the_all_positions_path_is_estimated_at_every_position(realistic_checkpoints, view_records, tmp_path):
    from unilm_nav.finetune.train import run

    model = realistic_checkpoints["Qwen3-VL-4B-Instruct"]
    ours = run(_config(model, view_records, tmp_path / "a", batch_size=2), dry_run=True).memory.estimate
    reference = run(
        _config(model, view_records, tmp_path / "b", batch_size=2, loss_logits="all"), dry_run=True
    ).memory.estimate
    ratio = reference.parts["logits"] / ours.parts["logits"]
    assert ratio == pytest.approx(ours.tokens / ours.supervised_tokens)
    assert reference.parts["logits"] > 10 * ours.parts["activations"]  # at 151k, what the issue measured


def test_a_run_that_cannot_fit_is_refused_before_the_model_loads(
    realistic_checkpoints, view_records, tmp_path
):
    from unilm_nav.finetune.memory_estimate import MemoryBudgetError
    from unilm_nav.finetune.train import run

    out = tmp_path / "out"
    with pytest.raises(
        MemoryBudgetError, match=r"--batch-size 4 needs an estimated .* more than the 0\.3 GB"
    ):
        run(
            _config(
                realistic_checkpoints["Qwen3-VL-4B-Instruct"],
                view_records,
                out,
                batch_size=4,
                memory_budget_gb=0.3,
            )
        )
    assert not (out / "config.json").exists()  # written only after the model is prepared


def test_the_cli_refuses_with_exit_status_2_and_one_line(
    realistic_checkpoints, view_records, tmp_path, capsys
):
    from unilm_nav.engine.cli import main

    code = main(
        [
            "tune",
            "--preset",
            "lora-default",
            "--model",
            realistic_checkpoints["Qwen3-VL-4B-Instruct"],
            "--data",
            view_records,
            "--out",
            str(tmp_path / "out"),
            "--batch-size",
            "4",
            "--dry-run",
            "--memory-budget-gb",
            "0.3",
            "--no-progress",
        ]
    )
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("unilm-nav tune: --batch-size 4 needs an estimated")
    assert "Traceback" not in captured.err and "--memory-budget-gb 0 skips this check" in lines[0]


def test_parameter_counts_of_the_real_4b_config():
    """Built on the meta device from the real config.json: no weights, exact counts."""
    from unilm_nav.finetune.config import AdapterConfig
    from unilm_nav.finetune.engine_view import model_class_for
    from unilm_nav.finetune.memory_estimate import parameter_counts

    config = json.loads(REAL_4B_CONFIG.read_text())
    text = config["text_config"]
    total, trainable = parameter_counts(
        config, model_class_for("qwen3_vl"), AdapterConfig(method="lora", r=16)
    )
    assert 4.3e9 < total < 4.6e9  # Qwen3-VL-4B: 4.4 B parameters, the head tied to the embeddings
    h, inter, kv = (
        text["hidden_size"],
        text["intermediate_size"],
        text["num_key_value_heads"] * text["head_dim"],
    )
    q = text["num_attention_heads"] * text["head_dim"]
    shapes = [(h, q), (h, kv), (h, kv), (q, h), (h, inter), (h, inter), (inter, h)]
    assert trainable == text["num_hidden_layers"] * sum(16 * (a + b) for a, b in shapes)


def test_the_layer_probe_adds_up_to_what_the_whole_model_saves(realistic_checkpoints, view_records):
    """The estimate's text activations (one probed layer x depth) against autograd's saved bytes over
    the whole model's forward on a real batch, LoRA, vision frozen, supervised logits."""
    import torch
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.batches import collate
    from unilm_nav.finetune.config import AdapterConfig, DataConfig, LoopConfig
    from unilm_nav.finetune.engine_view import EngineView, load_processor, model_class_for
    from unilm_nav.finetune.memory_estimate import estimate_peak
    from unilm_nav.finetune.model import load_base_model, prepare_for_tuning
    from unilm_nav.finetune.run_data import build_run_data
    from unilm_nav.finetune.supervised_loss import supervised_forward, supervised_positions

    checkpoint = resolve_checkpoint(realistic_checkpoints["Qwen3-VL-4B-Instruct"])
    data = build_run_data(
        view_records,
        DataConfig(),
        LoopConfig(batch_size=2),
        EngineView(checkpoint, load_processor(checkpoint)),
    )
    batch = collate([data.train_samples[i] for i in range(2)], data.pad_token_id)
    adapter = AdapterConfig(method="lora", r=8, alpha=16.0, dropout=0.05)
    model = prepare_for_tuning(load_base_model(checkpoint), adapter)
    owned = {p.untyped_storage().data_ptr() for p in (*model.parameters(), *model.buffers())}
    storages = {}

    def pack(tensor):
        if tensor.untyped_storage().data_ptr() not in owned:
            storages[tensor.untyped_storage().data_ptr()] = tensor.untyped_storage().nbytes()
        return tensor

    with torch.enable_grad(), torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        _, _loss = supervised_forward(model, batch)  # kept alive: its graph holds what was saved
    saved = sum(storages.values())
    tokens = batch["input_ids"].shape[1]
    positions = supervised_positions(batch["labels"])
    supervised = int(positions.keep.sum(1).max())
    estimate = estimate_peak(
        json.loads((checkpoint.path / "config.json").read_text()),
        model_class_for(checkpoint.arch),
        adapter,
        batch_size=2,
        tokens=tokens,
        supervised_tokens=supervised,
        image_patches=(),
        precision="fp32",
        gradient_checkpointing=False,
        attention="sdpa",
        loss_logits="supervised",
        runtime_bytes=0.0,
    )
    # the log-softmax is what autograd saves of the logits (the estimate also counts backward's gradients)
    expected = estimate.parts["activations"] + positions.count * 151936 * 4
    assert 0.8 < saved / expected < 1.25, (saved, estimate.parts)


def test_a_flat_qwen2_5_vl_config_with_a_trained_vision_tower(realistic_checkpoints, view_records, tmp_path):
    """Qwen2.5-VL's config.json keeps the text sizes at the top level; lora-default trains its vision
    blocks too, so the vision probe runs on its (windowed) block."""
    from unilm_nav.finetune.train import run

    plan = run(
        _config(
            realistic_checkpoints["Qwen2.5-VL-7B-Instruct"], view_records, tmp_path / "out", batch_size=2
        ),
        dry_run=True,
    ).memory
    assert plan.estimate.parts["activations"] > 0 and plan.estimate.parts["inputs"] > 0
    assert plan.estimate.tokens == max(s.max for s in plan.stages)


def test_the_estimate_leaves_the_random_state_alone(realistic_checkpoints):
    """It runs after set_seed and before the adapter's initialisation, which must not move."""
    import torch
    from unilm_nav.finetune.config import AdapterConfig
    from unilm_nav.finetune.engine_view import model_class_for
    from unilm_nav.finetune.memory_estimate import parameter_counts, probe_layer, probe_vision_block

    config = json.loads((Path(realistic_checkpoints["Qwen3-VL-4B-Instruct"]) / "config.json").read_text())
    arch, adapter = model_class_for("qwen3_vl"), AdapterConfig(tune_vision=True)
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    parameter_counts(config, arch, adapter)
    probe_layer(config, arch, adapter, "fp32", "eager")
    probe_vision_block(config, arch, adapter, "fp32", "eager")
    assert torch.equal(torch.rand(3), expected)
