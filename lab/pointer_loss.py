"""Pointer supervision: an auxiliary loss on one attention head that says *where* the answer is.

The embedded demo model's recipe (``lab/default_model.py``) trains with it; the tuning kit knows it
only as one ``AuxiliaryLoss`` plug-in (``finetune/aux_loss.py``) in ``TuneConfig.aux_losses``:
``dataclasses.replace(cfg, aux_losses=(PointerLoss(target="region"),))``.

Why: a small Qwen-VL architecture trained from scratch learns the answer format within a few hundred
steps but keeps giving one point for every image, because the only signal that reaches the image is
the cross-entropy of coordinate digits, a weak, indirect one (the loss on shuffled images stays equal
to the loss on the right ones). Supervising one text-attention head directly is a strong signal:
at every answer position that predicts a coordinate digit (affordance) or the view id (view
selection), that head should put its attention on the image tokens that hold the answer: the merged
patch containing the labelled pixel, or all tokens of the labelled view. The loss is
``-log(sum of that head's attention on those tokens)``, averaged over the supervised positions.

Attending is not reading, though. In a small model trained from scratch the head learns to attend
to the target's token while its value path drops the coordinate that token holds, so the digits do
not follow the attention (``python -m lab.probe``; lab/LOG.md, "Does the model use its image?").
The recipe's way round it is a vision code written into the tokens and then frozen (lab/LOG.md,
"What fixed the readout: write the code into the token, then freeze it"); the engine can also read
the point from the head itself (``engine/backends/pointer_readout.py``; lab/LOG.md, "Reading the
pointer head: `--backend transformers-pointer`").

What counts as the target of an affordance answer (``PointerLoss.target``): ``"pixel"``, the one
merged patch under the labelled pixel, or ``"region"``, every patch that the label's region box
(``region_bbox``: the visible target for a pick, the free part of the receptacle's top for a place)
overlaps, and the pixel's patch. Why the region: in MuJoCo scenes an object covers several tokens and
the benchmark counts any point on it as a hit, while the pixel target calls all but one of them
wrong; the head then spread over the named colour's tokens anyway (lab/LOG.md, "The pointer on the
whole target: `--pointer-target region`", the flag the tuning kit had then). Records
without a region box (``finetune.synthetic``'s) keep the pixel target.

The head is an ordinary head of the model: at inference nothing changes and nothing extra runs.
Targets are computed from the record's label for each encoded sample (``pointer_targets``); the
loss needs attention weights (``needs_attentions``), so a run with it loads the model with eager
attention. ``metrics.jsonl`` logs ``pointer_loss`` and ``pointer_accuracy`` (how often the head's
most-attended token is a target); ``python -m lab.grounding_curves`` draws the accuracy. An export
names the head in ``unilm_nav.json`` (``pointer_head``), which the engine's pointer readout reads.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from unilm_nav.finetune.aux_loss import AUX_PREFIX, AuxiliaryLoss

_DIGIT = re.compile(r"\d")
POINTER_STAGES = ("affordance", "view_selection")
POINTER_TARGETS = ("pixel", "region")
# where an encoded sample keeps PointerLoss's targets (finetune.aux_loss.add_sample_targets)
MASK_KEY, QUERIES_KEY = f"{AUX_PREFIX}pointer:mask", f"{AUX_PREFIX}pointer:queries"


@dataclass(frozen=True)
class PointerLoss(AuxiliaryLoss):
    """``weight`` of the auxiliary loss; the supervised ``head`` of text layer ``layer`` (negative
    counts from the last layer); ``max_queries`` supervised answer positions per sample; ``target``
    the affordance answer's target (``POINTER_TARGETS``, module docstring). ``to_dict`` writes the
    fields the tuning kit's ``pointer`` section had, so a run recorded before the plug-in resumes."""

    name = "pointer"
    needs_attentions = True

    weight: float = 1.0
    layer: int = -2
    head: int = 0
    max_queries: int = 8
    target: str = "pixel"

    def __post_init__(self) -> None:
        if not self.weight >= 0:
            raise ValueError(f"PointerLoss.weight must be >= 0, got {self.weight}")
        if self.max_queries < 1:
            raise ValueError(f"PointerLoss.max_queries must be >= 1, got {self.max_queries}")
        if self.target not in POINTER_TARGETS:
            raise ValueError(f"PointerLoss.target must be one of {POINTER_TARGETS}, got {self.target!r}")

    def check(self, model, cfg) -> None:
        """Refuse a loss that no trained parameter can lower: the supervised head's attention depends
        only on its own layer and the ones under it, so ``adapter.language_layers`` must reach it."""
        from unilm_nav.finetune.model import language_layer_count, trained_language_layers

        layers = trained_language_layers(model, cfg.adapter)
        if layers is None:
            return
        pointer_layer = self.layer % language_layer_count(model)
        if min(layers) > pointer_layer:
            raise ValueError(
                f"the pointer loss (weight {self.weight:g}) supervises text layer {pointer_layer}, below "
                f"every trained layer {list(layers)} (adapter.language_layers): it could not change; "
                "leave the pointer loss out or train that layer"
            )

    def sample_targets(self, sample: dict, record, encoder) -> dict | None:
        """``mask`` (the target tokens) and ``queries`` (the supervised positions), or ``None``."""
        image = record.images[0] if record.images else None
        size = (int(image.shape[1]), int(image.shape[0])) if image is not None else None
        merge = getattr(encoder.view.processor.image_processor, "merge_size", 2)
        found = pointer_targets(
            sample,
            record.stage,
            record.label or {},
            size,
            encoder.tokenizer,
            encoder.tokenizer.convert_tokens_to_ids("<|image_pad|>"),
            merge,
            self.max_queries,
            self.target,
        )
        return {"mask": found[0], "queries": found[1]} if found else None

    def collate(self, targets: Sequence[dict | None], length: int, padding_side: str) -> dict:
        """Padded like the token rows (mask: False; queries: -1, shifted when left-padded); a sample
        without targets gets an all-False mask and no queries."""
        import torch

        queries = max([1] + [int(t["queries"].shape[0]) for t in targets if t])
        mask = torch.zeros((len(targets), length), dtype=torch.bool)
        rows = torch.full((len(targets), queries), -1, dtype=torch.long)
        for i, found in enumerate(targets):
            if not found:
                continue
            n, q = found["mask"].shape[0], found["queries"].shape[0]
            shift = 0 if padding_side == "right" else length - n
            mask[i, shift : shift + n] = found["mask"]
            rows[i, :q] = found["queries"] + shift
        return {"mask": mask, "queries": rows}

    def loss(self, output, batch: dict):
        loss, accuracy = pointer_loss(output.attentions, batch["mask"], batch["queries"], self)
        return loss, ({} if accuracy is None else {"accuracy": accuracy})

    def model_metadata(self) -> dict:
        """The head an export names, for the engine's pointer readout (``--backend transformers-pointer``)."""
        return {"pointer_head": {"layer": int(self.layer), "head": int(self.head)}} if self.weight > 0 else {}


