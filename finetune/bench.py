"""``python -m unilm_nav.finetune.bench``: our tuning loop against a plain HF ``Trainer`` baseline.

Same tiny checkpoint, same synthetic records (all three stages; view selection with 3 images), same
LoRA (or full) setup, batch size, steps, learning rate and schedule. The baseline is what a first
implementation usually looks like: a ``Dataset`` that decodes the record each time it is read, a
collator that calls the processor on the batch (which resizes the images itself) and masks labels
up to the last ``<|im_start|>assistant``, random batches, ``Trainer.train``. Ours is ``train.run``:
images resized once by the engine's path, samples encoded once and cached (``DataConfig.cache``),
length-grouped batches. Each side runs in its own subprocess so peak RSS (``ru_maxrss``) is its own,
with ``--threads`` torch threads; sides alternate over ``--repeats`` and the medians are reported,
with the ratios. Throughput is given per wall second and per CPU second of the training phase (the
second is steadier on a shared machine).

``--memory`` runs the other comparison, peak memory per batch size with the LM head on the supervised
positions against all of them, on a realistic 151k-vocabulary checkpoint (``finetune.memory_bench``).
"""

from __future__ import annotations

import argparse
import io
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

SIDES = ("ours", "ours-nocache", "trainer")


@dataclass(frozen=True)
class BenchConfig:
    """Workload of one comparison; ``model`` empty means a fresh tiny Qwen3-VL checkpoint."""

    model: str = ""
    records: int = 24
    steps: int = 30
    batch_size: int = 4
    image_size: tuple[int, int] = (320, 240)
    method: str = "lora"
    repeats: int = 3
    threads: int = 1
    sides: tuple[str, ...] = SIDES
    work_dir: str = ""


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


def _run_ours(cfg: BenchConfig, data: str, out: str, cache: bool) -> dict:
    from .presets import resolve_config
    from .train import run

    preset = "lora-tiny" if cfg.method == "lora" else "full-tiny"
    tune = resolve_config(
        preset,
        {
            "model": cfg.model,
            "data_dir": data,
            "out": out,
            "loop.max_steps": cfg.steps,
            "loop.batch_size": cfg.batch_size,
            "loop.log_every": 1,
            "loop.eval_records": 0,
            "loop.progress": False,
            "data.cache": cache,
        },
    )
    run(tune)
    logged = [json.loads(x) for x in (Path(out) / "metrics.jsonl").read_text().splitlines() if '"loss"' in x]
    last = logged[-1]
    return {
        "samples_per_s": last["samples_per_s"],
        "samples_per_cpu_s": cfg.steps * cfg.batch_size / last["cpu_s"],
        "mean_loss": statistics.mean(e["loss"] for e in logged),
        "pad_fraction": last["pad_fraction"],
    }


