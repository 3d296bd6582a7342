"""How far does the colour word alone find the object? ``python -m lab.colour_probe
--model M --data D``.

Why: the palette code (``vision_pretrain --objective palette``) gives every image token one
dimension per named scene colour. If "pick up the *blue* mug" could be answered by taking the token
whose "blue" dimension is largest, then finding the object is a lookup the language model only has
to learn, and the figure below is how much a language model that learned it perfectly would get
from the colour word. On held-out pick records whose object's colour word is a palette name, it
reports how often the token with the largest value of that colour is the labelled pixel's token:

- **pixels**: the palette histogram computed from the pixels (``token_palette``: the target the
  vision tower is trained towards);
- **vision tower**: the same dimension of the model's own merged image tokens (only for a model
  whose ``vision_pretrain.json`` says ``palette``): what the language model actually gets;
- **chance**: the mean of 1 / tokens per image.

And, where the labels carry a region box (data_gen's do), the ceiling that the token grid itself
sets on a pointer: how often the centre of the labelled pixel's token, and the centre of its
quarter of that token (the vision code's sub-cell), lies in the region box. A pointer that picked
the right token every time but could not place a point inside it would hit no more often.

Compare with ``lab.probe``'s pointer-head attention on the target: far below the vision
tower's figure means the language model has not learned the lookup.
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

_PICK_WORD = re.compile(r"pick up the (\w+) ")


@dataclass(frozen=True)
class ColourProbeReport:
    records: int  # pick records whose colour word is a palette name
    pixels: float
    vision_tower: float | None  # None: the model's vision tower was not trained on the palette code
    chance: float
    skipped: int  # pick records whose first word is not a palette colour
    region_records: int = 0  # of ``records``, those whose label has a region box
    token_centre_in_region: float | None = None  # None: no region boxes
    subcell_centre_in_region: float | None = None


def centre_in_box(pixel, size: tuple[int, int], grid: tuple[int, int], box) -> bool:
    """Whether the centre of the ``grid`` (rows, cols) cell holding ``pixel`` lies in ``box``
    (inclusive ``x0, y0, x1, y1`` pixels of an image of ``size`` (width, height))."""
    (u, v), (width, height), (rows, cols) = pixel, size, grid
    col, row = min(cols - 1, int(u / width * cols)), min(rows - 1, int(v / height * rows))
    x, y = (col + 0.5) * width / cols, (row + 0.5) * height / rows
    return box[0] <= x <= box[2] and box[1] <= y <= box[3]


def pick_colour(row) -> int | None:
    """The palette index of a pick record's colour word ("pick up the *blue* mug"), or ``None``
    (another stage or task, or a colour word that is not a palette name)."""
    from lab.vision_pretrain import palette_names

    if row.get("stage") != "affordance" or row.get("task_kind") != "pick":
        return None
    word = _PICK_WORD.search(row["prompt"])
    names = palette_names()
    return names.index(word.group(1)) if word is not None and word.group(1) in names else None


def _palette_model(path: Path) -> bool:
    from lab.vision_pretrain import PALETTE_OBJECTIVES

    report = path / "vision_pretrain.json"
    return report.exists() and json.loads(report.read_text())["config"].get("objective") in PALETTE_OBJECTIVES


def run(model: str, data: str, split: str = "val", records: int = 200) -> ColourProbeReport:
    import numpy as np
    import torch
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.engine_view import load_processor
    from unilm_nav.finetune.model import load_base_model
    from unilm_nav.finetune.samples import label_of, record_text

    from lab.vision_pretrain import CODE_GRID, token_palette

    checkpoint = resolve_checkpoint(model)
    processor = load_processor(checkpoint)
    merge = getattr(processor.image_processor, "merge_size", 2)
    vision = (
        load_base_model(checkpoint, "float32").model.visual if _palette_model(Path(checkpoint.path)) else None
    )
    picks = [r for r in load_split(data, split) if r["stage"] == "affordance" and r["task_kind"] == "pick"]
    hits_pixels = hits_vision = used = skipped = 0
    in_region = {1: 0, 2: 0}  # cell subdivision: the token, its quarter
    boxed = 0
    chance = 0.0
    for row in picks:
        if used == records:
            break
        colour = pick_colour(row)
        if colour is None:
            skipped += 1
            continue
        image = np.asarray(record_text(row).images[0])
        batch = processor.image_processor(images=[image], return_tensors="pt")
        _, h, w = batch["image_grid_thw"][0].tolist()
        rows, cols = h // merge, w // merge
        u, v = (float(c) for c in label_of(row)["pixel"])  # as the pointer supervision reads it
        height, width = image.shape[:2]
        target = min(rows - 1, int(v / height * rows)) * cols + min(cols - 1, int(u / width * cols))
        hits_pixels += int(token_palette(image, rows, cols)[:, colour].argmax()) == target
        if vision is not None:
            with torch.no_grad():
                tokens = vision(batch["pixel_values"], grid_thw=batch["image_grid_thw"]).pooler_output
            hits_vision += int(tokens[:, 2 * CODE_GRID + colour].argmax()) == target
        chance += 1.0 / (rows * cols)
        box = label_of(row).get("region_bbox")
        if box is not None:
            boxed += 1
            for sub in in_region:
                in_region[sub] += centre_in_box((u, v), (width, height), (rows * sub, cols * sub), box)
        used += 1
    if not used:
        raise ValueError(f"{data} ({split}): no pick affordance record names a palette colour")
    return ColourProbeReport(
        used,
        hits_pixels / used,
        hits_vision / used if vision is not None else None,
        chance / used,
        skipped,
        boxed,
        in_region[1] / boxed if boxed else None,
        in_region[2] / boxed if boxed else None,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.colour_probe", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model", required=True, help="checkpoint (its processor; its vision tower if palette)"
    )
    parser.add_argument("--data", required=True, help="record shards (data_gen)")
    parser.add_argument("--split", default="val")
    parser.add_argument("--records", type=int, default=200)
    parser.add_argument("--out", help="write the report as JSON here")
    args = parser.parse_args(argv)
    report = run(args.model, args.data, args.split, args.records)
    vision = "n/a (not a palette model)" if report.vision_tower is None else f"{report.vision_tower:.3f}"
    print(
        f"colour word -> token on {report.records} {args.split} pick records: pixels {report.pixels:.3f}, "
        f"vision tower {vision}, chance {report.chance:.3f} ({report.skipped} without a palette colour word)"
    )
    if report.region_records:
        print(
            f"the labelled pixel's token centre in the region box, {report.region_records} records: "
            f"{report.token_centre_in_region:.3f}; its quarter's centre {report.subcell_centre_in_region:.3f}"
        )
    if args.out:
        Path(args.out).write_text(json.dumps(asdict(report), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
