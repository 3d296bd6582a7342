"""The tuning loop: ``run(cfg)``, our own few dozen lines over accelerate.

accelerate owns devices, DDP/FSDP/DeepSpeed wrapping, mixed precision, gradient accumulation and
state saving; we own the data order (``BatchPlan``), the schedule length, evaluation and export.
Started plainly it runs on one device; started by ``accelerate launch`` it runs on all of them with
no change. Output folder (``OUT``):

- ``config.json`` (resolved ``TuneConfig``), ``data_manifest.json``, ``metrics.jsonl``, ``loss_curve.png``
  (raw and smoothed train loss, val loss), ``summary.json`` (``run_summary``), ``tensorboard/`` with
  ``--report-to tensorboard`` (``trackers``)
- ``checkpoints/step-N/`` + ``checkpoints/latest`` (see ``checkpointing``, ``resume_state``); ``--resume``
  continues there, loading safetensors and JSON only
- ``adapter/`` (LoRA) or ``model/`` (full tuning), each with ``tune_config.json`` (see ``export``)
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from unilm_nav.errors import UserError

from .aux_loss import pop_targets
from .checkpointing import (
    TrainingProgress,
    check_resumable,
    latest_checkpoint,
    resume_checkpoint,
    save_checkpoint,
)
from .config import TuneConfig, config_differences
from .supervised_loss import language_model_loss


class TuneError(UserError, RuntimeError):
    """A run cannot start or continue (missing inputs, a resume that does not match)."""


@dataclass(frozen=True)
class TuneResult:
    """Where a run left its outputs and how it ended."""

    out: str
    step: int
    total_steps: int
    finished: bool
    export_dir: str | None
    last_loss: float | None
    evals: list = field(default_factory=list)
    memory: object | None = None  # the run's ``memory_plan.MemoryPlan``
    summary: object | None = None  # the run's ``run_summary.RunSummary`` (``summary.json``)


def _check_inputs(cfg: TuneConfig) -> Path:
    for name in ("model", "data_dir", "out"):
        if not getattr(cfg, name):
            raise TuneError(f"TuneConfig.{name} is empty; pass --{name.replace('_dir', '')}")
    out = Path(cfg.out)
    saved = out / "config.json"
    if cfg.resume:
        if not saved.exists() or latest_checkpoint(out) is None:
            raise TuneError(f"--resume: {out} holds no checkpoint to continue from")
        differences = config_differences(TuneConfig.from_dict(json.loads(saved.read_text())), cfg)
        if differences:
            raise TuneError(f"--resume: the config differs from {saved} in: " + "; ".join(differences))
    elif latest_checkpoint(out) is not None:
        raise TuneError(f"{out} already holds checkpoints; pass --resume to continue or choose another --out")
    return out


def _base_dtype(cfg: TuneConfig) -> str:
    """Frozen base weights may live in bf16 under LoRA; tuned weights stay fp32 (autocast does bf16)."""
    return "bfloat16" if cfg.loop.precision == "bf16" and cfg.adapter.method == "lora" else "float32"


def _evaluate(cfg, accelerator, model, data, checkpoint, processor) -> dict:
    from accelerate.utils import DistributedType, gather_object

    from .engine_view import EngineView
    from .evaluate import answer_accuracy, eval_loss, merge_counts

    rank, world = accelerator.process_index, accelerator.num_processes
    val_batches = data.val_batches(cfg.loop.batch_size, rank, world, cfg.loop.eval_loss_records)
    logits = cfg.loop.loss_logits
    metrics = {
        "eval_loss": eval_loss(model, val_batches, accelerator, logits=logits),
        "eval_loss_shuffled_images": eval_loss(model, val_batches, accelerator, True, logits),
    }
    sharded = accelerator.distributed_type in (DistributedType.FSDP, DistributedType.DEEPSPEED)
    if data.val is not None and cfg.loop.eval_records > 0 and not sharded:
        rows = [data.val[i] for i in range(rank, min(len(data.val), cfg.loop.eval_records), world)]
        view = EngineView(
            checkpoint, processor, model=accelerator.unwrap_model(model), device=str(accelerator.device)
        )
        counts = answer_accuracy(
            view, rows, cfg.loop.eval_max_new_tokens, cfg.loop.point_tolerance_px, cfg.loop.pose_tolerance_m
        )
        stages = merge_counts(gather_object([counts]))
        metrics["answers"] = stages
        total = sum(s["n"] for s in stages.values())
        metrics["answer_accuracy"] = sum(s["hits"] for s in stages.values()) / total if total else None
        if "affordance" in stages:
            metrics["point_accuracy"] = stages["affordance"]["accuracy"]
    return metrics


def _check_layers_and_losses(cfg: TuneConfig, model) -> None:
    """Refuse ``adapter.language_layers`` that the model lacks, and an auxiliary loss that cannot
    train this run (each loss's ``check``: one that no trained parameter could lower, say)."""
    from .model import trained_language_layers

    try:
        trained_language_layers(model, cfg.adapter)
        for aux in cfg.aux_losses:
            aux.check(model, cfg)
    except ValueError as error:
        raise TuneError(str(error)) from None


def _prepare(accelerator, model, cfg: TuneConfig):
    """Wrap model and AdamW for the launcher's strategy.

    FSDP shards the model first and the optimizer must see the sharded parameters, so the model is
    prepared before the optimizer exists; DeepSpeed insists on both in one call and, since we hand it
    no dataloader, on being told the micro-batch size.
    """
    import torch

    def adamw(parameters):
        trainable = [p for p in parameters if p.requires_grad]
        return torch.optim.AdamW(
            trainable, lr=cfg.optim.lr, betas=cfg.optim.betas, weight_decay=cfg.optim.weight_decay
        )

    plugin = accelerator.state.deepspeed_plugin
    if plugin is not None:
        plugin.deepspeed_config["train_micro_batch_size_per_gpu"] = cfg.loop.batch_size
        plugin.deepspeed_config["gradient_accumulation_steps"] = cfg.loop.grad_accum
        return accelerator.prepare(model, adamw(model.parameters()))
    model = accelerator.prepare(model)
    return model, accelerator.prepare(adamw(model.parameters()))


def _aux_log(logged: dict[str, list[float]]) -> dict:
    """Each auxiliary loss's and metric's mean since the last log line (``<name>_loss``, ...)."""
    return {key: sum(values) / len(values) for key, values in logged.items() if values}


def _needs_attentions(cfg: TuneConfig) -> bool:
    return any(aux.needs_attentions for aux in cfg.aux_losses)


def _local_processes() -> int:
    """This run's processes on this node (``LOCAL_WORLD_SIZE``, set by torchrun and accelerate launch),
    which share its CPUs for data workers."""
    import os

    try:
        return max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    except ValueError:
        return 1


def _on_cpu(device: str) -> bool:
    """Whether to tell accelerate ``cpu=True``: asked for, or "auto" without CUDA. accelerate only sets
    up multi-process CPU training (gloo, under ``accelerate launch`` / ``torchrun``) with ``cpu=True``;
    without it each process silently trains alone."""
    import torch

    return device == "cpu" or (device == "auto" and not torch.cuda.is_available())


def _check_strategy(accelerator) -> None:
    """Refuse to train when the launcher asked for FSDP or DeepSpeed and accelerate quietly chose
    something else. accelerate (1.16) applies FSDP only to GPU-like devices: with ``use_cpu`` (or on a
    machine without GPUs) an FSDP config silently becomes plain multi-process DDP (``MULTI_CPU``),
    which replicates the whole model in every process: the memory plan the config was for is gone."""
    import os

    from accelerate.utils import DistributedType

    asked = [
        name
        for name, variable in (("FSDP", "ACCELERATE_USE_FSDP"), ("DEEPSPEED", "ACCELERATE_USE_DEEPSPEED"))
        if os.environ.get(variable, "false").lower() == "true"
    ]
    if asked and accelerator.distributed_type.value not in asked:
        raise RuntimeError(
            f"the accelerate config asks for {asked[0]}, but accelerate set up {accelerator.distributed_type.value} "
            f"on {accelerator.device}; accelerate runs FSDP / DeepSpeed only on GPUs (and other accelerators), "
            "not on CPU processes. Launch on GPUs, or drop the strategy to train with DDP "
            f"({DistributedType.MULTI_CPU.value} on CPU)"
        )


def _writes_checkpoints(cfg: TuneConfig, accelerator) -> bool:
    """Whether the launcher's strategy writes our resume state (``finetune.resume_state``): replicated
    runs (one process, DDP) and FSDP2 do (gathered and scattered with torch's distributed state-dict
    API). FSDP1, DeepSpeed and Megatron-LM write none, so a resume or a planned stop is refused before
    anything loads: FSDP1's flat shards are not reached by the API's broadcast from rank 0, and the
    API does not know DeepSpeed's engine, which keeps the ZeRO partitions of the optimizer (and of the
    weights under ZeRO-3) in its own flat buffers that only its own, pickled, checkpoints write."""
    from accelerate.utils import DistributedType

    kind = accelerator.distributed_type
    sharded = kind in (DistributedType.FSDP, DistributedType.DEEPSPEED, DistributedType.MEGATRON_LM)
    if not sharded or (kind == DistributedType.FSDP and accelerator.is_fsdp2):
        return True
    if cfg.resume or cfg.loop.stop_after_steps:
        flag = "--resume" if cfg.resume else "--stop-after-steps"
        fix = (
            "set fsdp_version: 2 in the accelerate config"
            if kind == DistributedType.FSDP
            else "train with FSDP (fsdp_version: 2) or DDP"
        )
        strategy = "FSDP1" if kind == DistributedType.FSDP else kind.value
        raise TuneError(
            f"{flag} under {strategy}: this strategy writes no resumable checkpoint (only DDP and "
            f"FSDP2 do; its own formats are pickles, which resume never loads); {fix} to stop and "
            "resume, or run to the end"
        )
    return False


def run(cfg: TuneConfig, dry_run: bool = False) -> TuneResult:
    """Tune ``cfg.model`` on ``cfg.data_dir`` into ``cfg.out``; resumes from the latest checkpoint.

    Prints the memory plan first (``finetune.memory_plan``) and raises ``MemoryBudgetError`` before
    loading the model when the estimate exceeds the memory available; ``dry_run`` stops after the plan
    (nothing written, no model loaded)."""
    try:
        return _run(cfg, dry_run)
    finally:
        _forget_accelerator_settings()


def _forget_accelerator_settings() -> None:
    """accelerate keeps mixed precision and accumulation in process-wide singletons, so a second run in
    the same process (tests, notebooks) with another precision would be refused; clear them. The
    process group (``PartialState``) is kept."""
    from accelerate.state import AcceleratorState, GradientState

    AcceleratorState._reset_state(reset_partial_state=False)
    GradientState._reset_state()


def _run(cfg: TuneConfig, dry_run: bool = False) -> TuneResult:
    import torch
    from accelerate import Accelerator
    from accelerate.utils import DistributedDataParallelKwargs, set_seed
    from tqdm.auto import tqdm
    from transformers import get_scheduler
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    from .data_workers import data_workers
    from .engine_view import EngineView, load_processor
    from .memory_plan import plan_memory
    from .model import check_language_model_targets, load_base_model, prepare_for_tuning, trainable_summary
    from .plots import write_loss_curve
    from .run_data import build_run_data
    from .run_export import export_run
    from .run_summary import summarise, summary_line, write_summary
    from .trackers import check_tracker, open_tracker

    run_started = time.perf_counter()
    out = _check_inputs(cfg)
    loop = cfg.loop
    check_tracker(loop.report_to)  # a missing package is refused before anything loads
    # A vision LoRA / merger gets no gradient from a text-only batch; DDP must then look for unused ones.
    unused = DistributedDataParallelKwargs(
        find_unused_parameters=cfg.adapter.tune_vision or cfg.adapter.tune_merger
    )
    accelerator = Accelerator(
        mixed_precision="bf16" if loop.precision == "bf16" else "no",
        gradient_accumulation_steps=loop.grad_accum,
        cpu=_on_cpu(loop.device),
        kwargs_handlers=[unused],
    )
    _check_strategy(accelerator)
    checkpoints = _writes_checkpoints(cfg, accelerator)
    # before loading anything; under FSDP2 only the main process reads (and hashes) the tensors
    resume_from = check_resumable(accelerator, out, sharded=accelerator.is_fsdp2) if cfg.resume else None
    set_seed(loop.seed)
    checkpoint = resolve_checkpoint(cfg.model)
    processor = load_processor(checkpoint)
    view = EngineView(checkpoint, processor)
    data = build_run_data(
        cfg.data_dir,
        cfg.data,
        loop,
        view,
        accelerator.process_index,
        accelerator.num_processes,
        aux_losses=cfg.aux_losses,
    )
    steps_per_epoch = data.plan.batches_per_epoch() / accelerator.num_processes / loop.grad_accum
    total_steps = loop.max_steps or max(1, math.ceil(loop.epochs * steps_per_epoch))
    # Before the model exists: a run that cannot fit is refused here (MemoryBudgetError), not killed later.
    sharing = accelerator.num_processes if accelerator.device.type == "cpu" else 1
    try:
        memory = plan_memory(cfg, checkpoint, data, view, accelerator.device, sharing)
    except (
        ValueError
    ) as error:  # an adapter setting the architecture refuses (a missing layer, a void freeze)
        raise TuneError(str(error)) from None
    workers = data_workers(cfg.data.num_workers, cfg.data.cache, local_processes=_local_processes())
    if accelerator.is_main_process:
        for line in memory.lines():
            print(f"unilm-nav tune: {line}")
        print(f"unilm-nav tune: val: {data.val_source}; {workers.reason}")
    if dry_run:
        return TuneResult(
            out=str(out),
            step=0,
            total_steps=total_steps,
            finished=False,
            export_dir=None,
            last_loss=None,
            memory=memory,
        )
    # A loss on attention weights needs eager attention: the only implementation that returns them.
    attention = "eager" if _needs_attentions(cfg) else "sdpa"
    base = load_base_model(checkpoint, _base_dtype(cfg), attention, allow_partial=cfg.allow_partial)
    _check_layers_and_losses(cfg, base)
    try:
        model = prepare_for_tuning(base, cfg.adapter, loop.gradient_checkpointing)
    except ValueError as error:  # a freeze pattern that matches nothing
        raise TuneError(str(error)) from None
    if cfg.adapter.method == "lora":
        check_language_model_targets(model)
    summary = trainable_summary(model)
    model, optimizer = _prepare(accelerator, model, cfg)
    scheduler = get_scheduler(
        cfg.optim.schedule,
        getattr(optimizer, "optimizer", optimizer),
        num_warmup_steps=cfg.optim.warmup(total_steps),
        num_training_steps=total_steps,
    )
    progress = TrainingProgress()
    if cfg.resume:  # safetensors and JSON only: nothing in the folder can run code (finetune.resume_state)
        resume_checkpoint(accelerator, resume_from, model, optimizer, scheduler, progress)
    if accelerator.is_main_process:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(cfg.to_json() + "\n")
        (out / "data_manifest.json").write_text(json.dumps(data.manifest, indent=2) + "\n")
        print(
            f"unilm-nav tune: {checkpoint.path.name} ({checkpoint.arch}), {cfg.adapter.method}, {summary.describe()}; "
            f"{len(data.train)} train records, {total_steps} steps, on {accelerator.device} x{accelerator.num_processes}"
            + (
                ""
                if accelerator.distributed_type.value == "NO"
                else f" ({accelerator.distributed_type.value})"
            )
        )
    metrics_file = out / "metrics.jsonl"
    tracker = open_tracker(loop.report_to, out, cfg.to_dict()) if accelerator.is_main_process else None

    def log(entry: dict) -> None:
        if accelerator.is_main_process:
            with metrics_file.open("a") as handle:
                handle.write(json.dumps(entry) + "\n")
            if tracker is not None:
                tracker.log(entry)

    stop_at = min(total_steps, loop.stop_after_steps or total_steps)
    bar = tqdm(
        total=total_steps,
        initial=progress.step,
        disable=not (loop.progress and accelerator.is_main_process),
        desc="tune",
        unit="step",
    )
    model.train()
    first_samples = progress.samples_seen  # throughput counts this session only (a resume starts anew)
    micro_losses, started, cpu_started, last_loss = [], time.perf_counter(), time.process_time(), None
    aux_logged: dict[str, list[float]] = {}
    real_tokens = padded_tokens = 0  # this session's padding overhead (length grouping keeps it low)
    batches = data.batches(progress.epoch, progress.batches_done, workers.workers)
    with torch.enable_grad():  # the engine's backend switches autograd off globally when it loads
        while progress.step < stop_at:
            epoch, index, indices, batch = next(batches)
            real_tokens += int(batch["attention_mask"].sum())
            padded_tokens += batch["attention_mask"].numel()
            batch = {k: v.to(accelerator.device) for k, v in batch.items()}
            targets = pop_targets(batch)
            with accelerator.accumulate(model):
                output, loss = language_model_loss(
                    model, batch, loop.loss_logits, output_attentions=_needs_attentions(cfg)
                )
                objective = loss
                for aux in cfg.aux_losses:
                    extra, extra_metrics = aux.loss(output, targets.get(aux.name, {}))
                    objective = objective + aux.weight * extra
                    aux_logged.setdefault(f"{aux.name}_loss", []).append(float(extra.detach()))
                    for key, value in (extra_metrics or {}).items():
                        if value is not None:
                            aux_logged.setdefault(f"{aux.name}_{key}", []).append(float(value))
                accelerator.backward(objective)
                if accelerator.sync_gradients and cfg.optim.max_grad_norm:
                    accelerator.clip_grad_norm_(model.parameters(), cfg.optim.max_grad_norm)
                optimizer.step()
                if accelerator.sync_gradients:
                    scheduler.step()
                optimizer.zero_grad(set_to_none=True)
            micro_losses.append(loss.detach().float())
            progress.epoch, progress.batches_done = epoch, index - data.plan.rank + data.plan.world_size
            progress.samples_seen += len(indices) * accelerator.num_processes
            if not accelerator.sync_gradients:
                continue
            progress.step += 1
            last_loss = float(accelerator.reduce(torch.stack(micro_losses).mean(), "mean"))
            micro_losses = []
            lr = scheduler.get_last_lr()[0]
            progress.losses.append((progress.step, last_loss, lr))
            bar.update(1)
            bar.set_postfix(loss=f"{last_loss:.4f}", lr=f"{lr:.2e}")
            if progress.step % max(1, loop.log_every) == 0:
                elapsed = time.perf_counter() - started
                log(
                    {
                        "step": progress.step,
                        "loss": last_loss,
                        "lr": lr,
                        "epoch": epoch,
                        "samples_per_s": (progress.samples_seen - first_samples) / max(1e-9, elapsed),
                        "elapsed_s": elapsed,
                        "cpu_s": time.process_time() - cpu_started,
                        "pad_fraction": 1.0 - real_tokens / max(1, padded_tokens),
                        **_aux_log(aux_logged),
                    }
                )
                aux_logged = {}
            done = progress.step >= stop_at
            due = (loop.eval_every and progress.step % loop.eval_every == 0) or progress.step >= total_steps
            if due and data.val is not None:  # no val only with --val-split none, said at the start
                metrics = _evaluate(cfg, accelerator, model, data, checkpoint, processor)
                progress.evals.append((progress.step, metrics))
                log({"step": progress.step, **metrics})
                bar.write(
                    f"step {progress.step}: "
                    + ", ".join(f"{k}={v:.4f}" for k, v in metrics.items() if isinstance(v, float))
                )
            if checkpoints and (done or (loop.save_every and progress.step % loop.save_every == 0)):
                save_checkpoint(
                    accelerator, out, model, optimizer, scheduler, progress, loop.keep_checkpoints
                )
    bar.close()
    train_loop_s = time.perf_counter() - started
    finished = progress.step >= total_steps
    export_dir = (
        export_run(cfg, accelerator, model, checkpoint, processor, data, progress, total_steps)
        if finished
        else None
    )
    summary = None
    if accelerator.is_main_process:
        write_loss_curve(
            progress.losses,
            progress.evals,
            out / "loss_curve.png",
            f"{cfg.preset or 'tune'}: {cfg.model}",
            total_steps,
        )
        summary = summarise(
            cfg,
            progress,
            base_checkpoint=str(checkpoint.path),
            total_steps=total_steps,
            session_samples=progress.samples_seen - first_samples,
            train_loop_s=train_loop_s,
            wall_time_s=time.perf_counter() - run_started,
            val=data.val_source,
            export_dir=str(export_dir) if export_dir else None,
        )
        write_summary(out, summary)
        print(f"unilm-nav tune: {summary_line(summary)}")
        if tracker is not None:
            tracker.close()
    accelerator.end_training()
    return TuneResult(
        out=str(out),
        step=progress.step,
        total_steps=total_steps,
        finished=finished,
        export_dir=str(export_dir) if export_dir else None,
        last_loss=last_loss,
        evals=progress.evals,
        memory=memory,
        summary=summary,
    )
