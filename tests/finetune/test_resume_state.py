"""``tune --resume`` loads safetensors and JSON only, and refuses a missing or tampered file by name.

One real LoRA run stops after 2 of 4 steps (module fixture); each test copies its folder, breaks the
checkpoint one way, and resumes through ``train.run`` as ``unilm-nav tune --resume`` does.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest
import torch
from unilm_nav.finetune.presets import resolve_config
from unilm_nav.finetune.resume_state import STATE_FILE, ResumeStateError
from unilm_nav.finetune.train import run

from unilm_nav.errors import UserError

OVERRIDES = {
    "loop.max_steps": 4,
    "loop.batch_size": 2,
    "loop.log_every": 1,
    "adapter.dropout": 0.1,
    "loop.eval_records": 0,
    "loop.progress": False,
}
STEP = "step-0000002"


def _config(model, data, out, **extra):
    return resolve_config(
        "lora-tiny", {"model": model, "data_dir": data, "out": str(out), **OVERRIDES, **extra}
    )


@pytest.fixture(scope="module")
def stopped_run(tiny_qwen3_vl, mixed_records, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("resume") / "stopped"
    result = run(_config(tiny_qwen3_vl, mixed_records, out, **{"loop.stop_after_steps": 2}))
    assert result.step == 2 and not result.finished
    return out


@pytest.fixture
def broken(stopped_run, tmp_path):
    """A fresh copy of the stopped run: ``(out, its checkpoint folder)``."""
    out = tmp_path / "run"
    shutil.copytree(stopped_run, out)
    config = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**config, "out": str(out)}))  # the run's folder moved
    return out, out / "checkpoints" / STEP


def _resume(out, tiny_qwen3_vl, mixed_records):
    return run(_config(tiny_qwen3_vl, mixed_records, out, resume=True))


def _state(folder: Path) -> dict:
    return json.loads((folder / STATE_FILE).read_text())


def _rewrite_state(folder: Path, state: dict) -> None:
    """Write ``state`` back with every file's size and hash made to match again, as a careful forger
    would: the refusal must then come from the deeper check, not from the hash."""
    for name, entry in state["files"].items():
        path = folder / name
        if path.exists():
            entry["bytes"] = path.stat().st_size
            entry["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    (folder / STATE_FILE).write_text(json.dumps(state))


class _Payload:
    """Unpickling this calls ``open(marker, "w")``: the marker file appears if a pickle is ever loaded."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_the_checkpoint_holds_only_safetensors_and_json(stopped_run):
    folder = stopped_run / "checkpoints" / STEP
    assert sorted(p.name for p in folder.iterdir()) == [
        "model.safetensors",
        "optimizer.safetensors",
        "resume_state.json",
        "rng-0.json",
    ]
    state = _state(folder)
    assert state["step"] == state["progress"]["step"] == state["scheduler"]["last_epoch"] == 2
    assert json.loads((folder / "rng-0.json").read_text())["step"] == 2


def test_a_copied_and_rehashed_checkpoint_still_resumes_to_the_end(broken, tiny_qwen3_vl, mixed_records):
    """The control for every refusal below: copying and rewriting the state as they do breaks nothing."""
    out, folder = broken
    _rewrite_state(folder, _state(folder))
    result = _resume(out, tiny_qwen3_vl, mixed_records)
    assert result.finished and result.step == 4


@pytest.mark.parametrize("name", ["custom_checkpoint_0.pkl", "random_states_0.pkl", "optimizer.bin"])
def test_a_planted_pickle_payload_is_refused_by_name_and_never_runs(
    broken, tiny_qwen3_vl, mixed_records, tmp_path, name
):
    out, folder = broken
    marker = tmp_path / "payload-ran"
    torch.save(
        {"step": 2, "payload": _Payload(marker)}, folder / name
    )  # what accelerate's load_state unpickles
    proof = tmp_path / "proof.pkl"
    shutil.copy(folder / name, proof)
    torch.load(proof, weights_only=False)  # the payload is real: loading it the old way runs it
    assert marker.exists()
    marker.unlink()
    with pytest.raises(ResumeStateError, match=rf"{STEP}: {name} is a pickle file, which resume never loads"):
        _resume(out, tiny_qwen3_vl, mixed_records)
    assert not marker.exists()


def _remove_rng(folder):
    (folder / "rng-0.json").unlink()


def _truncate_weights(folder):
    path = folder / "model.safetensors"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_a_weight_byte(folder):
    data = bytearray((folder / "model.safetensors").read_bytes())
    data[-3] ^= 0xFF
    (folder / "model.safetensors").write_bytes(bytes(data))


def _remove_state(folder):
    (folder / STATE_FILE).unlink()


def _plant_folder(folder):
    (folder / "pytorch_model_fsdp_0").mkdir()


def _corrupt_state_json(folder):
    (folder / STATE_FILE).write_text('{"format": 1, "step": ' + "[" * 100_000)


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (_remove_rng, "rng-0.json is missing"),
        (
            _truncate_weights,
            r"model.safetensors is \d+ bytes, resume_state.json says \d+ \(truncated or replaced\)",
        ),
        (_flip_a_weight_byte, "model.safetensors does not match its sha256 in resume_state.json"),
        (_remove_state, "resume_state.json is missing"),
        (_plant_folder, "pytorch_model_fsdp_0 is a folder a resume folder does not hold"),
        (_corrupt_state_json, "resume_state.json is not valid JSON"),
    ],
)
def test_a_missing_or_altered_file_is_refused_by_name(broken, tiny_qwen3_vl, mixed_records, tamper, message):
    out, folder = broken
    tamper(folder)
    with pytest.raises(ResumeStateError, match=rf"--resume: .*{STEP}: {message}"):
        _resume(out, tiny_qwen3_vl, mixed_records)


