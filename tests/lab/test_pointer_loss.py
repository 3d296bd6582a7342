"""The pointer loss (lab/pointer_loss.py), an ``AuxiliaryLoss`` plug-in of the tuning kit: targets from
real encoded samples, the loss on real attention, padding, runs and what their exports name."""

from __future__ import annotations

import json
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.finetune.batches import collate
from unilm_nav.finetune.data import load_split
from unilm_nav.finetune.samples import SampleEncoder, record_text
from unilm_nav.finetune.train import TuneError, run

from lab.pointer_loss import MASK_KEY as MASK
from lab.pointer_loss import QUERIES_KEY as QUERIES
from lab.pointer_loss import PointerLoss, pointer_loss

POINTER = PointerLoss(weight=1.0)


@pytest.fixture(scope="module")
def encoder(qwen3_view):
    return SampleEncoder(qwen3_view, aux_losses=(POINTER,))


@pytest.fixture(scope="module")
def mixed_rows(mixed_records):
    rows = load_split(mixed_records, "train")
    return [rows[i] for i in range(len(rows))]


def _image_token(encoder):
    return encoder.tokenizer.convert_tokens_to_ids("<|image_pad|>")


def test_affordance_target_is_the_merged_patch_under_the_labelled_pixel(encoder, mixed_rows):
    row = next(r for r in mixed_rows if r["stage"] == "affordance")
    sample = encoder.encode(record_text(row))
    image_positions = (sample["input_ids"] == _image_token(encoder)).nonzero()[:, 0]
    _, h, w = sample["image_grid_thw"][0].tolist()
    rows, cols = h // 2, w // 2
    u, v = json.loads(row["label"])["pixel"]
    height, width = record_text(row).images[0].shape[:2]
    expected = image_positions[int(v / height * rows) * cols + int(u / width * cols)]
    assert sample[MASK].nonzero()[:, 0].tolist() == [int(expected)]
    digits = [encoder.tokenizer.decode([int(sample["labels"][q + 1])]) for q in sample[QUERIES]]
    assert digits and all(d.strip().isdigit() for d in digits), "each query predicts a coordinate digit"
    answer_digits = sum(c.isdigit() for c in row["answer"])
    assert len(digits) == min(answer_digits, POINTER.max_queries)


