"""Reading the embedded model's pointer head: where one supervised attention head looks.

lab's pointer loss (``lab/pointer_loss.py``, an auxiliary loss of the tuning kit) trains one
text-attention head to look at the target's image tokens at the positions that predict an answer's
first coordinate digit (and, for view selection, at the chosen view's tokens where the view ID is
predicted). These functions read that head after a batch has been
generated: one forward pass over prompt and answer with attention weights, then the
attention-weighted centre of the 3 x 3 cells around the most-attended image token (a point in the
resized image), or the image holding the most attention mass (a view). The backends that use them
are ``transformers_pointer.py``'s; the head is named by the checkpoint (``unilm_nav.json``'s
``pointer_head`` or its ``tune_config.json``). Only single-image grounding answers (affordance, zoom,
refinement) and multi-image view-selection answers are read: those are what the head was trained on.
How much the readout helps the embedded models is measured in lab/LOG.md, "Reading the pointer head:
`--backend transformers-pointer`" (views: "The view from the pointer head").
"""

from __future__ import annotations

from dataclasses import dataclass

READOUT_STAGES = ("affordance", "affordance_zoom", "refinement")
VIEW_READOUT_STAGES = ("view_selection",)  # read only by transformers-pointer-views
WINDOW = 1  # cells on each side of the most-attended one that the centre averages over (3 x 3)


@dataclass(frozen=True)
class PointerHead:
    """Text layer ``layer`` (negative counts from the last) and attention ``head`` of the pointer."""

    layer: int
    head: int


def pointer_head_of(metadata: dict, tune_record: dict | None) -> PointerHead | None:
    """The checkpoint's pointer head: ``unilm_nav.json``'s ``pointer_head``, else the tune run's
    ``model_metadata`` (what its auxiliary losses name for the exported model: lab's pointer loss names
    its head there), else an older run's ``pointer`` section when its loss was on (``weight > 0``),
    else ``None``."""
    recorded = (tune_record or {}).get("model_metadata") or {}
    for named in (metadata.get("pointer_head"), recorded.get("pointer_head")):
        if isinstance(named, dict) and "layer" in named and "head" in named:
            return PointerHead(int(named["layer"]), int(named["head"]))
    pointer = ((tune_record or {}).get("tune") or {}).get("pointer") or {}
    if float(pointer.get("weight", 0.0) or 0.0) > 0:
        return PointerHead(int(pointer.get("layer", -2)), int(pointer.get("head", 0)))
    return None


def pointer_head_in(path) -> PointerHead | None:
    """``pointer_head_of`` for the checkpoint folder ``path`` (its ``unilm_nav.json`` and
    ``tune_config.json``); a file that is not JSON is named in the error."""
    import json
    from pathlib import Path

    found = []
    for name in ("unilm_nav.json", "tune_config.json"):
        file = Path(path) / name
        try:
            found.append(json.loads(file.read_text()) if file.exists() else {})
        except json.JSONDecodeError as error:
            raise ValueError(f"{file} is not valid JSON: {error}") from None
    return pointer_head_of(*found)


def attention_point(weights, rows: int, cols: int, width: float, height: float) -> tuple[float, float]:
    """``(u, v)`` pixels of a ``width`` x ``height`` image: the attention-weighted centre of the cells
    within ``WINDOW`` of the most-attended one, on a ``rows`` x ``cols`` raster-order token grid.

    Why a local centre and not the argmax cell's centre: an object covers a few tokens and a cell's
    centre often misses it; the head's mass on the neighbouring cells says which side it is on.
    """
    import numpy as np

    grid = np.asarray(weights, dtype=np.float64).reshape(rows, cols)
    grid = np.where(np.isfinite(grid) & (grid > 0), grid, 0.0)
    row, col = divmod(int(np.argmax(grid)), cols)
    r0, r1, c0, c1 = (
        max(0, row - WINDOW),
        min(rows, row + WINDOW + 1),
        max(0, col - WINDOW),
        min(cols, col + WINDOW + 1),
    )
    window = grid[r0:r1, c0:c1]
    total = float(window.sum())
    if total <= 0.0:
        return (col + 0.5) * width / cols, (row + 0.5) * height / rows
    centre_col = float((window.sum(0) * (np.arange(c0, c1) + 0.5)).sum() / total)
    centre_row = float((window.sum(1) * (np.arange(r0, r1) + 0.5)).sum() / total)
    return centre_col * width / cols, centre_row * height / rows


def begins_a_number(before: str) -> bool:
    """Whether a digit written after the text ``before`` starts (or continues) a number rather than
    belonging to a key such as ``point_2d`` (``before`` ends in a letter or ``_``)."""
    return not (before and (before[-1].isalpha() or before[-1] == "_"))


def first_coordinate_digit(tokens, previous: int, decode) -> int | None:
    """Index in ``tokens`` (a completion) of the first digit that starts a number, or ``None``.

    A digit right after a letter or ``_`` belongs to a key (``point_2d``), not to a coordinate.
    ``previous`` is the token before the completion (the prompt's last), ``decode`` ids -> text.
    """
    before = decode([previous])
    for index, token in enumerate(tokens):
        text = decode([token])
        if text[:1].isdigit() and begins_a_number(before):
            return index
        before = text
    return None