def _image_spans(input_ids, image_token_id: int, grid_thw, merge: int) -> list[tuple[int, int, int, int]]:
    """``(first token, token count, merged rows, merged cols)`` per image, in prompt order."""
    positions = (input_ids == image_token_id).nonzero()[:, 0].tolist()
    spans, start = [], 0
    for t, h, w in grid_thw.tolist():
        rows, cols = h // merge, w // merge
        count = t * rows * cols
        if start + count > len(positions):
            raise ValueError("image_grid_thw describes more image tokens than the prompt holds")
        spans.append((positions[start], count, rows, cols))
        start += count
    return spans


def _target_tokens(
    stage: str, label: dict, image_size: tuple[int, int] | None, spans, target: str = "pixel"
) -> list[int]:
    """Token indices the supervised head should attend to, or [] when the label does not say."""
    if stage == "view_selection":
        best = label.get("best_view")
        if best is None or not 0 <= int(best) < len(spans):
            return []
        first, count, _, _ = spans[int(best)]
        return list(range(first, first + count))
    pixel = label.get("pixel")
    if stage != "affordance" or pixel is None or image_size is None or not spans:
        return []
    width, height = image_size
    first, _, rows, cols = spans[0]

    def cell(u: float, v: float) -> tuple[int, int]:
        return (
            min(rows - 1, max(0, int(float(v) / height * rows))),
            min(cols - 1, max(0, int(float(u) / width * cols))),
        )

    row, col = cell(*pixel)
    tokens = {first + row * cols + col}
    box = label.get("region_bbox") if target == "region" else None
    if box is not None:  # inclusive pixel bounds (x0, y0, x1, y1), in the record image's pixels
        (r0, c0), (r1, c1) = cell(box[0], box[1]), cell(box[2], box[3])
        tokens.update(first + r * cols + c for r in range(r0, r1 + 1) for c in range(c0, c1 + 1))
    return sorted(tokens)


def pointer_targets(
    sample: dict,
    stage: str,
    label: dict,
    image_size,
    tokenizer,
    image_token_id: int,
    merge: int,
    max_queries: int,
    target: str = "pixel",
) -> tuple | None:
    """``(target token mask, query positions)`` for ``sample`` (an encoded sample), or ``None``.

    Query positions are those whose *next* token is a digit of the answer (the logits there predict
    the digit)."""
    import torch

    if stage not in POINTER_STAGES or "image_grid_thw" not in sample:
        return None
    input_ids, labels = sample["input_ids"], sample["labels"]
    spans = _image_spans(input_ids, image_token_id, sample["image_grid_thw"], merge)
    targets = _target_tokens(stage, label, image_size, spans, target)
    if not targets:
        return None
    queries = [
        i - 1
        for i in range(1, len(labels))
        if int(labels[i]) >= 0 and _DIGIT.search(tokenizer.decode([int(labels[i])]))
    ][:max_queries]
    if not queries:
        return None
    mask = torch.zeros(len(input_ids), dtype=torch.bool)
    mask[targets] = True
    return mask, torch.tensor(queries, dtype=torch.long)


def pointer_loss(attentions, mask, queries, cfg: PointerLoss):
    """``(loss, accuracy)``: mean ``-log`` attention mass on the targets at the query positions of the
    supervised head, and how often the token that head attends to most is a target.

    ``attentions``: the model's per-layer ``(batch, heads, T, T)`` weights; ``mask`` ``(batch, T)``
    bool (all False for a sample without targets); ``queries`` ``(batch, Q)`` positions, -1 padded.
    """
    import torch

    weights = attentions[cfg.layer][:, cfg.head]  # (batch, T, T)
    valid = queries >= 0
    if not bool(valid.any()):
        return weights.sum() * 0.0, None
    rows = torch.gather(weights, 1, queries.clamp(min=0)[..., None].expand(-1, -1, weights.shape[-1]))
    mass = (rows * mask[:, None, :].to(rows.dtype)).sum(-1)  # (batch, Q)
    loss = -torch.log(mass[valid] + 1e-6).mean()
    hit = (rows.masked_fill(~mask[:, None, :], -1.0).amax(-1) >= rows.amax(-1))[valid]
    return loss, float(hit.float().mean())
