"""Checkpoints and ``--resume`` under FSDP2, on two CPU processes (torchrun, gloo).

accelerate (1.16) applies FSDP only to GPUs (``test_fsdp.py``), so ``unilm-nav tune`` cannot run
FSDP here. This file is also the worker torchrun starts: it builds the tiny LoRA model as ``tune``
does, shards it with torch's ``fully_shard`` per decoder / vision block and at the root (what
accelerate's FSDP2 ``TRANSFORMER_BASED_WRAP`` does), and trains it on the run's own batches with
``tune``'s loop reduced to what one process per device needs (no accumulation, no evaluation), saving
and resuming through ``checkpointing``'s functions, which ``train.run`` calls. What differs from
``tune`` on GPUs is the device, who applies ``fully_shard`` and this reduced loop; the ``gpu`` test
at the end runs ``unilm-nav tune`` itself under ``accelerate launch`` with an FSDP2 config.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

OVERRIDES = {
    "loop.max_steps": 4,
    "loop.batch_size": 1,
    "adapter.dropout": 0.1,
    "loop.eval_records": 0,
    "loop.progress": False,
}
WRAPPED = ("Qwen3VLTextDecoderLayer", "Qwen3VLVisionBlock")  # docs/finetune.md's fsdp.yaml
STEP = "step-0000002"


# -- the worker (runs under torchrun) ---------------------------------------------------------------
class FsdpRun:
    """One process's share of an FSDP2 LoRA run over the tiny checkpoint."""

    def __init__(self, model: str, data: str, out: Path):
        import torch
        from accelerate import Accelerator
        from accelerate.utils import set_seed
        from transformers import get_scheduler
        from unilm_nav.checkpoints.resolve import resolve_checkpoint
        from unilm_nav.finetune.checkpointing import TrainingProgress
        from unilm_nav.finetune.engine_view import EngineView, load_processor
        from unilm_nav.finetune.model import load_base_model, prepare_for_tuning
        from unilm_nav.finetune.presets import resolve_config
        from unilm_nav.finetune.run_data import build_run_data

        torch.set_num_threads(1)
        self.accelerator = Accelerator(cpu=True)  # forms the gloo process group; the model is sharded below
        self.cfg = cfg = resolve_config(
            "lora-tiny", {"model": model, "data_dir": data, "out": str(out), **OVERRIDES}
        )
        self.out = out
        set_seed(cfg.loop.seed)
        checkpoint = resolve_checkpoint(model)
        rank, world = self.accelerator.process_index, self.accelerator.num_processes
        self.data = build_run_data(
            data,
            cfg.data,
            cfg.loop,
            EngineView(checkpoint, load_processor(checkpoint)),
            rank,
            world,
            aux_losses=cfg.aux_losses,
        )
        self.model = prepare_for_tuning(load_base_model(checkpoint, "float32", "sdpa"), cfg.adapter)
        _fully_shard(self.model, world)
        trainable = [p for p in self.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.AdamW(
            trainable, lr=cfg.optim.lr, betas=cfg.optim.betas, weight_decay=cfg.optim.weight_decay
        )
        total = cfg.loop.max_steps
        self.scheduler = get_scheduler(
            cfg.optim.schedule,
            self.optimizer,
            num_warmup_steps=cfg.optim.warmup(total),
            num_training_steps=total,
        )
        self.progress = TrainingProgress()

    def resume(self) -> None:
        from unilm_nav.finetune.checkpointing import check_resumable, resume_checkpoint

        folder = check_resumable(self.accelerator, self.out, sharded=True)
        resume_checkpoint(self.accelerator, folder, self.model, self.optimizer, self.scheduler, self.progress)

    def train(self, stop_at: int) -> None:
        """``train.run``'s step, without accumulation; a checkpoint at ``stop_at`` unless it is the end."""
        import torch
        import torch.distributed as dist
        from unilm_nav.finetune.checkpointing import save_checkpoint
        from unilm_nav.finetune.supervised_loss import language_model_loss

        self.model.train()
        batches = self.data.batches(self.progress.epoch, self.progress.batches_done)
        with torch.enable_grad():
            while self.progress.step < stop_at:
                epoch, index, indices, batch = next(batches)
                _, loss = language_model_loss(self.model, batch, self.cfg.loop.loss_logits)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.optim.max_grad_norm)
                self.optimizer.step()
                self.scheduler.step()
                self.optimizer.zero_grad(set_to_none=True)
                plan = self.data.plan
                self.progress.epoch, self.progress.batches_done = epoch, index - plan.rank + plan.world_size
                self.progress.samples_seen += len(indices) * plan.world_size
                self.progress.step += 1
                mean = loss.detach().clone()
                dist.all_reduce(mean)
                self.progress.losses.append(
                    (self.progress.step, float(mean) / plan.world_size, self.scheduler.get_last_lr()[0])
                )
        if stop_at < self.cfg.loop.max_steps:
            save_checkpoint(
                self.accelerator, self.out, self.model, self.optimizer, self.scheduler, self.progress
            )

    def state(self):
        """The whole trainable tensors and optimizer state as written to a checkpoint (main process)."""
        from unilm_nav.finetune.resume_state import gather_resume_tensors

        return gather_resume_tensors(self.model, self.optimizer, self.accelerator.is_main_process)

    def write_result(self) -> None:
        from safetensors.torch import save_file

        tensors = self.state()
        if tensors is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            save_file(tensors.model, str(self.out / "adapter.safetensors"))
            (self.out / "losses.json").write_text(json.dumps(self.progress.losses))
        self.accelerator.wait_for_everyone()


