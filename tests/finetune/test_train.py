"""End to end on a tiny checkpoint: tune, export, serve through the engine, resume exactly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.formats.types import ImageGeometry
from unilm_nav.engine.types import Request, SamplingParams
from unilm_nav.finetune.data import load_split
from unilm_nav.finetune.presets import resolve_config
from unilm_nav.finetune.samples import label_of, record_text
from unilm_nav.finetune.train import TuneError, run


def _config(preset, model, data, out, **overrides):
    values = {"model": model, "data_dir": data, "out": str(out), "loop.progress": False, "loop.log_every": 10}
    values.update(overrides)
    return resolve_config(preset, values)


def _engine_answers(backend_config, data_dir):
    """Greedy answers of the engine backend to the train records, with each record."""
    backend = create_backend("transformers", backend_config)
    rows = list(load_split(data_dir, "train"))
    requests = [
        Request(text=r["prompt"], images=record_text(r).images, sampling=SamplingParams(max_new_tokens=48))
        for r in rows
    ]
    generations = backend.generate(requests)
    torch.set_grad_enabled(True)  # the backend turned autograd off process-wide
    return list(zip(rows, generations))


def _assert_exact_and_parsed(answers):
    for row, generation in answers:
        assert generation.text == row["answer"], (generation.text, row["answer"])
        geometry = ImageGeometry.from_sizes(generation.original_sizes[0], generation.resized_sizes[0])
        point = get_format(row["answer_format"]).parse(generation.text, geometry).target_point()
        label_u, label_v = label_of(row)["pixel"]
        assert math.dist((point.u, point.v), (label_u, label_v)) <= 0.5, "within the 0-1000 grid's rounding"


@pytest.fixture(scope="module")
def full_run(tiny_qwen3_vl, memorise_records, tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "full"
    return run(_config("full-tiny", tiny_qwen3_vl, memorise_records, out, **{"loop.max_steps": 100}))


def test_full_tuning_loss_falls_and_the_engine_answers_exactly(full_run, memorise_records):
    metrics = [json.loads(line) for line in (Path(full_run.out) / "metrics.jsonl").read_text().splitlines()]
    train_losses = [m["loss"] for m in metrics if "loss" in m]
    assert train_losses[0] > 20 * train_losses[-1], train_losses
    final = full_run.evals[-1][1]
    assert final["point_accuracy"] == 1.0 and final["answers"]["affordance"]["parsed"] == 4
    model_dir = Path(full_run.export_dir)
    assert (model_dir / "unilm_nav.json").exists() and (model_dir / "tokenizer.json").exists()
    _assert_exact_and_parsed(
        _engine_answers(BackendConfig(model=str(model_dir), device="cpu"), memorise_records)
    )


def test_run_outputs_config_manifest_curve_and_checkpoint(full_run, memorise_records):
    out = Path(full_run.out)
    config = json.loads((out / "config.json").read_text())
    assert config["preset"] == "full-tiny" and config["loop"]["max_steps"] == 100
    manifest = json.loads((out / "data_manifest.json").read_text())
    assert (
        manifest["splits"]["train"]["records"] == 4
        and len(manifest["splits"]["train"]["files"][0]["sha256"]) == 64
    )
    assert (out / "loss_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "checkpoints" / "latest").read_text().strip() == "step-0000100"
    tune = json.loads((Path(full_run.export_dir) / "tune_config.json").read_text())
    assert tune["tune"] == config and tune["arch"] == "qwen3_vl"
    card = (Path(full_run.export_dir) / "README.md").read_text()  # its own card, not a copy of the base's
    assert "the base model tuned in full" in card and "| preset | `full-tiny` |" in card
    assert "registry_name" not in json.loads((Path(full_run.export_dir) / "unilm_nav.json").read_text())
    assert json.loads((out / "summary.json").read_text())["steps"] == 100


def test_lora_adapter_and_its_merge_serve_the_memorised_answers(tiny_qwen3_vl, affordance_records, tmp_path):
    from unilm_nav.engine.cli import main

    result = run(
        _config(
            "lora-tiny",
            tiny_qwen3_vl,
            affordance_records,
            tmp_path / "lora",
            **{"loop.max_steps": 150, "loop.eval_records": 0},
        )
    )
    adapter = Path(result.export_dir)
    assert {"adapter_config.json", "adapter_model.safetensors", "tune_config.json"} <= {
        p.name for p in adapter.iterdir()
    }
    assert all("language_model" in k for k in load_file(str(adapter / "adapter_model.safetensors")))
    _assert_exact_and_parsed(
        _engine_answers(
            BackendConfig(model=tiny_qwen3_vl, adapter=str(adapter), device="cpu"), affordance_records
        )
    )
    assert main(["tune", "merge", str(adapter), "--out", str(tmp_path / "merged")]) == 0
    merged = json.loads((tmp_path / "merged" / "unilm_nav.json").read_text())
    assert merged["grammar"] == "qwen3-vl" and merged["tuned_from"]["method"] == "lora-merged"
    _assert_exact_and_parsed(
        _engine_answers(BackendConfig(model=str(tmp_path / "merged"), device="cpu"), affordance_records)
    )


def _adapter_tensors(out):
    return load_file(str(Path(out) / "adapter" / "adapter_model.safetensors"))


def test_stop_and_resume_equals_training_straight_through(tiny_qwen3_vl, mixed_records, tmp_path):
    """Dropout on, 3 stages, batches crossing epochs: 4 steps, stop, resume to 8 == 8 straight."""
    overrides = {
        "loop.max_steps": 8,
        "loop.batch_size": 2,
        "loop.log_every": 1,
        "adapter.dropout": 0.1,
        "loop.eval_records": 0,
        "data.stage_weights": (("view_selection", 2.0),),
    }
    stopped = run(
        _config(
            "lora-tiny",
            tiny_qwen3_vl,
            mixed_records,
            tmp_path / "a",
            **overrides,
            **{"loop.stop_after_steps": 4},
        )
    )
    assert not stopped.finished and stopped.step == 4 and stopped.export_dir is None
    resumed = run(
        _config("lora-tiny", tiny_qwen3_vl, mixed_records, tmp_path / "a", resume=True, **overrides)
    )
    straight = run(_config("lora-tiny", tiny_qwen3_vl, mixed_records, tmp_path / "b", **overrides))
    assert resumed.finished and resumed.step == straight.step == 8
    a, b = _adapter_tensors(tmp_path / "a"), _adapter_tensors(tmp_path / "b")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key  # bit for bit: the resume state is the exact tensors

    def losses(out):
        entries = [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines()]
        return [(e["step"], e["loss"]) for e in entries if "loss" in e]

    assert losses(tmp_path / "a") == losses(tmp_path / "b")
    assert resumed.last_loss == straight.last_loss
    checkpoint = Path(stopped.out) / "checkpoints" / "step-0000004"
    assert not [p.name for p in checkpoint.iterdir() if p.suffix not in (".json", ".safetensors")]


def test_resume_refuses_a_changed_config_and_a_fresh_run_refuses_old_checkpoints(
    full_run, tiny_qwen3_vl, memorise_records
):
    changed = _config(
        "full-tiny",
        tiny_qwen3_vl,
        memorise_records,
        full_run.out,
        resume=True,
        **{"loop.max_steps": 100, "optim.lr": 1e-4},
    )
    with pytest.raises(TuneError, match=r"optim.lr: 0.002 -> 0.0001"):
        run(changed)
    with pytest.raises(TuneError, match="already holds checkpoints; pass --resume"):
        run(_config("full-tiny", tiny_qwen3_vl, memorise_records, full_run.out, **{"loop.max_steps": 100}))


def test_bf16_lora_on_qwen2_5_vl_trains_and_serves(tiny_qwen2_5_vl, tmp_path):
    """The other architecture class, mixed precision, the absolute-pixel answer format."""
    from transformers import Qwen2_5_VLForConditionalGeneration
    from unilm_nav.engine.adapters import validate_adapter
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    data = write_synthetic_records(
        tmp_path / "records",
        SyntheticConfig(
            train=4, val=2, grounding_format="qwen2.5-vl", stages=("affordance", "view_selection")
        ),
    )
    result = run(
        _config(
            "lora-tiny",
            tiny_qwen2_5_vl,
            str(data),
            tmp_path / "bf16",
            **{"loop.max_steps": 3, "loop.precision": "bf16", "loop.eval_records": 2},
        )
    )
    assert result.finished and math.isfinite(result.last_loss)
    assert result.evals[-1][1]["answers"]["affordance"]["n"] == 1
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(tiny_qwen2_5_vl)
    report = validate_adapter(result.export_dir, model)
    assert report.language_modules and not report.vision_modules
    backend = create_backend(
        "transformers", BackendConfig(model=tiny_qwen2_5_vl, adapter=result.export_dir, device="cpu")
    )
    torch.set_grad_enabled(True)
    assert backend.coordinate_format == "qwen2.5-vl"


def _text_weights(model_dir) -> dict:
    return {
        k: v
        for k, v in load_file(str(Path(model_dir) / "model.safetensors")).items()
        if ".visual." not in f".{k}"
    }


def test_language_layers_train_the_top_layer_only_and_lower_layers_stay_bit_for_bit(
    tiny_qwen3_vl, memorise_records, tmp_path
):
    """``--language-layers -1``: a full run changes the last decoder layer and the final norm, while
    the embeddings and every lower layer leave the export byte-identical to the base; a LoRA run
    wraps the last layer's linears alone."""
    import re

    out = run(
        _config(
            "full-tiny",
            tiny_qwen3_vl,
            memorise_records,
            tmp_path / "top",
            **{"loop.max_steps": 5, "adapter.language_layers": (-1,)},
        )
    )
    before, after = _text_weights(tiny_qwen3_vl), _text_weights(out.export_dir)
    layer = re.compile(r"language_model\.layers\.(\d+)\.")
    last = max(int(m.group(1)) for k in before if (m := layer.search(k)))
    assert last >= 1, "the fixture needs two layers or more"
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed, "the top layer trained"
    for key in changed:
        found = layer.search(key)
        assert (found and int(found.group(1)) == last) or key.endswith("language_model.norm.weight"), key
    assert any(f"layers.{last}.mlp" in k for k in changed)
    assert not any("embed_tokens" in k for k in changed)

    lora = run(
        _config(
            "lora-tiny",
            tiny_qwen3_vl,
            memorise_records,
            tmp_path / "lora-top",
            **{"loop.max_steps": 1, "loop.eval_records": 0, "adapter.language_layers": (last,)},
        )
    )
    keys = _adapter_tensors(lora.out)
    assert keys and all(f"layers.{last}." in k for k in keys), sorted(keys)[:3]


