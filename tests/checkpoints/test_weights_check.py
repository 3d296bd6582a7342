"""A checkpoint with missing tensors, NaN weights or a truncated file is refused by name.

Each test copies the session's random tiny Qwen3-VL checkpoint, breaks it one way, and loads it the
way ``tune`` does (``finetune.model.load_base_model``) and the way a loader that never hands us the
model would check it (``check_weight_files``).
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file
from unilm_nav.checkpoints.resolve import CheckpointError, resolve_checkpoint
from unilm_nav.checkpoints.weights_check import (
    check_loaded_weights,
    check_weight_files,
    check_weight_headers,
)
from unilm_nav.finetune.model import load_base_model

from unilm_nav.errors import UserError

WEIGHTS = "model.safetensors"


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):
    yield


@pytest.fixture
def copy(tiny_qwen3_vl, tmp_path) -> Path:
    folder = tmp_path / "checkpoint"
    shutil.copytree(tiny_qwen3_vl, folder)
    return folder


def _half_the_tensors(folder: Path) -> list[str]:
    """Keep every other tensor; returns the names of those removed, sorted."""
    tensors = load_file(str(folder / WEIGHTS))
    names = sorted(tensors)
    save_file({k: tensors[k] for k in names[::2]}, str(folder / WEIGHTS), metadata={"format": "pt"})
    return names[1::2]


def _nan_into(folder: Path, name: str | None = None) -> str:
    tensors = load_file(str(folder / WEIGHTS))
    name = name or sorted(k for k in tensors if k.endswith("mlp.up_proj.weight"))[0]
    tensors[name] = tensors[name].clone()
    tensors[name].view(-1)[3] = float("nan")
    save_file(tensors, str(folder / WEIGHTS), metadata={"format": "pt"})
    return name


def test_a_complete_checkpoint_passes_every_check(tiny_qwen3_vl):
    checkpoint = resolve_checkpoint(tiny_qwen3_vl)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no --allow-partial warning either
        load_base_model(checkpoint)
    report = check_weight_files(tiny_qwen3_vl)
    assert report.complete and report.describe().endswith(": complete")


def test_half_the_tensors_missing_is_refused_naming_the_folder_and_the_first(copy):
    removed = _half_the_tensors(copy)
    with pytest.raises(CheckpointError) as refused:
        load_base_model(resolve_checkpoint(str(copy)))
    message = str(refused.value)
    assert message.startswith(f"{copy}: {len(removed)} of ")
    assert f"first {removed[0]}" in message and "--allow-partial" in message and "\n" not in message
    assert isinstance(refused.value, UserError)


def test_allow_partial_loads_it_with_a_warning_naming_what_was_missing(copy):
    removed = _half_the_tensors(copy)
    with pytest.warns(
        UserWarning,
        match=rf"--allow-partial: {copy}: {len(removed)} missing tensor\(s\) left at "
        rf"random init \(first {removed[0]}\)",
    ):
        model = load_base_model(resolve_checkpoint(str(copy)), allow_partial=True)
    assert removed[0] in dict(model.named_parameters())


def test_a_nan_weight_is_refused_naming_the_tensor_in_the_model_and_in_the_file(copy):
    name = _nan_into(copy)
    with pytest.raises(
        CheckpointError, match=rf"^{copy}: tensor {name} holds 1 non-finite value\(s\) \(NaN/inf\)"
    ):
        load_base_model(resolve_checkpoint(str(copy)))
    with pytest.raises(CheckpointError, match=rf"^{copy / WEIGHTS}: tensor {name} holds 1 non-finite value"):
        check_weight_files(copy)
    report = check_weight_files(copy, allow_partial=True)
    assert report.non_finite == (name,) and not report.complete


def test_an_infinite_weight_in_bf16_is_refused_too(tiny_qwen3_vl, copy):
    tensors = {k: v.to(torch.bfloat16) for k, v in load_file(str(copy / WEIGHTS)).items()}
    name = sorted(tensors)[5]
    tensors[name].view(-1)[0] = float("-inf")
    save_file(tensors, str(copy / WEIGHTS), metadata={"format": "pt"})
    with pytest.raises(CheckpointError, match=rf"tensor {name} holds 1 non-finite"):
        load_base_model(resolve_checkpoint(str(copy)), dtype="bfloat16")


def test_a_truncated_file_is_named_not_a_bare_safetensor_error(copy):
    path = copy / WEIGHTS
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    for check in (
        lambda: load_base_model(resolve_checkpoint(str(copy))),
        lambda: check_weight_headers(copy),
        lambda: check_weight_files(copy, allow_partial=True),
    ):
        with pytest.raises(CheckpointError, match=rf"^{path} cannot be read as safetensors .* truncated"):
            check()


def test_the_file_check_finds_tensors_the_index_names_but_no_file_holds(copy):
    names = sorted(load_file(str(copy / WEIGHTS)))
    index = {"metadata": {}, "weight_map": {name: WEIGHTS for name in names}}
    (copy / "model.safetensors.index.json").write_text(json.dumps(index))
    assert check_weight_files(copy).complete
    removed = _half_the_tensors(copy)
    with pytest.raises(
        CheckpointError,
        match=rf"{len(removed)} of {len(names)} tensor\(s\) missing .* first "
        rf"{removed[0]} \(the index places it in {WEIGHTS}\)",
    ):
        check_weight_files(copy)
    assert check_weight_files(copy, allow_partial=True).missing == tuple(removed)
    (copy / "model.safetensors.index.json").unlink()
    with pytest.raises(CheckpointError, match=f"first {removed[0]};"):
        check_weight_files(copy, expected=names)


def test_loading_info_with_mismatched_shapes_counts_as_missing(tiny_qwen3_vl):
    from transformers import Qwen3VLForConditionalGeneration

    model, info = Qwen3VLForConditionalGeneration.from_pretrained(tiny_qwen3_vl, output_loading_info=True)
    assert check_loaded_weights(model, info, tiny_qwen3_vl).complete
    name = next(iter(dict(model.named_parameters())))
    shaped = {**info, "mismatched_keys": {(name, (2, 2), (3, 3))}, "unexpected_keys": {"lm.other.weight"}}
    with pytest.raises(
        CheckpointError,
        match=rf"1 of \d+ tensor\(s\) missing .* first {name} \(it holds 1 tensor\(s\) "
        r"this architecture does not expect, e\.g\. lm\.other\.weight",
    ):
        check_loaded_weights(model, shaped, tiny_qwen3_vl)


def test_tune_refuses_a_partial_base_with_exit_2_and_trains_on_it_with_allow_partial(copy, tmp_path, capsys):
    from unilm_nav.engine.cli import main
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    records = write_synthetic_records(
        tmp_path / "records", SyntheticConfig(train=2, val=1, stages=("affordance",))
    )
    removed = _half_the_tensors(copy)
    argv = [
        "tune",
        "--preset",
        "lora-tiny",
        "--model",
        str(copy),
        "--data",
        str(records),
        "--max-steps",
        "1",
        "--eval-records",
        "0",
        "--no-progress",
    ]
    assert main(argv + ["--out", str(tmp_path / "refused")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"unilm-nav tune: {copy}: {len(removed)} of ") and "Traceback" not in "".join(
        err
    )
    with pytest.warns(UserWarning, match="--allow-partial"):
        assert main(argv + ["--out", str(tmp_path / "partial"), "--allow-partial"]) == 0
    assert (tmp_path / "partial" / "adapter" / "adapter_model.safetensors").exists()


def test_the_engine_refuses_a_broken_checkpoint_by_name_and_loads_it_with_allow_partial(copy):
    """The transformers backend runs the same checks as tuning: a run never answers with random-init
    or NaN weights it did not ask for."""
    from unilm_nav.engine.backends import BackendConfig, create_backend

    first = _half_the_tensors(copy)[0]
    with pytest.raises(CheckpointError, match=rf"{copy}.*missing.*{first}"):
        create_backend("transformers", BackendConfig(model=str(copy), device="cpu"))
    with pytest.warns(UserWarning, match="allow_partial"):
        create_backend(
            "transformers", BackendConfig(model=str(copy), device="cpu", allow_partial=True)
        ).close()


def test_the_engine_refuses_a_nan_weight_naming_the_tensor(copy):
    from unilm_nav.engine.backends import BackendConfig, create_backend

    name = _nan_into(copy)
    with pytest.raises(CheckpointError, match=rf"^{copy}: tensor {name} holds 1 non-finite value"):
        create_backend("transformers", BackendConfig(model=str(copy), device="cpu"))