def _fully_shard(model, world: int) -> None:
    from torch.distributed.device_mesh import init_device_mesh
    from torch.distributed.fsdp import fully_shard

    mesh = init_device_mesh("cpu", (world,))
    for module in list(model.modules()):
        if type(module).__name__ in WRAPPED:
            fully_shard(module, mesh=mesh)
    fully_shard(model, mesh=mesh)


def _same_state(a, b) -> list[str]:
    """What differs between two ``ResumeTensors`` (empty when they are equal bit for bit)."""
    import torch

    wrong = [
        k
        for k in sorted(set(a.model) | set(b.model))
        if k not in a.model or k not in b.model or not torch.equal(a.model[k], b.model[k])
    ]
    sa, sb = a.optimizer["state"], b.optimizer["state"]
    for index in sorted(set(sa) | set(sb)):
        a_values, b_values = sa.get(index, {}), sb.get(index, {})
        wrong += [
            f"optimizer {index}.{n}"
            for n in sorted(set(a_values) | set(b_values))
            if n not in a_values
            or n not in b_values
            or not torch.equal(torch.as_tensor(a_values[n]), torch.as_tensor(b_values[n]))
        ]
    groups = [
        [
            {k: list(v) if isinstance(v, tuple) else v for k, v in group.items()}
            for group in state.optimizer["param_groups"]
        ]
        for state in (a, b)
    ]
    wrong += ["param_groups"] if groups[0] != groups[1] else []
    return wrong + (["param_names"] if a.param_names != b.param_names else [])


def _tampered_copy(out: Path, name: str, edit) -> Path:
    """``out`` copied to ``out-<name>``, its checkpoint edited by ``edit`` and every hash made to match
    again (a careful forger), so the refusal must come from the deeper check."""
    import hashlib

    copy = out.with_name(f"{out.name}-{name}")
    shutil.copytree(out, copy)
    folder = copy / "checkpoints" / STEP
    edit(folder)
    state = json.loads((folder / "resume_state.json").read_text())
    for file, entry in state["files"].items():
        entry["bytes"] = (folder / file).stat().st_size
        entry["sha256"] = hashlib.sha256((folder / file).read_bytes()).hexdigest()
    (folder / "resume_state.json").write_text(json.dumps(state))
    return copy


def _rename_a_weight(folder: Path) -> None:
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(folder / "model.safetensors"))
    first = sorted(tensors)[0]
    tensors[first.replace("lora_A", "lora_Z")] = tensors.pop(first)
    save_file(tensors, str(folder / "model.safetensors"))


def _rank_1_rng_step(folder: Path) -> None:
    rng = json.loads((folder / "rng-1.json").read_text())
    (folder / "rng-1.json").write_text(json.dumps({**rng, "step": 3}))


def _shrink_exp_avg(folder: Path) -> None:
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(folder / "optimizer.safetensors"))
    tensors["0.exp_avg"] = tensors["0.exp_avg"][:1].clone()
    save_file(tensors, str(folder / "optimizer.safetensors"))