def _state_edit(edit):
    def tamper(folder):
        state = _state(folder)
        edit(state, folder)
        _rewrite_state(folder, state)

    return tamper


def _rng_step(state, folder):
    rng = json.loads((folder / "rng-0.json").read_text())
    rng["step"] = 3
    (folder / "rng-0.json").write_text(json.dumps(rng))


def _rng_not_bytes(state, folder):
    rng = json.loads((folder / "rng-0.json").read_text())
    rng["torch"][0] = 999
    (folder / "rng-0.json").write_text(json.dumps(rng))


def _weights_of_another_name(state, folder):
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(folder / "model.safetensors"))
    first = sorted(tensors)[0]
    tensors[first.replace("lora_A", "lora_Z")] = tensors.pop(first)
    save_file(tensors, str(folder / "model.safetensors"))


def _truncated_and_rehashed(state, folder):
    _truncate_weights(folder)


def _moment_of_another_shape(state, folder):
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(folder / "optimizer.safetensors"))
    tensors["0.exp_avg"] = tensors["0.exp_avg"][:1].clone()  # torch's load_state_dict would take it
    save_file(tensors, str(folder / "optimizer.safetensors"))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s, f: s.update(step=3), "resume_state.json is for step 3, the folder name says 2"),
        (lambda s, f: s["progress"].update(step=1), "progress.step 1 disagrees with step 2"),
        (
            lambda s, f: s["scheduler"].update(last_epoch=5),
            "the scheduler is at step 5, the checkpoint at step 2",
        ),
        (_rng_step, "rng-0.json is for step 3, the checkpoint for step 2"),
        (_rng_not_bytes, r"rng-0.json: torch must be the CPU generator's \d+ bytes \(0-255\)"),
        (lambda s, f: s.update(world_size=2), r"saved by 2 process\(es\), resumed by 1"),
        (lambda s, f: s["files"].pop("rng-0.json"), "resume_state.json lists files"),
        (lambda s, f: s.update(format=0), "has format 0, this unilm-nav reads format 1"),
        (lambda s, f: s["progress"].update(batches_done="4"), "progress: batches_done must be int"),
        (lambda s, f: s["optimizer"]["param_names"][0].reverse(), "the parameters in optimizer order differ"),
        (
            lambda s, f: s["optimizer"]["param_groups"][0].update(lr="0.1"),
            "param group 0 lr is '0.1', not the kind",
        ),
        (
            lambda s, f: s["scheduler"].update(base_lrs=[1, 2]),
            r"scheduler base_lrs is \[1, 2\], not the kind",
        ),
        (
            lambda s, f: s["progress"].update(losses=[[1, "x", 0.1]]),
            r"losses must be \[step, loss, lr\] entries",
        ),
        (_weights_of_another_name, r"model.safetensors lacks .*lora_A.* \(1 missing, 1 extra\)"),
        (_truncated_and_rehashed, "model.safetensors cannot be read as safetensors"),
        (
            _moment_of_another_shape,
            r"optimizer.safetensors: 0.exp_avg is \(1, 64\), its parameter \(32, 64\)",
        ),
    ],
)
def test_a_state_that_disagrees_with_itself_is_refused_even_with_matching_hashes(
    broken, tiny_qwen3_vl, mixed_records, edit, message
):
    out, folder = broken
    _state_edit(edit)(folder)
    with pytest.raises(ResumeStateError, match=rf"{STEP}: .*{message}"):
        _resume(out, tiny_qwen3_vl, mixed_records)


def test_a_refused_resume_is_one_line_with_exit_status_2(broken, tiny_qwen3_vl, mixed_records, capsys):
    from unilm_nav.engine.cli import main

    out, folder = broken
    os.remove(folder / "rng-0.json")
    code = main(
        [
            "tune",
            "--preset",
            "lora-tiny",
            "--model",
            tiny_qwen3_vl,
            "--data",
            mixed_records,
            "--out",
            str(out),
            "--resume",
            "--max-steps",
            "4",
            "--batch-size",
            "2",
            "--lora-dropout",
            "0.1",
            "--eval-records",
            "0",
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        f"unilm-nav tune: --resume: {folder}: rng-0.json is missing; start a fresh "
        "run into another --out, or resume from an intact copy"
    )
    assert issubclass(ResumeStateError, UserError)


@pytest.mark.slow
def test_two_processes_stop_and_resume_to_the_same_adapter_as_straight_through(
    tiny_qwen3_vl, mixed_records, tmp_path
):
    """Under torchrun (DDP on gloo) each process writes and reads its own ``rng-<rank>.json``."""
    import subprocess
    import sys

    from safetensors.torch import load_file

    torchrun = shutil.which("torchrun", path=os.path.dirname(sys.executable))
    unilm_nav = shutil.which("unilm-nav", path=os.path.dirname(sys.executable))
    if torchrun is None or unilm_nav is None:
        pytest.skip("torchrun / unilm-nav not installed beside this interpreter")

    def tune(out, *extra):
        result = subprocess.run(
            [
                torchrun,
                "--nproc_per_node",
                "2",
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

    tune(tmp_path / "a", "--stop-after-steps", "2")
    assert sorted(p.name for p in (tmp_path / "a" / "checkpoints" / STEP).glob("rng-*.json")) == [
        "rng-0.json",
        "rng-1.json",
    ]
    tune(tmp_path / "a", "--resume")
    tune(tmp_path / "b")
    a = load_file(str(tmp_path / "a" / "adapter" / "adapter_model.safetensors"))
    b = load_file(str(tmp_path / "b" / "adapter" / "adapter_model.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