def read_pointer(
    model,
    inputs,
    sequences,
    prompt_len: int,
    rows: dict[int, tuple[int, int]],
    head: PointerHead,
    image_token_id: int,
    merge: int,
    decode,
) -> dict[int, tuple[float, float]]:
    """``{row: (u, v)}`` in pixels of the *resized* image, for the batch ``rows`` (``{row: (resized
    width, resized height)}``) whose completion has a coordinate digit: one forward pass over prompt
    + completion that returns the pointer head's attention.

    ``inputs``: the processor's batch (left padded); ``sequences``: ``generate``'s output ids.
    """
    return read_heads(model, inputs, sequences, prompt_len, rows, (), head, image_token_id, merge, decode)[0]


def read_heads(
    model,
    inputs,
    sequences,
    prompt_len: int,
    rows: dict[int, tuple[int, int]],
    view_rows,
    head: PointerHead,
    image_token_id: int,
    merge: int,
    decode,
) -> tuple[dict[int, tuple[float, float]], dict[int, int]]:
    """``read_pointer``'s points for ``rows`` and, for the multi-image ``view_rows``, ``{row: view}``:
    the image on whose tokens the head puts the most attention where the completion's first number
    (the view ID) is predicted (``view_choice``). One forward pass for both."""
    if not rows and not view_rows:
        return {}, {}
    weights = _head_attention(model, inputs, sequences, prompt_len, head)
    points: dict[int, tuple[float, float]] = {}
    spans = image_token_spans(sequences, image_token_id, inputs["image_grid_thw"].tolist(), merge)
    for row, (width, height) in rows.items():
        query = _first_number_query(sequences, row, prompt_len, decode)
        if query is None or row not in spans or len(spans[row]) != 1:
            continue
        positions, (cell_rows, cell_cols) = spans[row][0]
        attention = weights[row, head.head, query, positions].float().cpu().numpy()
        points[row] = attention_point(attention, cell_rows, cell_cols, width, height)
    views: dict[int, int] = {}
    for row in view_rows:
        query = _first_number_query(sequences, row, prompt_len, decode)
        if query is None or len(spans.get(row, ())) < 2:
            continue
        views[row] = view_choice(
            [float(weights[row, head.head, query, positions].float().sum()) for positions, _ in spans[row]]
        )
    return points, views


def view_choice(masses) -> int:
    """The index of the image holding the most attention mass (the first of equals).

    Why: lab's pointer loss supervises the same head to put its attention on every token of the
    labelled view where the view ID is predicted; on held-out last-mile records the view it attends
    most was acceptable more often than the model's own digit, though on the benchmark the legs
    behind those views did worse (module docstring).
    """
    import math

    clean = [m if math.isfinite(m) else -math.inf for m in masses]
    return max(range(len(clean)), key=lambda i: (clean[i], -i))


def _first_number_query(sequences, row: int, prompt_len: int, decode) -> int | None:
    """The position whose logits predict the completion's first number-starting digit, or ``None``."""
    index = first_coordinate_digit(
        sequences[row, prompt_len:].tolist(), int(sequences[row, prompt_len - 1]), decode
    )
    return None if index is None else prompt_len + index - 1


def _head_attention(model, inputs, sequences, prompt_len: int, head: PointerHead):
    """The head's layer's attention weights ``(batch, heads, T, T)`` over prompt + completion."""
    import torch

    completion = sequences.shape[1] - prompt_len
    batch = dict(inputs.items())
    batch["input_ids"] = sequences
    mask = inputs["attention_mask"]
    batch["attention_mask"] = torch.cat([mask, mask.new_ones((sequences.shape[0], completion))], 1)
    if "mm_token_type_ids" in batch:
        types = inputs["mm_token_type_ids"]
        batch["mm_token_type_ids"] = torch.cat([types, types.new_zeros((types.shape[0], completion))], 1)
    with torch.no_grad():
        out = model(**batch, output_attentions=True)
    return out.attentions[head.layer % len(out.attentions)]


def image_token_spans(sequences, image_token_id: int, grids, merge: int) -> dict:
    """``{row: [(image token positions, (cell rows, cell cols)), ...]}``, one entry per image of the
    row in prompt order, for the rows whose image tokens the grids account for exactly (single
    frames: ``t`` = 1); ``grids`` is the batch's ``image_grid_thw``, whose images follow row order."""
    out, image = {}, 0
    for row in range(sequences.shape[0]):
        positions = (sequences[row] == image_token_id).nonzero()[:, 0]
        mine, start, frames = [], 0, True
        while start < int(positions.numel()) and image < len(grids):
            t, h, w = grids[image]
            rows, cols = h // merge, w // merge
            mine.append((positions[start : start + t * rows * cols], (rows, cols)))
            frames = frames and t == 1
            start += t * rows * cols
            image += 1
        if mine and frames and start == int(positions.numel()):
            out[row] = mine
    return out


def single_image_tokens(sequences, image_token_id: int, grids, merge: int) -> dict:
    """``{row: (image token positions, (cell rows, cell cols))}`` for the rows holding exactly one image."""
    return {
        row: spans[0]
        for row, spans in image_token_spans(sequences, image_token_id, grids, merge).items()
        if len(spans) == 1
    }


__all__ = [
    "READOUT_STAGES",
    "VIEW_READOUT_STAGES",
    "PointerHead",
    "attention_point",
    "begins_a_number",
    "first_coordinate_digit",
    "image_token_spans",
    "pointer_head_in",
    "pointer_head_of",
    "read_heads",
    "read_pointer",
    "single_image_tokens",
    "view_choice",
]