TAMPERINGS = {
    "renamed-weight": _rename_a_weight,
    "rank-1-rng": _rank_1_rng_step,
    "optimizer-shape": _shrink_exp_avg,
}


def _round_trip(model: str, data: str, out: Path) -> dict:
    """Train 2 steps and save; refuse each tampered copy on both processes; resume into a fresh model
    and compare its whole state with the one saved."""
    from unilm_nav.finetune.resume_state import ResumeStateError

    first = FsdpRun(model, data, out)
    first.train(stop_at=2)
    saved = first.state()
    fresh = FsdpRun(model, data, out)
    report = {"refusals": {}}
    for name, edit in TAMPERINGS.items():
        if fresh.accelerator.is_main_process:
            _tampered_copy(out, name, edit)
        fresh.accelerator.wait_for_everyone()
        fresh.out = out.with_name(f"{out.name}-{name}")
        try:
            fresh.resume()
            report["refusals"][name] = None
        except ResumeStateError as error:
            report["refusals"][name] = str(error)
    fresh.out = out
    fresh.resume()
    loaded = fresh.state()
    report["differences"] = _same_state(saved, loaded) if saved is not None else []
    report["step"] = fresh.progress.step
    return report


def _worker(argv: list[str]) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("phase", choices=["round-trip", "straight-and-stop", "resume"])
    parser.add_argument("--model", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument(
        "--out", type=Path, required=True, help="the stopped run's; the straight run's beside it"
    )
    args = parser.parse_args(argv)
    if args.phase == "round-trip":
        report = _round_trip(args.model, args.data, args.out)
        rank = int(os.environ["RANK"])
        (args.out.parent / f"report-{rank}.json").write_text(json.dumps(report))
    elif args.phase == "straight-and-stop":
        straight = FsdpRun(args.model, args.data, args.out.with_name("straight"))
        straight.train(stop_at=straight.cfg.loop.max_steps)
        straight.write_result()
        FsdpRun(args.model, args.data, args.out).train(stop_at=2)
    else:
        resumed = FsdpRun(args.model, args.data, args.out)
        resumed.resume()
        resumed.train(stop_at=resumed.cfg.loop.max_steps)
        resumed.write_result()


# -- the tests ---------------------------------------------------------------------------------------
def _torchrun(phase: str, model: str, data: str, out: Path) -> None:
    torchrun = shutil.which("torchrun", path=os.path.dirname(sys.executable))
    if torchrun is None:
        pytest.skip("torchrun is not installed beside this interpreter")
    result = subprocess.run(
        [
            torchrun,
            "--nproc_per_node",
            "2",
            __file__,
            phase,
            "--model",
            model,
            "--data",
            data,
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert result.returncode == 0, result.stderr[-4000:]


@pytest.mark.slow
def test_fsdp_stop_and_resume_equals_training_straight_through(tiny_qwen3_vl, mixed_records, tmp_path):
    """4 steps straight against 2, a checkpoint, and 2 more in fresh processes: the same adapter and
    losses bit for bit, as the replicated runs give (dropout on: the per-rank RNG files matter)."""
    import torch
    from safetensors.torch import load_file

    _torchrun("straight-and-stop", tiny_qwen3_vl, mixed_records, tmp_path / "stopped")
    assert not (tmp_path / "stopped" / "adapter.safetensors").exists()
    assert (
        json.loads((tmp_path / "stopped" / "checkpoints" / STEP / "resume_state.json").read_text())["step"]
        == 2
    )
    _torchrun("resume", tiny_qwen3_vl, mixed_records, tmp_path / "stopped")
    straight = load_file(str(tmp_path / "straight" / "adapter.safetensors"))
    resumed = load_file(str(tmp_path / "stopped" / "adapter.safetensors"))
    assert len(straight) == 28 and straight.keys() == resumed.keys()
    assert [k for k in straight if not torch.equal(straight[k], resumed[k])] == []
    losses = json.loads((tmp_path / "straight" / "losses.json").read_text())
    assert [step for step, _, _ in losses] == [1, 2, 3, 4]
    assert json.loads((tmp_path / "stopped" / "losses.json").read_text()) == losses


@pytest.mark.slow
def test_fsdp_state_round_trips_exactly_and_a_tampered_checkpoint_is_refused_on_every_rank(
    tiny_qwen3_vl, mixed_records, tmp_path
):
    _torchrun("round-trip", tiny_qwen3_vl, mixed_records, tmp_path / "run")
    folder = tmp_path / "run" / "checkpoints" / STEP
    assert sorted(p.name for p in folder.iterdir()) == [
        "model.safetensors",
        "optimizer.safetensors",
        "resume_state.json",
        "rng-0.json",
        "rng-1.json",
    ]
    state = json.loads((folder / "resume_state.json").read_text())
    assert state["world_size"] == 2 and state["step"] == 2
    reports = [json.loads((tmp_path / f"report-{rank}.json").read_text()) for rank in (0, 1)]
    assert reports[0]["differences"] == [] and reports[0]["step"] == reports[1]["step"] == 2
    expected = {
        "renamed-weight": r"model\.safetensors lacks .*lora_A.* \(1 missing, 1 extra\)",
        "rank-1-rng": "rng-1.json is for step 3, the checkpoint for step 2",
        "optimizer-shape": r"optimizer\.safetensors: 0\.exp_avg is \(1, 64\), its parameter \(32, 64\)",
    }
    for rank, report in enumerate(reports):
        for name, message in expected.items():
            refusal = report["refusals"][name]
            assert refusal is not None, f"rank {rank} resumed from the {name} copy"
            assert refusal.startswith(f"--resume: {tmp_path / f'run-{name}' / 'checkpoints' / STEP}: ")
            assert re.search(message, refusal), (rank, name, refusal)


FSDP2_GPU_CONFIG = """\
compute_environment: LOCAL_MACHINE
distributed_type: FSDP
num_machines: 1
num_processes: 2
mixed_precision: 'no'
fsdp_config:
  fsdp_version: 2
  fsdp_auto_wrap_policy: TRANSFORMER_BASED_WRAP
  fsdp_transformer_layer_cls_to_wrap: Qwen3VLTextDecoderLayer,Qwen3VLVisionBlock
  fsdp_state_dict_type: SHARDED_STATE_DICT
"""


@pytest.mark.gpu
def test_tune_under_fsdp2_on_two_gpus_stops_and_resumes_to_the_same_adapter(
    tiny_qwen3_vl, mixed_records, tmp_path
):
    """``unilm-nav tune`` itself, as a user runs it. GPU kernels (cuBLAS, SDPA) need not repeat bit
    for bit from run to run, so the adapters are compared to 1e-5; not yet run (no GPU here), so
    that tolerance is a guess to check on the first GPU run."""
    import torch
    from safetensors.torch import load_file

    if not torch.cuda.is_available() or torch.cuda.device_count() < 2:
        pytest.skip("needs two CUDA devices")
    accelerate = shutil.which("accelerate", path=os.path.dirname(sys.executable))
    unilm_nav = shutil.which("unilm-nav", path=os.path.dirname(sys.executable))
    if accelerate is None or unilm_nav is None:
        pytest.skip("accelerate / unilm-nav not installed beside this interpreter")
    config = tmp_path / "fsdp2.yaml"
    config.write_text(FSDP2_GPU_CONFIG)

    def tune(out, *extra):
        result = subprocess.run(
            [
                accelerate,
                "launch",
                "--config_file",
                str(config),
                unilm_nav,
                "tune",
                "--data",
                mixed_records,
                "--model",
                tiny_qwen3_vl,
                "--preset",
                "lora-tiny",
                "--max-steps",
                "4",
                "--batch-size",
                "1",
                "--lora-dropout",
                "0.1",
                "--eval-records",
                "0",
                "--no-progress",
                "--out",
                str(out),
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert result.returncode == 0, result.stderr[-3000:]
        return result.stdout + result.stderr

    assert "(FSDP)" in tune(tmp_path / "a", "--stop-after-steps", "2")
    assert sorted(p.name for p in (tmp_path / "a" / "checkpoints" / STEP).glob("rng-*.json")) == [
        "rng-0.json",
        "rng-1.json",
    ]
    tune(tmp_path / "a", "--resume")
    tune(tmp_path / "b")
    a = load_file(str(tmp_path / "a" / "adapter" / "adapter_model.safetensors"))
    b = load_file(str(tmp_path / "b" / "adapter" / "adapter_model.safetensors"))
    assert a.keys() == b.keys() and all(torch.allclose(a[k], b[k], rtol=0, atol=1e-5) for k in a)


if __name__ == "__main__":
    _worker(sys.argv[1:])
