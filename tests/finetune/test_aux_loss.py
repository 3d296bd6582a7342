"""The auxiliary-loss plug-in point (finetune/aux_loss.py) on the tiny checkpoint: a loss defined here
gets its per-sample targets collated, enters the objective as ``weight * loss`` (weight 0 leaves the
trained weights equal to a plain run's), logs its metrics in ``metrics.jsonl``, is recorded in the
run's config and can name metadata for the export; a recorded run reads back as records only."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from unilm_nav.finetune.aux_loss import AuxiliaryLoss, RecordedAuxiliaryLoss
from unilm_nav.finetune.config import TuneConfig
from unilm_nav.finetune.presets import resolve_config
from unilm_nav.finetune.train import TuneError, run


@dataclass(frozen=True)
class LogitSquares(AuxiliaryLoss):
    """The mean squared logit at the supervised positions; its per-sample target is the sample's length,
    so the collated batch says how many rows it holds."""

    name = "squares"

    weight: float = 1.0

    def sample_targets(self, sample, record, encoder):
        return {"length": torch.tensor([len(sample["input_ids"])])}

    def collate(self, targets, length, padding_side):
        assert all(t is not None and int(t["length"]) <= length for t in targets)
        return {"length": torch.cat([t["length"] for t in targets])}

    def loss(self, output, batch):
        return output.logits.float().pow(2).mean(), {"rows": float(batch["length"].shape[0])}

    def model_metadata(self):
        return {"squares_note": {"weight": self.weight}}


def _run(model, data, out, aux=()):
    cfg = resolve_config(
        "full-tiny",
        {
            "model": model,
            "data_dir": data,
            "out": str(out),
            "loop.max_steps": 2,
            "loop.batch_size": 2,
            "loop.log_every": 1,
            "loop.eval_records": 0,
            "loop.progress": False,
            "data.val_split": "none",
            "aux_losses": aux,
        },
    )
    return run(cfg)


def test_a_custom_auxiliary_loss_is_weighted_into_the_objective_and_logged(
    tiny_qwen3_vl, memorise_records, tmp_path
):
    plain = _run(tiny_qwen3_vl, memorise_records, tmp_path / "plain")
    off = _run(tiny_qwen3_vl, memorise_records, tmp_path / "off", (LogitSquares(weight=0.0),))
    on = _run(tiny_qwen3_vl, memorise_records, tmp_path / "on", (LogitSquares(weight=5.0),))
    base, zero, weighted = (
        load_file(str(Path(r.export_dir) / "model.safetensors")) for r in (plain, off, on)
    )
    assert all(torch.equal(base[k], zero[k]) for k in base), "weight 0: no effect on the trained weights"
    assert any(not torch.equal(base[k], weighted[k]) for k in base), "its weighted gradient moved them"

    lines = [json.loads(line) for line in (tmp_path / "on" / "metrics.jsonl").read_text().splitlines()]
    logged = [line for line in lines if "squares_loss" in line]
    assert [line["step"] for line in logged] == [1, 2]
    assert all(line["squares_loss"] > 0 and line["squares_rows"] == 2.0 for line in logged)
    first_plain = json.loads((tmp_path / "plain" / "metrics.jsonl").read_text().splitlines()[0])
    assert logged[0]["loss"] == pytest.approx(first_plain["loss"]), "the logged loss stays the answer's"
    assert "squares_loss" not in first_plain

    recorded = json.loads((tmp_path / "on" / "config.json").read_text())["aux_losses"]
    assert recorded == [{"name": "squares", "weight": 5.0}]
    metadata = json.loads((Path(on.export_dir) / "unilm_nav.json").read_text())
    assert metadata["squares_note"] == {"weight": 5.0}
    back = TuneConfig.from_dict(json.loads((tmp_path / "on" / "config.json").read_text()))
    (loss,) = back.aux_losses
    assert isinstance(loss, RecordedAuxiliaryLoss) and loss.name == "squares" and loss.weight == 5.0


def test_a_recorded_loss_is_refused_for_training_and_a_bad_loss_list_in_one_line(
    tiny_qwen3_vl, memorise_records, tmp_path
):
    recorded = RecordedAuxiliaryLoss({"name": "squares", "weight": 1.0})
    with pytest.raises(TuneError, match="'squares' is a recorded loss only"):
        _run(tiny_qwen3_vl, memorise_records, tmp_path / "recorded", (recorded,))
    with pytest.raises(ValueError, match="two losses named"):
        TuneConfig(aux_losses=(LogitSquares(), LogitSquares()))
    with pytest.raises(ValueError, match="not an AuxiliaryLoss"):
        TuneConfig(aux_losses=("squares",))
    with pytest.raises(ValueError, match="weight must be >= 0"):
        TuneConfig(aux_losses=(LogitSquares(weight=-1.0),))


def test_an_old_record_without_the_pointer_loss_reads_as_no_loss():
    """A ``config.json`` from before the plug-in, its ``pointer`` section off: nothing to compare."""
    values = TuneConfig().to_dict()
    values.pop("aux_losses")
    values["pointer"] = {"weight": 0.0, "layer": -2, "head": 0, "max_queries": 8, "target": "pixel"}
    assert TuneConfig.from_dict(values) == TuneConfig()