class _NaiveRecords:
    """Decode every record on every read, as a first ``Dataset`` usually does."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self):
        return len(self.dataset)

    def __getitem__(self, index):
        from PIL import Image

        row = self.dataset[int(index)]
        images = [Image.open(io.BytesIO(i["bytes"])).convert("RGB") for i in row["images"]]
        return {"images": images, "prompt": row["prompt"], "answer": row["answer"]}


def _naive_collator(processor):

    tokenizer = processor.tokenizer
    start = tokenizer("<|im_start|>assistant\n", add_special_tokens=False)["input_ids"]

    def collate(rows):
        """Process one batch; counts padding in ``collate.tokens`` as (real, padded)."""
        texts, images = [], []
        for row in rows:
            content = [{"type": "image"} for _ in row["images"]] + [{"type": "text", "text": row["prompt"]}]
            prompt = processor.apply_chat_template(
                [{"role": "user", "content": content}], tokenize=False, add_generation_prompt=True
            )
            texts.append(prompt + row["answer"] + "<|im_end|>")
            images += row["images"]
        batch = processor(text=texts, images=images, padding=True, return_tensors="pt")
        labels = batch["input_ids"].clone()
        labels[batch["attention_mask"] == 0] = -100
        for i, ids in enumerate(batch["input_ids"].tolist()):
            at = max(k for k in range(len(ids) - len(start) + 1) if ids[k : k + len(start)] == start)
            labels[i, : at + len(start)] = -100
        batch["labels"] = labels
        real, padded = collate.tokens
        collate.tokens = (real + int(batch["attention_mask"].sum()), padded + batch["attention_mask"].numel())
        return dict(batch)

    collate.tokens = (0, 0)
    return collate


def _run_trainer(cfg: BenchConfig, data: str, out: str) -> dict:
    import datasets
    import torch
    from transformers import Trainer, TrainingArguments
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    from .config import AdapterConfig
    from .data import load_split
    from .engine_view import load_processor
    from .model import load_base_model, prepare_for_tuning
    from .presets import get_preset

    preset = get_preset("lora-tiny" if cfg.method == "lora" else "full-tiny")
    checkpoint = resolve_checkpoint(cfg.model)
    processor = load_processor(checkpoint)
    processor.tokenizer.padding_side = "right"
    model = prepare_for_tuning(load_base_model(checkpoint), AdapterConfig(**asdict(preset.adapter)))
    train = load_split(data, "train").cast_column("images", datasets.Sequence(datasets.Image(decode=False)))
    args = TrainingArguments(
        output_dir=out,
        per_device_train_batch_size=cfg.batch_size,
        max_steps=cfg.steps,
        learning_rate=preset.optim.lr,
        lr_scheduler_type=preset.optim.schedule,
        warmup_steps=preset.optim.warmup_steps or 0,
        logging_steps=cfg.steps,
        save_strategy="no",
        report_to=[],
        remove_unused_columns=False,
        dataloader_num_workers=0,
        use_cpu=not torch.cuda.is_available(),
        seed=0,
        disable_tqdm=True,
        max_grad_norm=preset.optim.max_grad_norm,
    )
    collator = _naive_collator(processor)
    trainer = Trainer(model=model, args=args, train_dataset=_NaiveRecords(train), data_collator=collator)
    cpu_started = time.process_time()
    metrics = trainer.train().metrics
    cpu_s = time.process_time() - cpu_started
    real, padded = collator.tokens
    return {
        "samples_per_s": metrics["train_samples_per_second"],
        "samples_per_cpu_s": cfg.steps * cfg.batch_size / cpu_s,
        "mean_loss": metrics["train_loss"],
        "pad_fraction": 1.0 - real / max(1, padded),
    }


def child(side: str, cfg: BenchConfig, data: str, out: str) -> dict:
    """One side in this process: its throughput, mean train loss and peak RSS."""
    import torch

    torch.set_num_threads(cfg.threads)
    started = time.perf_counter()
    if side == "trainer":
        result = _run_trainer(cfg, data, out)
    else:
        result = _run_ours(cfg, data, out, cache=side == "ours")
    return {"side": side, **result, "peak_rss_mb": _peak_rss_mb(), "wall_s": time.perf_counter() - started}


def _prepare(cfg: BenchConfig, work: Path) -> tuple[BenchConfig, str]:
    import dataclasses

    from .synthetic import SyntheticConfig, write_synthetic_records

    if not cfg.model:
        from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

        cfg = dataclasses.replace(
            cfg, model=str(make_tiny_checkpoint(work / "tiny", TinyConfig(arch="qwen3_vl")))
        )
    data = write_synthetic_records(
        work / "records",
        SyntheticConfig(
            train=cfg.records,
            val=2,
            stages=("affordance", "view_selection", "base_pose"),
            image_size=cfg.image_size,
        ),
    )
    return cfg, str(data)


def run(cfg: BenchConfig) -> dict:
    """Alternate the sides ``repeats`` times in subprocesses; medians and the ours/trainer ratio."""
    work = Path(cfg.work_dir or tempfile.mkdtemp(prefix="unilm-nav-tune-bench-"))
    cfg, data = _prepare(cfg, work)
    results: dict[str, list[dict]] = {side: [] for side in cfg.sides}
    for repeat in range(cfg.repeats):
        for side in cfg.sides:
            out = work / f"{side}-{repeat}"
            command = [
                sys.executable,
                "-m",
                "unilm_nav.finetune.bench",
                "--child",
                side,
                "--data",
                data,
                "--out",
                str(out),
                "--config",
                json.dumps(asdict(cfg)),
            ]
            done = subprocess.run(command, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                raise RuntimeError(f"bench side {side} failed:\n{done.stderr[-3000:]}")
            line = next(x for x in reversed(done.stdout.splitlines()) if x.startswith("BENCH "))
            results[side].append(json.loads(line[len("BENCH ") :]))
            print(
                f"  {side:13s} run {repeat}: {results[side][-1]['samples_per_s']:.2f} samples/s, "
                f"{results[side][-1]['samples_per_cpu_s']:.2f} samples/CPU-s, "
                f"peak RSS {results[side][-1]['peak_rss_mb']:.0f} MB"
            )
    summary = {
        side: {
            "samples_per_s": statistics.median(r["samples_per_s"] for r in rs),
            "samples_per_cpu_s": statistics.median(r["samples_per_cpu_s"] for r in rs),
            "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in rs),
            "mean_loss": statistics.median(r["mean_loss"] for r in rs),
            "pad_fraction": statistics.median(r["pad_fraction"] for r in rs),
        }
        for side, rs in results.items()
    }
    if "trainer" in summary:
        base = summary["trainer"]
        for row in summary.values():
            row["speedup_vs_trainer"] = row["samples_per_s"] / base["samples_per_s"]
            row["cpu_speedup_vs_trainer"] = row["samples_per_cpu_s"] / base["samples_per_cpu_s"]
            row["memory_vs_trainer"] = row["peak_rss_mb"] / base["peak_rss_mb"]
    return {"config": asdict(cfg), "summary": summary, "runs": results}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--memory" in argv:  # the memory comparison at the real vocabulary: finetune.memory_bench
        from .memory_bench import main as memory_main

        return memory_main([a for a in argv if a != "--memory"])
    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.finetune.bench", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--model", default="", help="checkpoint directory (default: a fresh tiny Qwen3-VL)")
    parser.add_argument("--records", type=int, default=BenchConfig.records)
    parser.add_argument("--steps", type=int, default=BenchConfig.steps)
    parser.add_argument("--batch-size", type=int, default=BenchConfig.batch_size)
    parser.add_argument("--image-size", type=int, nargs=2, default=BenchConfig.image_size, metavar=("W", "H"))
    parser.add_argument("--method", choices=["lora", "full"], default="lora")
    parser.add_argument("--repeats", type=int, default=BenchConfig.repeats)
    parser.add_argument("--threads", type=int, default=BenchConfig.threads, help="torch threads per side")
    parser.add_argument("--sides", nargs="+", choices=SIDES, default=list(SIDES))
    parser.add_argument("--work-dir", default="")
    parser.add_argument("--json", help="also write the result here")
    parser.add_argument("--child", choices=SIDES, help=argparse.SUPPRESS)
    parser.add_argument("--data", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--config", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        values = json.loads(args.config)
        values.update(image_size=tuple(values["image_size"]), sides=tuple(values["sides"]))
        print("BENCH " + json.dumps(child(args.child, BenchConfig(**values), args.data, args.out)))
        return 0
    cfg = BenchConfig(
        model=args.model,
        records=args.records,
        steps=args.steps,
        batch_size=args.batch_size,
        image_size=tuple(args.image_size),
        method=args.method,
        repeats=args.repeats,
        threads=args.threads,
        sides=tuple(args.sides),
        work_dir=args.work_dir,
    )
    result = run(cfg)
    for side, row in result["summary"].items():
        ratio = (
            (
                f", vs Trainer: {row['speedup_vs_trainer']:.2f}x samples/s, {row['cpu_speedup_vs_trainer']:.2f}x "
                f"samples/CPU-s, {row['memory_vs_trainer']:.2f}x peak RSS"
            )
            if "speedup_vs_trainer" in row
            else ""
        )
        print(
            f"{side:13s} {row['samples_per_s']:7.2f} samples/s {row['samples_per_cpu_s']:7.2f} samples/CPU-s  "
            f"peak RSS {row['peak_rss_mb']:6.0f} MB  "
            f"padding {100 * row['pad_fraction']:4.1f} %  mean train loss {row['mean_loss']:.3f}{ratio}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
