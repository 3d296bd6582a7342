"""vLLM against the transformers backend on the same checkpoint and requests, side by side in one run.

Both backends get the same mixed workload (text-only, one image and five images, as the pipeline's
stages send), greedy decoding and the same batch size; each is timed best-of-N after a warm-up,
free and under a JSON-schema constraint, and the free outputs are compared token for token. The two
run one after the other, never at once, so neither steals the other's cores. Startup (load, and
for vLLM its engine processes and memory profiling) is reported separately from requests/s.

    .venv-vllm/bin/python -m unilm_nav.engine.backends.vllm_bench --requests 32 --out bench.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class VLLMBenchConfig:
    """``model`` empty means: build a tiny Qwen3-VL checkpoint vLLM accepts, in a temporary directory."""

    model: str = ""
    requests: int = 32
    max_new_tokens: int = 32
    batch_size: int = 32
    image_width: int = 160
    image_height: int = 224
    seed: int = 0
    repeats: int = 3
    device: str = "auto"
    gpu_memory_utilization: float | None = None
    out: str | None = None


def workload(cfg: VLLMBenchConfig):
    """The engine benchmark's requests (``engine.bench.workload``), so both benchmarks measure the same."""
    from ..bench import workload as engine_workload

    return engine_workload(cfg)


def _best_of(repeats: int, function, *args):
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function(*args)
        best = min(best, time.perf_counter() - start)
    return result, best


def measure(name: str, model: str, cfg: VLLMBenchConfig) -> tuple[dict, list]:
    """Start one backend, warm it up, time the workload; returns figures and the free outputs."""
    from . import BackendConfig, create_backend

    extra = (
        (("gpu_memory_utilization", cfg.gpu_memory_utilization),)
        if name == "vllm" and cfg.gpu_memory_utilization
        else ()
    )
    free, constrained = workload(cfg)
    start = time.perf_counter()
    backend = create_backend(
        name, BackendConfig(model=model, device=cfg.device, max_batch_size=cfg.batch_size, extra=extra)
    )
    startup_s = time.perf_counter() - start
    try:
        backend.generate(free[:3] + constrained[:3])  # warm-up: allocations, kernels, grammar compilation
        outputs, free_s = _best_of(cfg.repeats, backend.generate, free)
        answers, constrained_s = _best_of(cfg.repeats, backend.generate, constrained)
    finally:
        backend.close()
    tokens = sum(g.completion_tokens for g in outputs)
    figures = {
        "startup_s": startup_s,
        "requests_per_s": cfg.requests / free_s,
        "output_tokens_per_s": tokens / free_s,
        "constrained_requests_per_s": cfg.requests / constrained_s,
        "constrained_valid_json": sum(_is_json(g.text) for g in answers),
    }
    return figures, outputs


def _is_json(text: str) -> bool:
    try:
        json.loads(text)
        return True
    except json.JSONDecodeError:
        return False


def run(cfg: VLLMBenchConfig) -> dict:
    import platform

    import torch

    with tempfile.TemporaryDirectory() as tmp:
        model = cfg.model
        if not model:
            from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

            tiny = TinyConfig(arch="qwen3_vl", seed=cfg.seed)
            model = str(make_tiny_checkpoint(f"{tmp}/tiny", tiny))
        hf, hf_outputs = measure("transformers", model, cfg)
        vllm, vllm_outputs = measure("vllm", model, cfg)
    import vllm as vllm_module

    same = sum(a.token_ids == b.token_ids for a, b in zip(hf_outputs, vllm_outputs))
    result = {
        "config": asdict(cfg),
        "machine": {
            "processor": platform.processor() or platform.machine(),
            "cuda": torch.cuda.is_available(),
            "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            "torch": torch.__version__,
            "vllm": vllm_module.__version__,
        },
        "transformers": hf,
        "vllm": vllm,
        "vllm_speedup": vllm["requests_per_s"] / hf["requests_per_s"],
        "identical_outputs": same,
    }
    print(f"{'':14}{'startup s':>10}{'req/s':>9}{'tok/s':>9}{'constrained req/s':>19}{'valid JSON':>12}")
    for name, figures in (("transformers", hf), ("vllm", vllm)):
        print(
            f"{name:14}{figures['startup_s']:10.1f}{figures['requests_per_s']:9.2f}{figures['output_tokens_per_s']:9.1f}"
            f"{figures['constrained_requests_per_s']:19.2f}{figures['constrained_valid_json']:>9}/{cfg.requests}"
        )
    print(
        f"vLLM / transformers: {result['vllm_speedup']:.2f}x requests/s; identical greedy outputs {same}/{cfg.requests}"
    )
    if cfg.out:
        with open(cfg.out, "w") as handle:
            json.dump(result, handle, indent=2)
    return result


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = VLLMBenchConfig()
    parser.add_argument("--model", default=defaults.model, help="checkpoint (default: a fresh tiny Qwen3-VL)")
    for field in (
        "requests",
        "max_new_tokens",
        "batch_size",
        "image_width",
        "image_height",
        "seed",
        "repeats",
    ):
        parser.add_argument("--" + field.replace("_", "-"), type=int, default=getattr(defaults, field))
    parser.add_argument("--device", default=defaults.device)
    parser.add_argument(
        "--gpu-memory-utilization", type=float, default=None, help="vLLM's share of GPU memory (RAM on CPU)"
    )
    parser.add_argument("--out", help="write the figures as JSON here")
    args = parser.parse_args(argv)
    return run(VLLMBenchConfig(**{k: v for k, v in vars(args).items()}))


if __name__ == "__main__":  # vLLM starts engine processes; keep the entry point guarded
    main()
