"""``python -m unilm_nav.finetune.bench --memory``: peak memory and throughput per batch size, with the
LM head on the supervised positions only (``loop.loss_logits=supervised``) against every position
(``all``, transformers' ``labels=`` loss), in the same invocation.

Each configuration (model x loss path x batch size) is one ``train.run`` of ``--steps`` steps of a
preset in its own subprocess, so its peak RSS (``ru_maxrss``) is its own; throughput is the run's
own samples per wall and per CPU second. A configuration whose memory estimate exceeds the budget
(``--memory-budget-gb``, default what the machine has free) is refused by the run itself, before it
loads the model, and reported with its estimate: on a shared machine the benchmark must not be the
job the kernel kills. ``--like qwen3-vl-4b`` builds the realistic checkpoint from the repository's
``tests/data/real_checkpoint_files`` (the real tokenizer and config, weights shrunk:
``checkpoints.tiny_like``); ``--like tiny`` the 2,048-token ``checkpoints.tiny`` one.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

REAL_FILES = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_checkpoint_files"
LIKES = {"qwen3-vl-4b": ("qwen3_tokenizer", "qwen3_vl_4b_instruct"), "tiny": ()}


@dataclass(frozen=True)
class MemoryBenchConfig:
    """``models``: checkpoint directories; ``data``: a record dataset (``unilm-nav gen`` output)."""

    models: tuple[str, ...]
    data: str
    preset: str = "lora-default"
    batch_sizes: tuple[int, ...] = (1, 2, 4, 8)
    paths: tuple[str, ...] = ("supervised", "all")
    steps: int = 3
    threads: int = 1
    memory_budget_gb: float | None = None
    work_dir: str = ""


def build_like(name: str, out: Path) -> str:
    """A checkpoint for ``--like NAME`` (``LIKES``) under ``out``."""
    if name == "tiny":
        from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

        return str(make_tiny_checkpoint(out / "tiny-2048", TinyConfig(arch="qwen3_vl")))
    from unilm_nav.checkpoints.tiny_like import make_tiny_like

    source = out / f"{name}-files"
    source.mkdir(parents=True, exist_ok=True)
    for folder in LIKES[name]:
        if not (REAL_FILES / folder).is_dir():
            raise SystemExit(f"--like {name}: {REAL_FILES / folder} is missing (a source checkout is needed)")
        for file in (REAL_FILES / folder).iterdir():
            if file.suffix in (".json", ".jinja") and "legacy" not in file.name:
                shutil.copyfile(file, source / file.name)
    return str(make_tiny_like(source, out / name))


def child(model: str, path: str, batch_size: int, cfg: MemoryBenchConfig, out: str) -> dict:
    """One configuration in this process: throughput, estimate and peak RSS (or the refusal)."""
    import torch

    from .memory_estimate import GB, MemoryBudgetError
    from .presets import resolve_config
    from .train import run

    torch.set_num_threads(cfg.threads)
    tune = resolve_config(
        cfg.preset,
        {
            "model": model,
            "data_dir": cfg.data,
            "out": out,
            "loop.max_steps": cfg.steps,
            "loop.batch_size": batch_size,
            "loop.grad_accum": 1,
            "loop.log_every": 1,
            "loop.eval_records": 0,
            "loop.eval_every": 0,
            "loop.progress": False,
            "loop.loss_logits": path,
            "loop.memory_budget_gb": cfg.memory_budget_gb,
        },
    )
    row = {"model": Path(model).name, "path": path, "batch_size": batch_size}
    try:
        result = run(tune)
    except MemoryBudgetError as error:
        return {**row, "refused": str(error), "peak_rss_mb": _peak_rss_mb()}
    logged = [json.loads(x) for x in (Path(out) / "metrics.jsonl").read_text().splitlines() if '"loss"' in x]
    last = logged[-1]
    return {
        **row,
        "samples_per_s": last["samples_per_s"],
        "samples_per_cpu_s": cfg.steps * batch_size / last["cpu_s"],
        "last_loss": last["loss"],
        "estimate_mb": result.memory.estimate.total / GB * 1000,
        "tokens": result.memory.estimate.tokens,
        "peak_rss_mb": _peak_rss_mb(),
    }


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


def run(cfg: MemoryBenchConfig) -> list[dict]:
    """Every configuration, one subprocess each, printed as it finishes."""
    work = Path(cfg.work_dir or tempfile.mkdtemp(prefix="unilm-nav-memory-bench-"))
    rows = []
    for model in cfg.models:
        for batch_size in cfg.batch_sizes:
            for path in cfg.paths:
                out = work / f"{Path(model).name}-{path}-b{batch_size}"
                shutil.rmtree(out, ignore_errors=True)
                command = [
                    sys.executable,
                    "-m",
                    "unilm_nav.finetune.memory_bench",
                    "--child",
                    model,
                    path,
                    str(batch_size),
                    str(out),
                    json.dumps(asdict(cfg)),
                ]
                done = subprocess.run(command, capture_output=True, text=True, check=False)
                lines = [x for x in done.stdout.splitlines() if x.startswith("BENCH ")]
                if done.returncode != 0 or not lines:
                    row = {
                        "model": Path(model).name,
                        "path": path,
                        "batch_size": batch_size,
                        "failed": f"exit {done.returncode}: {done.stderr.strip()[-300:]}",
                    }
                else:
                    row = json.loads(lines[-1][len("BENCH ") :])
                rows.append(row)
                print(format_row(row), flush=True)
    return rows


def format_row(row: dict) -> str:
    head = f"{row['model']:24s} {row['path']:10s} batch {row['batch_size']:2d}"
    if "failed" in row:
        return f"{head}  FAILED {row['failed']}"
    if "refused" in row:
        return f"{head}  refused before loading: {row['refused'][:160]}"
    return (
        f"{head}  peak RSS {row['peak_rss_mb']:7.0f} MB ({row['peak_rss_mb'] / row['batch_size']:6.0f} MB/sample), "
        f"estimate {row['estimate_mb']:7.0f} MB, {row['samples_per_s']:5.2f} samples/s, "
        f"{row['samples_per_cpu_s']:5.2f} samples/CPU-s, {row['tokens']} tokens, loss {row['last_loss']:.3f}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.finetune.bench --memory", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--model", action="append", default=[], help="checkpoint directory (repeatable)")
    parser.add_argument(
        "--like",
        action="append",
        default=[],
        choices=sorted(LIKES),
        help="build a checkpoint to measure (repeatable): qwen3-vl-4b (real tokenizer and config, "
        "10 M parameters) or tiny (2,048-token vocabulary)",
    )
    parser.add_argument("--data", help="record dataset directory (unilm-nav gen --out)")
    parser.add_argument("--preset", default=MemoryBenchConfig.preset)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=list(MemoryBenchConfig.batch_sizes))
    parser.add_argument(
        "--paths", nargs="+", choices=["supervised", "all"], default=list(MemoryBenchConfig.paths)
    )
    parser.add_argument("--steps", type=int, default=MemoryBenchConfig.steps)
    parser.add_argument("--threads", type=int, default=MemoryBenchConfig.threads)
    parser.add_argument("--memory-budget-gb", type=float, help="refuse configurations estimated above this")
    parser.add_argument("--work-dir", default="")
    parser.add_argument("--json", help="also write the rows here")
    parser.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        model, path, batch_size, out, config = args.child
        values = json.loads(config)
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        print("BENCH " + json.dumps(child(model, path, int(batch_size), MemoryBenchConfig(**values), out)))
        return 0
    if not args.data:
        raise SystemExit("bench --memory: --data DIR is required (a dataset from unilm-nav gen)")
    work = Path(args.work_dir or tempfile.mkdtemp(prefix="unilm-nav-memory-bench-"))
    models = list(args.model) + [build_like(name, work / "checkpoints") for name in args.like]
    if not models:
        raise SystemExit("bench --memory: give --model DIR or --like NAME")
    cfg = MemoryBenchConfig(
        models=tuple(models),
        data=args.data,
        preset=args.preset,
        batch_sizes=tuple(args.batch_sizes),
        paths=tuple(args.paths),
        steps=args.steps,
        threads=args.threads,
        memory_budget_gb=args.memory_budget_gb,
        work_dir=str(work),
    )
    rows = run(cfg)
    if args.json:
        Path(args.json).write_text(json.dumps({"config": asdict(cfg), "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
