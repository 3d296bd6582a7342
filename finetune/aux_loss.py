"""The plug-in point for an auxiliary training loss: one object per loss, in ``TuneConfig.aux_losses``.

Why a plug-in and not a config section: what a research model needs besides the answer's
cross-entropy (the embedded model's pointer-attention loss, ``lab/pointer_loss.py``) is research, and
the tuning kit carries no field for it. A loss is set by code that builds the ``TuneConfig``
(``dataclasses.replace(cfg, aux_losses=(loss,))``), never by a flag or a config file.

What the kit does with each loss, in order:

1. ``check(model, cfg)`` once the base model is loaded: raise ``ValueError`` (one line) for a run the
   loss cannot help (the run stops with it as a ``TuneError``);
2. ``sample_targets(sample, record, encoder)`` per encoded sample: extra tensors the loss needs
   (``None``: this record has none), stored in the sample under ``AUX_PREFIX + name + ":" + key``;
3. ``collate(targets, length, padding_side)`` per batch: one entry per sample (a dict or ``None``),
   padded to the batch's ``length`` tokens like the token rows;
4. ``loss(output, batch)`` per micro-batch: ``(scalar tensor, {metric: float})``; the objective is the
   answer's loss plus ``weight * loss``; ``metrics.jsonl`` logs ``<name>_loss`` and ``<name>_<metric>``,
   averaged since the last log line. ``output`` has ``attentions`` when ``needs_attentions`` (the base
   is then loaded with eager attention, the only implementation that returns them);
5. ``to_dict()`` into the run's ``config.json`` and ``tune_config.json`` (``aux_losses``), so
   ``--resume`` refuses a run whose losses changed; ``model_metadata()`` into the exported model's
   ``unilm_nav.json`` (and a merged adapter's), for settings the engine reads back.

A run folder's recorded losses read back as ``RecordedAuxiliaryLoss``: enough to compare and report,
not to train. Standard library only at import, like ``finetune.config``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

AUX_PREFIX = "aux:"


class AuxiliaryLoss:
    """One auxiliary loss (module docstring). A subclass sets ``name`` and ``weight`` and implements
    ``loss``; the other hooks default to nothing. A frozen dataclass subclass gets ``to_dict`` for free."""

    name: str = ""
    weight: float = 0.0
    needs_attentions: bool = False

    def check(self, model, cfg) -> None:
        """Raise ``ValueError`` when this loss cannot train ``model`` under ``cfg``."""

    def sample_targets(self, sample: dict, record, encoder) -> dict | None:
        """Extra tensors for one encoded ``sample`` of ``record`` (a ``samples.RecordText``), built
        with ``encoder`` (the ``samples.SampleEncoder``: its ``view`` and ``tokenizer``), or ``None``."""
        return None

    def collate(self, targets: Sequence[dict | None], length: int, padding_side: str) -> dict:
        """One batch's tensors from each sample's ``sample_targets`` (``None`` where it gave none)."""
        return {}

    def loss(self, output, batch: dict) -> tuple[Any, dict[str, float]]:
        """``(scalar loss, metrics)`` for one micro-batch; ``batch`` is what ``collate`` returned."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        values = dataclasses.asdict(self) if dataclasses.is_dataclass(self) else {"weight": self.weight}
        return {"name": self.name, **values}

    def model_metadata(self) -> dict[str, Any]:
        """Entries for the exported model's ``unilm_nav.json`` (none by default)."""
        return {}


@dataclasses.dataclass(frozen=True)
class RecordedAuxiliaryLoss(AuxiliaryLoss):
    """A loss as a run folder recorded it (``to_dict``'s output): compared on ``--resume``, reported,
    never trained with (the plug-in's own object is needed for that)."""

    record: dict = dataclasses.field(default_factory=dict)

    @property
    def name(self) -> str:  # type: ignore[override]
        return str(self.record.get("name", "?"))

    @property
    def weight(self) -> float:  # type: ignore[override]
        return float(self.record.get("weight", 0.0) or 0.0)

    def check(self, model, cfg) -> None:
        raise ValueError(
            f"aux_losses: {self.name!r} is a recorded loss only; pass the plug-in's own object "
            "(TuneConfig.aux_losses) to train with it"
        )

    def loss(self, output, batch: dict):
        raise ValueError(f"aux_losses: {self.name!r} is a recorded loss only")

    def to_dict(self) -> dict[str, Any]:
        return dict(self.record)


def check_aux_losses(losses: Sequence[AuxiliaryLoss]) -> tuple[AuxiliaryLoss, ...]:
    """``losses`` as a tuple; each must be an ``AuxiliaryLoss`` with a name and a weight >= 0, and no
    two may share a name (their metrics and sample keys would collide)."""
    losses = tuple(losses)
    names = []
    for loss in losses:
        if not isinstance(loss, AuxiliaryLoss):
            raise ValueError(f"aux_losses: {loss!r} is not an AuxiliaryLoss (finetune.aux_loss)")
        if not loss.name or ":" in loss.name:
            raise ValueError(f"aux_losses: {loss!r} needs a name without ':'")
        if not float(loss.weight) >= 0:
            raise ValueError(f"aux_losses: {loss.name!r} weight must be >= 0, got {loss.weight}")
        names.append(loss.name)
    doubled = sorted({n for n in names if names.count(n) > 1})
    if doubled:
        raise ValueError(f"aux_losses: two losses named {doubled}; each name once")
    return losses


def add_sample_targets(losses: Sequence[AuxiliaryLoss], sample: dict, record, encoder) -> None:
    """Each loss's ``sample_targets`` into ``sample``, under ``AUX_PREFIX + name + ":" + key``."""
    for loss in losses:
        for key, value in (loss.sample_targets(sample, record, encoder) or {}).items():
            sample[f"{AUX_PREFIX}{loss.name}:{key}"] = value


def collate_targets(
    losses: Sequence[AuxiliaryLoss], samples: Sequence[dict], length: int, padding_side: str
) -> dict:
    """The batch's auxiliary tensors, under the same keys as the samples'."""
    batch = {}
    for loss in losses:
        prefix = f"{AUX_PREFIX}{loss.name}:"
        targets = [
            {k[len(prefix) :]: v for k, v in s.items() if k.startswith(prefix)} or None for s in samples
        ]
        batch.update({prefix + k: v for k, v in loss.collate(targets, length, padding_side).items()})
    return batch


def pop_targets(batch: dict) -> dict[str, dict]:
    """Remove the auxiliary tensors from ``batch`` (the model must not see them): name -> its batch."""
    found: dict[str, dict] = {}
    for key in [k for k in batch if k.startswith(AUX_PREFIX)]:
        name, _, field = key[len(AUX_PREFIX) :].partition(":")
        found.setdefault(name, {})[field] = batch.pop(key)
    return found


def without_targets(batch: dict) -> dict:
    """``batch`` without the auxiliary tensors (evaluation computes the answer's loss only)."""
    return {k: v for k, v in batch.items() if not k.startswith(AUX_PREFIX)}


def model_metadata(losses: Sequence[AuxiliaryLoss]) -> dict[str, Any]:
    """All losses' ``model_metadata``, later ones winning."""
    out: dict[str, Any] = {}
    for loss in losses:
        out.update(loss.model_metadata())
    return out