def test_view_selection_target_is_every_token_of_the_labelled_view(encoder, mixed_rows):
    row = next(r for r in mixed_rows if r["stage"] == "view_selection")
    sample = encoder.encode(record_text(row))
    best = json.loads(row["label"])["best_view"]
    image_positions = (sample["input_ids"] == _image_token(encoder)).nonzero()[:, 0]
    per_image = [int(t * h * w) // 4 for t, h, w in sample["image_grid_thw"].tolist()]
    start = sum(per_image[:best])
    expected = image_positions[start : start + per_image[best]].tolist()
    assert sample[MASK].nonzero()[:, 0].tolist() == expected
    assert encoder.tokenizer.decode([int(sample["labels"][sample[QUERIES][0] + 1])]).strip() == str(best)


def test_base_pose_records_get_no_targets(encoder, mixed_rows):
    row = next(r for r in mixed_rows if r["stage"] == "base_pose")
    sample = encoder.encode(record_text(row))
    assert MASK not in sample and QUERIES not in sample
    batch = collate([sample], pad_token_id=0, aux_losses=(POINTER,))
    assert not batch[MASK].any() and (batch[QUERIES] < 0).all(), "collated as a sample without targets"


def test_encoder_without_pointer_adds_no_keys(qwen3_view, mixed_rows):
    sample = SampleEncoder(qwen3_view).encode(record_text(mixed_rows[0]))
    assert not any(key.startswith("aux:") for key in sample)


@pytest.mark.parametrize("side", ["right", "left"])
def test_collate_keeps_targets_and_queries_on_the_same_tokens(encoder, mixed_rows, side):
    samples = [encoder.encode(record_text(r)) for r in mixed_rows[:3]]
    batch = collate(samples, pad_token_id=0, padding_side=side, aux_losses=(POINTER,))
    for i, sample in enumerate(samples):
        if MASK not in sample:  # a base-pose record: no targets
            assert not batch[MASK][i].any()
            continue
        n = len(sample["input_ids"])
        shift = 0 if side == "right" else batch["input_ids"].shape[1] - n
        assert batch[MASK][i].nonzero()[:, 0].tolist() == (sample[MASK].nonzero()[:, 0] + shift).tolist()
        queries = batch[QUERIES][i]
        assert (queries[queries >= 0] == sample[QUERIES] + shift).all()
        assert batch["input_ids"][i, shift : shift + n].equal(sample["input_ids"])


def test_loss_is_minus_log_attention_mass_and_accuracy_the_argmax():
    T = 6
    uniform = torch.full((1, 1, T, T), 1.0 / T)
    mask = torch.zeros(1, T, dtype=torch.bool)
    mask[0, [2, 3]] = True
    queries = torch.tensor([[4, 5, -1]])
    loss, _ = pointer_loss((uniform,), mask, queries, PointerLoss(weight=1.0, layer=-1))
    assert math.isclose(float(loss), -math.log(2 / T + 1e-6), rel_tol=1e-5)
    sharp = torch.zeros(1, 1, T, T)
    sharp[0, 0, :, 3] = 1.0
    loss, accuracy = pointer_loss((sharp,), mask, queries, PointerLoss(weight=1.0, layer=-1))
    assert float(loss) < 1e-5 and accuracy == 1.0
    sharp[0, 0, 5, 3], sharp[0, 0, 5, 0] = 0.0, 1.0
    _, accuracy = pointer_loss((sharp,), mask, queries, PointerLoss(weight=1.0, layer=-1))
    assert accuracy == 0.5


def test_a_batch_without_targets_gives_a_zero_loss_with_a_gradient():
    weights = torch.rand(2, 2, 5, 5, requires_grad=True)
    loss, accuracy = pointer_loss(
        (weights,),
        torch.zeros(2, 5, dtype=torch.bool),
        torch.full((2, 1), -1),
        PointerLoss(weight=1.0, layer=0),
    )
    loss.backward()
    assert float(loss.detach()) == 0.0 and accuracy is None and weights.grad is not None


@settings(max_examples=40, deadline=None)
@given(weight=st.floats(max_value=-1e-9, allow_nan=False), queries=st.integers(max_value=0))
def test_config_refuses_a_negative_weight_or_no_queries(weight, queries):
    with pytest.raises(ValueError, match="weight"):
        PointerLoss(weight=weight)
    with pytest.raises(ValueError, match="max_queries"):
        PointerLoss(weight=1.0, max_queries=queries)


@pytest.mark.slow
def test_a_run_with_pointer_supervision_logs_and_lowers_the_pointer_loss(
    tiny_qwen3_vl, mixed_records, tmp_path
):
    """A real tuning run on the tiny checkpoint (eager attention): the pointer loss is logged and falls."""
    from unilm_nav.finetune.presets import resolve_config
    from unilm_nav.finetune.train import run

    cfg = resolve_config(
        "full-tiny",
        {
            "model": tiny_qwen3_vl,
            "data_dir": mixed_records,
            "out": str(tmp_path / "run"),
            "loop.max_steps": 30,
            "loop.log_every": 5,
            "loop.eval_records": 0,
            "loop.progress": False,
            "adapter.tune_vision": True,
            "adapter.tune_merger": True,
            "aux_losses": (POINTER,),
        },
    )
    result = run(cfg)
    assert result.finished
    lines = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    pointer = [line["pointer_loss"] for line in lines if "pointer_loss" in line]
    assert len(pointer) >= 4
    assert min(pointer[-2:]) < pointer[0], f"pointer loss did not fall: {pointer}"
    evals = [line for line in lines if "eval_loss_shuffled_images" in line]
    assert evals and evals[-1]["eval_loss_shuffled_images"] is not None


def _region_tokens_expected(box, size, rows, cols, first=0):
    """Independent of the code under test: every token cell whose pixel rectangle meets the box."""
    width, height = size
    hit = []
    for r in range(rows):
        for c in range(cols):
            x0, x1 = c * width / cols, (c + 1) * width / cols
            y0, y1 = r * height / rows, (r + 1) * height / rows
            if x0 <= box[2] and box[0] < x1 and y0 <= box[3] and box[1] < y1:
                hit.append(first + r * cols + c)
    return hit


@settings(max_examples=200, deadline=None)
@given(
    rows=st.integers(1, 12),
    cols=st.integers(1, 12),
    width=st.integers(16, 400),
    height=st.integers(16, 400),
    data=st.data(),
)
def test_region_target_is_every_token_the_box_meets_plus_the_pixel_token(rows, cols, width, height, data):
    """``PointerLoss.target = "region"``: the tokens of the label's region box, whatever the grid and
    image size; the pixel's token is always one of them; the pixel target ignores the box."""
    from lab.pointer_loss import _target_tokens

    x0 = data.draw(st.integers(0, width - 1))
    x1 = data.draw(st.integers(x0, width - 1))
    y0 = data.draw(st.integers(0, height - 1))
    y1 = data.draw(st.integers(y0, height - 1))
    pixel = (data.draw(st.floats(0, width - 1)), data.draw(st.floats(0, height - 1)))
    label = {"pixel": list(pixel), "region_bbox": [x0, y0, x1, y1]}
    spans = [(7, rows * cols, rows, cols)]
    (only,) = _target_tokens("affordance", label, (width, height), spans, "pixel")
    region = _target_tokens("affordance", label, (width, height), spans, "region")
    assert only in region and region == sorted(set(region))
    assert set(region) - {only} == set(
        _region_tokens_expected((x0, y0, x1, y1), (width, height), rows, cols, 7)
    ) - {only}
    assert _target_tokens("affordance", {"pixel": list(pixel)}, (width, height), spans, "region") == [only]


def test_region_target_on_a_real_encoded_sample_covers_the_box(qwen3_view, mixed_rows):
    """Through the sample encoder: a record whose label has a region box gets all of its tokens; the
    same record under the pixel target one token (a synthetic record with a box added to its label)."""
    row = dict(next(r for r in mixed_rows if r["stage"] == "affordance"))
    label = json.loads(row["label"])
    u, v = label["pixel"]
    height, width = record_text(row).images[0].shape[:2]
    label["region_bbox"] = [
        max(0, int(u) - 20),
        max(0, int(v) - 20),
        min(width - 1, int(u) + 20),
        min(height - 1, int(v) + 20),
    ]
    row["label"] = json.dumps(label)
    region = SampleEncoder(qwen3_view, aux_losses=(PointerLoss(weight=1.0, target="region"),)).encode(
        record_text(row)
    )
    pixel = SampleEncoder(qwen3_view, aux_losses=(POINTER,)).encode(record_text(row))
    _, h, w = region["image_grid_thw"][0].tolist()
    image_positions = (
        (region["input_ids"] == qwen3_view.processor.tokenizer.convert_tokens_to_ids("<|image_pad|>"))
        .nonzero()[:, 0]
        .tolist()
    )
    expected = {
        image_positions[i]
        for i in _region_tokens_expected(label["region_bbox"], (width, height), h // 2, w // 2)
    }
    assert set(region[MASK].nonzero()[:, 0].tolist()) == expected and len(expected) > 1
    assert set(pixel[MASK].nonzero()[:, 0].tolist()) < expected
    assert torch.equal(region[QUERIES], pixel[QUERIES])


def test_config_refuses_an_unknown_pointer_target():
    with pytest.raises(ValueError, match="target"):
        PointerLoss(weight=1.0, target="mask")


def _config(preset, model, data, out, **overrides):
    from unilm_nav.finetune.presets import resolve_config

    values = {"model": model, "data_dir": data, "out": str(out), "loop.progress": False, "loop.log_every": 10}
    values.update(overrides)
    return resolve_config(preset, values)


@pytest.mark.slow
def test_a_full_run_without_the_pointer_loss_keeps_its_bases_pointer_head(tmp_path, memorise_records):
    """A drill without the pointer loss from the embedded model (trained with a pointer head): the
    export still names that head, so ``--backend transformers-pointer`` reads it; a run with the loss
    names its own (``PointerLoss.model_metadata``)."""
    import shutil

    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.engine.backends.pointer_readout import PointerHead, pointer_head_in

    base = tmp_path / "base"
    shutil.copytree(resolve_checkpoint("unilm-nav-tiny").path, base)
    assert pointer_head_in(base) == PointerHead(-2, 0)
    off = run(
        _config(
            "scratch-tiny",
            str(base),
            memorise_records,
            tmp_path / "off",
            **{"loop.max_steps": 1},
        )
    )
    assert pointer_head_in(off.export_dir) == PointerHead(-2, 0)
    create_backend("transformers-pointer", BackendConfig(model=off.export_dir, device="cpu")).close()
    own = run(
        _config(
            "scratch-tiny",
            str(base),
            memorise_records,
            tmp_path / "own",
            **{"loop.max_steps": 1, "aux_losses": (PointerLoss(head=1),)},
        )
    )
    assert pointer_head_in(own.export_dir) == PointerHead(-2, 1)
    plain = run(
        _config(
            "full-tiny",
            str(tmp_path / "off" / "model"),
            memorise_records,
            tmp_path / "plain",
            **{"loop.max_steps": 1},
        )
    )
    assert pointer_head_in(plain.export_dir) == PointerHead(-2, 0)


def test_a_pointer_loss_the_trained_layers_cannot_lower_is_refused(tiny_qwen3_vl, memorise_records, tmp_path):
    with pytest.raises(TuneError, match="pointer loss .* supervises text layer 0"):
        run(
            _config(
                "full-tiny",
                tiny_qwen3_vl,
                memorise_records,
                tmp_path / "pointer",
                **{
                    "loop.max_steps": 1,
                    "adapter.language_layers": (-1,),
                    "aux_losses": (PointerLoss(layer=0),),
                },
            )
        )


def test_a_run_recorded_with_the_old_pointer_section_resumes_with_the_plug_in_and_not_without(
    tiny_qwen3_vl, memorise_records, tmp_path
):
    """A run folder from before the plug-in (``config.json`` with a ``pointer`` section): the lab's
    ``PointerLoss`` with the same fields resumes it; the product's plain config is refused in one line
    naming ``aux_losses``."""
    loss = PointerLoss(target="region")
    first = run(
        _config(
            "full-tiny",
            tiny_qwen3_vl,
            memorise_records,
            tmp_path / "old",
            **{"loop.max_steps": 2, "loop.stop_after_steps": 1, "loop.save_every": 1, "aux_losses": (loss,)},
        )
    )
    assert not first.finished
    saved = tmp_path / "old" / "config.json"
    recorded = json.loads(saved.read_text())
    (old,) = recorded.pop("aux_losses")
    recorded["pointer"] = {k: v for k, v in old.items() if k != "name"}
    saved.write_text(json.dumps(recorded))
    with pytest.raises(TuneError, match=r"aux_losses: \[.*'pointer'.*\] -> \[\]") as refused:
        run(
            _config(
                "full-tiny",
                tiny_qwen3_vl,
                memorise_records,
                tmp_path / "old",
                resume=True,
                **{"loop.max_steps": 2, "loop.save_every": 1},
            )
        )
    assert "\n" not in str(refused.value)
    resumed = run(
        _config(
            "full-tiny",
            tiny_qwen3_vl,
            memorise_records,
            tmp_path / "old",
            resume=True,
            **{"loop.max_steps": 2, "loop.save_every": 1, "aux_losses": (loss,)},
        )
    )
    assert resumed.finished and resumed.step == 2
