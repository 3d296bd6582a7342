"""The user's preset on a realistic checkpoint: ``lora-qwen3vl-4b`` (the real 151k tokenizer, template and
config, shrunk, random weights) tunes for a few steps, and the engine serves the adapter it exports."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.formats import get_format
from unilm_nav.engine.formats.types import ImageGeometry
from unilm_nav.engine.types import ImageSize, Request, SamplingParams
from unilm_nav.finetune.data import load_split
from unilm_nav.finetune.presets import resolve_config
from unilm_nav.finetune.samples import record_text
from unilm_nav.finetune.train import run


@pytest.mark.parametrize("name", ["Qwen3-VL-4B-Instruct", "Qwen2.5-VL-7B-Instruct"])
def test_lora_preset_tunes_and_the_engine_serves_the_adapter(
    name, realistic_checkpoints, affordance_records, tmp_path
):
    model = realistic_checkpoints[name]
    cfg = resolve_config(
        "lora-qwen3vl-4b",
        {
            "model": model,
            "data_dir": affordance_records,
            "out": str(tmp_path / "lora"),
            "loop.progress": False,
            "loop.max_steps": 3,
            "loop.batch_size": 2,
            "loop.grad_accum": 1,
            "loop.precision": "fp32",
            "loop.gradient_checkpointing": False,
            "loop.eval_records": 0,
            "data.num_workers": 0,
            "optim.lr": 5e-2,
        },
    )
    result = run(cfg)
    adapter = Path(result.export_dir)
    tensors = load_file(str(adapter / "adapter_model.safetensors"))
    assert any("lora_B" in k and v.abs().max() > 0 for k, v in tensors.items()), "the adapter learned nothing"
    rows = list(load_split(affordance_records, "train"))[:2]
    fmt = get_format("qwen3-vl" if "Qwen3" in name else "qwen2.5-vl")
    base = create_backend("transformers", BackendConfig(model=model, device="cpu"))
    tuned = create_backend("transformers", BackendConfig(model=model, adapter=str(adapter), device="cpu"))
    requests = []
    for row in rows:
        images = record_text(row).images
        height, width = images[0].shape[
            :2
        ]  # bounded as the pipeline bounds it (absolute pixels: the resized image)
        geometry = ImageGeometry.from_sizes(ImageSize(width, height), tuned.resized_size(width, height))
        requests.append(
            Request(
                text=row["prompt"],
                images=images,
                grammar=fmt.grammar(geometry=geometry),
                sampling=SamplingParams(max_new_tokens=40),
            )
        )
    for generation in tuned.generate(requests):
        geometry = ImageGeometry.from_sizes(generation.original_sizes[0], generation.resized_sizes[0])
        assert fmt.parse(generation.text, geometry).points
    encoded = base.encode(requests[0])
    inputs = base.model_inputs([encoded.prompt], [encoded.images])
    with torch.no_grad():
        before = base.model(**inputs).logits[0, -1]
        after = tuned.model(**inputs).logits[0, -1]
    torch.set_grad_enabled(True)  # the backend turned autograd off process-wide
    assert before.shape[-1] >= 151_643 and not torch.allclose(before, after), (
        "the served adapter changes nothing"
    )
