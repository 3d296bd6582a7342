"""``python -m unilm_nav.finetune.memory_table``: the memory estimate for the real Qwen3-VL sizes on GPUs.

For each size (2B, 4B, 8B) and method (the LoRA preset's settings, and full tuning), the estimated
peak of one step (``memory_estimate.estimate_peak``: exact parameter counts on the meta device,
activations measured per token on one real-width layer) and the largest batch that fits 24, 48 and
80 GB. The 4B config is the real one (``tests/data/real_checkpoint_files``); 2B and 8B are that
config with the published widths and depths of Qwen3-VL-2B/8B-Instruct (``SIZES``). Tokens per sample
default to the longest sample of a 5-view ``unilm-nav gen`` dataset at 480x640 (``docs/finetune.md``).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

CONFIG_4B = (
    Path(__file__).resolve().parents[1]
    / "tests"
    / "data"
    / "real_checkpoint_files"
    / "qwen3_vl_4b_instruct"
    / "config.json"
)
# What differs from the 4B config.json in the released 2B and 8B configs.
SIZES = {
    "Qwen3-VL-2B": {
        "text": {
            "hidden_size": 2048,
            "intermediate_size": 6144,
            "num_hidden_layers": 28,
            "num_attention_heads": 16,
            "tie_word_embeddings": True,
        },
        "vision": {"out_hidden_size": 2048},
        "tie": True,
    },
    "Qwen3-VL-4B": {"text": {}, "vision": {}, "tie": True},
    "Qwen3-VL-8B": {
        "text": {
            "hidden_size": 4096,
            "intermediate_size": 12288,
            "num_hidden_layers": 36,
            "num_attention_heads": 32,
            "tie_word_embeddings": False,
        },
        "vision": {
            "depth": 27,
            "hidden_size": 1152,
            "intermediate_size": 4304,
            "out_hidden_size": 4096,
            "deepstack_visual_indexes": [8, 16, 24],
        },
        "tie": False,
    },
}
GPUS_GB = (24, 48, 80)


def size_config(name: str) -> dict:
    config = json.loads(CONFIG_4B.read_text())
    size = SIZES[name]
    out = copy.deepcopy(config)
    out["text_config"].update(size["text"])
    out["vision_config"].update(size["vision"])
    out["tie_word_embeddings"] = size["tie"]
    return out


def rows(tokens: int, supervised: int, patches: tuple[int, ...], max_batch: int = 16) -> list[dict]:
    from .config import AdapterConfig
    from .engine_view import model_class_for
    from .memory_estimate import GB, estimate_peak, largest_fitting_batch

    methods = {
        "LoRA r16 (lora-qwen3vl-4b)": AdapterConfig(method="lora", r=16, alpha=32.0, dropout=0.05),
        "full (vision frozen)": AdapterConfig(method="full"),
    }
    out = []
    for name in SIZES:
        config = size_config(name)
        arch = model_class_for(config["model_type"])
        for method, adapter in methods.items():
            for checkpointing in (True, False):

                def estimate(batch, adapter=adapter, checkpointing=checkpointing, config=config, arch=arch):
                    return estimate_peak(
                        config,
                        arch,
                        adapter,
                        batch_size=batch,
                        tokens=tokens,
                        supervised_tokens=supervised,
                        image_patches=patches,
                        precision="bf16",
                        gradient_checkpointing=checkpointing,
                        attention="sdpa",
                        loss_logits="supervised",
                        runtime_bytes=0.0,
                        foreach_step=True,
                    )

                one = estimate(1)
                four = estimate(4)
                out.append(
                    {
                        "model": name,
                        "method": method,
                        "gradient_checkpointing": checkpointing,
                        "fixed_gb": (one.parts["weights"] + one.parts["trainable state"]) / GB,
                        "per_sample_gb": (_per_batch(four) - _per_batch(one)) / 3 / GB,
                        "step_gb": four.step_temporaries / GB,
                        "batch4_gb": four.total / GB,
                        **{
                            f"fits_{gpu}": largest_fitting_batch(estimate, gpu * GB, max_batch)
                            for gpu in GPUS_GB
                        },
                    }
                )
    return out


def _per_batch(estimate) -> float:
    return sum(estimate.parts[k] for k in ("activations", "inputs", "logits"))


def markdown(table: list[dict], max_batch: int) -> str:
    lines = [
        "| model | method | grad. ckpt | weights + trained state | per sample | AdamW step buffer | batch 4 | "
        + " | ".join(f"largest batch, {g} GB" for g in GPUS_GB)
        + " |",
        "| --- | --- | --- | --- | --- | --- | --- | " + " | ".join("---" for _ in GPUS_GB) + " |",
    ]
    for r in table:
        fits = " | ".join(
            (f"{r[f'fits_{g}']}" if r[f"fits_{g}"] < max_batch else f">= {max_batch}")
            if r[f"fits_{g}"]
            else "does not fit"
            for g in GPUS_GB
        )
        lines.append(
            f"| {r['model']} | {r['method']} | {'on' if r['gradient_checkpointing'] else 'off'} | "
            f"{r['fixed_gb']:.1f} GB | {r['per_sample_gb']:.2f} GB | {r['step_gb']:.1f} GB | {r['batch4_gb']:.1f} GB | "
            f"{fits} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.finetune.memory_table", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--tokens", type=int, default=1716, help="tokens of the longest sample")
    parser.add_argument("--supervised", type=int, default=55, help="labelled tokens of the longest answer")
    parser.add_argument(
        "--patches",
        type=int,
        nargs="+",
        default=[1200] * 5,
        help="vision patches per image of a sample (480x640 at patch 16: 1200)",
    )
    parser.add_argument("--max-batch", type=int, default=16)
    args = parser.parse_args(argv)
    print(markdown(rows(args.tokens, args.supervised, tuple(args.patches), args.max_batch), args.max_batch))
    return 0


if __name__ == "__main__":
    sys.exit(main())