def test_language_layers_refuse_a_layer_that_does_not_exist_and_an_empty_list(
    tiny_qwen3_vl, memorise_records, tmp_path
):
    with pytest.raises(TuneError, match="layer 9 does not exist"):
        run(
            _config(
                "full-tiny",
                tiny_qwen3_vl,
                memorise_records,
                tmp_path / "nine",
                **{"loop.max_steps": 1, "adapter.language_layers": (9,)},
            )
        )
    with pytest.raises(ValueError, match="language_layers is empty"):
        _config(
            "full-tiny",
            tiny_qwen3_vl,
            memorise_records,
            tmp_path / "empty",
            **{"adapter.language_layers": ()},
        )


def test_freeze_keeps_the_matched_parameters_and_a_pattern_matching_nothing_is_refused(
    tiny_qwen3_vl, memorise_records, tmp_path
):
    """``--freeze``: with the last layer's attention scores frozen (q/k and their norms, the input
    norm) its values and MLP still train, and the matched tensors leave the export unchanged."""
    import re

    pattern = r"layers\.1\.(input_layernorm|self_attn\.(q|k)_)"
    out = run(
        _config(
            "full-tiny",
            tiny_qwen3_vl,
            memorise_records,
            tmp_path / "frozen",
            **{"loop.max_steps": 5, "adapter.language_layers": (1,), "adapter.freeze": pattern},
        )
    )
    before, after = _text_weights(tiny_qwen3_vl), _text_weights(out.export_dir)
    matched = [k for k in before if re.search(pattern, k)]
    assert {k.split("layers.1.")[1] for k in matched} >= {
        "input_layernorm.weight",
        "self_attn.q_proj.weight",
        "self_attn.k_proj.weight",
        "self_attn.q_norm.weight",
    }
    assert all(torch.equal(before[k], after[k]) for k in matched)
    assert not torch.equal(
        before["model.language_model.layers.1.self_attn.v_proj.weight"],
        after["model.language_model.layers.1.self_attn.v_proj.weight"],
    )
    with pytest.raises(TuneError, match="matches no trainable parameter"):
        run(
            _config(
                "full-tiny",
                tiny_qwen3_vl,
                memorise_records,
                tmp_path / "nothing",
                **{"loop.max_steps": 1, "adapter.freeze": r"layers\.0\.mlp", "adapter.language_layers": (1,)},
            )
        )
    with pytest.raises(ValueError, match="is not a regular expression"):
        _config(
            "full-tiny", tiny_qwen3_vl, memorise_records, tmp_path / "bad", **{"adapter.freeze": "layers.("}
        )
