"""Engine benchmark: the batched backend vs a plain sequential ``model.generate`` loop.

Both paths get identical inputs (the engine's resized images and prompts) and greedy decoding, so
their outputs must be equal token for token; the figure is requests/s and their ratio. A second
measurement times the same batched workload with and without a JSON-schema constraint.

    python -m unilm_nav.engine.bench --requests 32
    python -m unilm_nav.engine.bench --model DIR --memory-batches 1,4,8   # + peak memory per K=5 request

The memory figure is the resident set's high-water mark (Linux ``VmHWM``, reset before each batch
through ``/proc/self/clear_refs``) above what the loaded model holds, per request, for batches of
pipeline-sized view-selection requests (five 480x640 views).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class EngineBenchConfig:
    """``model`` empty means: build a tiny Qwen3-VL checkpoint in a temporary directory."""

    model: str = ""
    requests: int = 32
    max_new_tokens: int = 32
    batch_size: int = 32
    image_width: int = 160
    image_height: int = 224
    seed: int = 0
    repeats: int = 3
    memory_batches: tuple[int, ...] = ()
    out: str | None = None


def workload(cfg):
    """Mixed requests: text-only, one image, and K=5 images, as the pipeline's stages send; free and
    constrained. ``cfg`` needs ``seed``, ``requests``, ``max_new_tokens``, ``image_width``/``image_height``."""
    import numpy as np

    from .types import Grammar, Request, SamplingParams

    rng = np.random.default_rng(cfg.seed)
    sampling = SamplingParams(max_new_tokens=cfg.max_new_tokens)
    requests = []
    for i in range(cfg.requests):
        kind = i % 3
        n_images = (0, 1, 5)[kind]
        images = tuple(
            rng.integers(0, 256, (cfg.image_height, cfg.image_width, 3), dtype=np.uint8)
            for _ in range(n_images)
        )
        requests.append(
            Request(text=f"Request {i}: point to the cup on the table.", images=images, sampling=sampling)
        )
    # Qwen3-VL's single-point answer with bounded integers, so a random model's answer terminates.
    coordinate = {"type": "integer", "minimum": 0, "maximum": 1000}
    point = {"type": "array", "items": coordinate, "minItems": 2, "maxItems": 2}
    schema = {
        "type": "array",
        "minItems": 1,
        "maxItems": 1,
        "items": {
            "type": "object",
            "properties": {"point_2d": point},
            "required": ["point_2d"],
            "additionalProperties": False,
        },
    }
    constrained = [
        Request(text=r.text, images=r.images, sampling=r.sampling, grammar=Grammar("json_schema", schema))
        for r in requests
    ]
    return requests, constrained


def _timed(function, *args):
    start = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - start


def _is_json(text: str) -> bool:
    try:
        json.loads(text)
        return True
    except json.JSONDecodeError:
        return False


def _sequential_generate(backend, requests):
    """The naive path: one ``model.generate`` per request, nothing batched."""
    from transformers import GenerationConfig

    outputs = []
    for request in requests:
        encoded = backend.encode(request)
        inputs = backend.model_inputs([encoded.prompt], [encoded.images])
        config = GenerationConfig(
            max_new_tokens=request.sampling.max_new_tokens,
            do_sample=False,
            eos_token_id=backend.stop_token_ids,
            pad_token_id=backend.pad_token_id,
        )
        generated = backend.model.generate(**inputs, generation_config=config)
        tokens = generated[0, inputs["input_ids"].shape[1] :].tolist()
        end = next((k + 1 for k, t in enumerate(tokens) if t in backend.stop_token_ids), len(tokens))
        outputs.append(tuple(tokens[:end]))
    return outputs


def _rss_kib(field: str) -> int:
    for line in open("/proc/self/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def peak_memory_per_request(backend, batches, seed: int = 0) -> dict[int, float]:
    """MiB of resident memory above the loaded model, per request, for each batch size of K=5 requests."""
    import numpy as np

    from .types import Request, SamplingParams

    rng = np.random.default_rng(seed)
    result = {}
    for batch in batches:
        requests = [
            Request(
                text="Which view shows the cup best?",
                sampling=SamplingParams(max_new_tokens=8),
                images=tuple(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(5)),
            )
            for _ in range(batch)
        ]
        backend.generate(requests[:1])  # allocator warm-up
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")  # reset VmHWM to the current resident set
        before = _rss_kib("VmRSS")
        backend.generate(requests)
        result[batch] = (_rss_kib("VmHWM") - before) / 1024 / batch
    return result


def run(cfg: EngineBenchConfig) -> dict:
    import torch

    from .backends import BackendConfig, create_backend

    with tempfile.TemporaryDirectory() as tmp:
        model = cfg.model
        if not model:
            from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

            model = str(make_tiny_checkpoint(f"{tmp}/tiny", TinyConfig(arch="qwen3_vl", seed=cfg.seed)))
        backend = create_backend("transformers", BackendConfig(model=model, max_batch_size=cfg.batch_size))
        requests, constrained = workload(cfg)
        backend.generate(requests[:3])  # warm-up: first-call allocations and kernel selection

        backend.generate(constrained[:3])  # compile the grammar outside the timed region
        # A constrained answer ends when its JSON closes; time the free run over as many steps.
        steps = max(g.completion_tokens for g in backend.generate(constrained))
        matched = [
            dataclasses.replace(r, sampling=dataclasses.replace(r.sampling, max_new_tokens=steps))
            for r in requests
        ]
        naive_s = batched_s = constrained_s = matched_s = float("inf")
        for _ in range(cfg.repeats):  # interleaved, best of N: robust to load from other processes
            naive, elapsed = _timed(_sequential_generate, backend, requests)
            naive_s = min(naive_s, elapsed)
            batched, elapsed = _timed(backend.generate, requests)
            batched_s = min(batched_s, elapsed)
            constrained_out, elapsed = _timed(backend.generate, constrained)
            constrained_s = min(constrained_s, elapsed)
            _, elapsed = _timed(backend.generate, matched)
            matched_s = min(matched_s, elapsed)

        memory = peak_memory_per_request(backend, cfg.memory_batches, cfg.seed) if cfg.memory_batches else {}
    same = [g.token_ids == n for g, n in zip(batched, naive)]
    result = {
        "config": asdict(cfg),
        "torch_threads": torch.get_num_threads(),
        "sequential_requests_per_s": cfg.requests / naive_s,
        "batched_requests_per_s": cfg.requests / batched_s,
        "speedup": naive_s / batched_s,
        "outputs_identical": all(same),
        "identical_count": sum(same),
        "constrained_requests_per_s": cfg.requests / constrained_s,
        "constraint_overhead": constrained_s / matched_s - 1.0,
        "constrained_steps": steps,
        "constrained_outputs_valid_json": sum(_is_json(g.text) for g in constrained_out),
        "vocab_size": int(backend.model.get_output_embeddings().weight.shape[0]),
        "peak_mib_per_k5_request": {str(b): round(v, 1) for b, v in memory.items()},
    }
    print(
        f"sequential {result['sequential_requests_per_s']:.2f} req/s | batched {result['batched_requests_per_s']:.2f} req/s"
        f" | speedup {result['speedup']:.2f}x | identical outputs {result['identical_count']}/{cfg.requests}"
        f" | constrained {result['constrained_requests_per_s']:.2f} req/s "
        f"(overhead {100 * result['constraint_overhead']:+.1f} % vs free decoding of {steps} tokens, "
        f"valid JSON {result['constrained_outputs_valid_json']}/{cfg.requests})"
    )
    if memory:
        print(
            "peak memory per K=5 request (MiB above the loaded model), by batch: "
            + ", ".join(f"{b}: {v:.0f}" for b, v in memory.items())
        )
    if cfg.out:
        with open(cfg.out, "w") as handle:
            json.dump(result, handle, indent=2)
    return result


def _batch_sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        sizes = ()
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers separated by commas, got {text!r}")
    return sizes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = EngineBenchConfig()
    parser.add_argument("--model", default=defaults.model, help="checkpoint (default: a fresh tiny Qwen3-VL)")
    parser.add_argument("--requests", type=int, default=defaults.requests)
    parser.add_argument("--max-new-tokens", type=int, default=defaults.max_new_tokens)
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--image-width", type=int, default=defaults.image_width)
    parser.add_argument("--image-height", type=int, default=defaults.image_height)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--repeats", type=int, default=defaults.repeats, help="best of N timings")
    parser.add_argument(
        "--memory-batches",
        type=_batch_sizes,
        default=(),
        help="batch sizes for the peak-memory figure, e.g. 1,4,8",
    )
    parser.add_argument("--out", help="write the figures as JSON here")


def config_from_args(args: argparse.Namespace) -> EngineBenchConfig:
    return EngineBenchConfig(
        model=args.model,
        requests=args.requests,
        max_new_tokens=args.max_new_tokens,
        batch_size=args.batch_size,
        image_width=args.image_width,
        image_height=args.image_height,
        seed=args.seed,
        repeats=args.repeats,
        memory_batches=args.memory_batches,
        out=args.out,
    )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(config_from_args(parser.parse_args(argv)))


if __name__ == "__main__":
    main()
