"""Vision-only pretraining: every merged image token learns to say where it is (and what colour is under
it), before the language model is trained. ``python -m lab.vision_pretrain``.

Why: ``lab.probe`` found that a small model trained from scratch never carries a token's position
strongly enough for the language model to read it out as coordinates (``lab/LOG.md``, "Does the
model use its image?"). This
step trains only the vision tower and the merger, with three linear heads on the merged tokens (the
language model's image embeddings): the token's row and column in the merged grid and the
synthetic-square colour at its centre (``finetune.synthetic.SHAPES``; 0 = none of them, so real
images only teach position). The heads are thrown away; the output is a full checkpoint folder
(written beside, then renamed into place) that ``unilm-nav tune`` starts from.

``--objective code`` (the default model's recipe) asks more: the token itself must *be* a fixed
code (one-hot row, column and colour class, and the mean colours of its 2 x 2 sub-cells, at a fixed
scale) with its other dimensions kept small. The heads objective let the position stay a faint,
ill-conditioned direction (the linear heads scale it up), which the language model's normalisation
then drowns; the code objective makes position the token's largest component. Train the language
model on top with the vision tower frozen (``unilm-nav tune --freeze-vision``): tuned jointly, the
code is lost again (``lab/LOG.md``, "What fixed the readout: write the code into the token, then
freeze it").

``--objective palette`` (``build-default --vision-objective palette``) is the code with its colour
block replaced: instead of the one-hot synthetic-square colour (which is 0 on every MuJoCo image,
so what a model learned on squares, "the word red finds the red-class dimension", cannot carry
over to a scene), the
token carries, per named colour of the scene palette (``data_gen.scenes.parts.PALETTE``: the
names prompts use, "the *blue* mug"), the square root of the fraction of its pixels of that colour.
A pixel's colour is the palette entry it is closest to after the best brightness scaling (rendered
colours keep their chromaticity and lose brightness to shading), so the histogram is computed from
the pixels alone, on synthetic and MuJoCo images alike: the same word finds the same dimension in
both. The square root lifts small objects (a mug covering a fifth of a token gives 0.45, not 0.2).

``--objective digits`` is the palette code with its position block in the answer's own units: the
row block says which tenths of the image height the token covers (the share of its extent in each,
so the first digit of a 0-1000 y), the column block the same for x, in place of the one-hot grid
row and column. Why: a grid column is not a digit. A 320-px-wide image has 10 token columns and
column j is x digit j, but a Stretch view (240 px wide) has 7 or 8, so with grid one-hots the
language model must learn a different column-to-digit map per image shape; in tenths, one map
(the identity) serves every shape. (Its effect has not been measured apart: what stopped the
readout in ``lab/LOG.md``, "Where the readout is learned", was the palette block's scale,
``palette_scale``.) The vision
tower can produce it: Qwen3-VL interpolates its position table to each image's grid, so the
normalised position is what its position embedding already says.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

OBJECTIVES = ("heads", "code", "palette", "digits")
CODED_OBJECTIVES = ("code", "palette", "digits")  # the token itself is the code (no heads)
PALETTE_OBJECTIVES = ("palette", "digits")  # the colour block is the palette histogram
DIGIT_BINS = 10  # tenths of the image side: the first digit of a 0-1000 answer
GRID_CLASSES = 64  # rows / columns of the merged grid a head can name (a 2048 x 2048 image at 32 px)


@dataclass(frozen=True)
class VisionPretrainConfig:
    model: str
    data: str
    out: str
    steps: int = 200
    batch_size: int = 16
    lr: float = 1e-3
    records: int = 1024  # images spread evenly over the train split (the first image of each record)
    seed: int = 0
    # "heads": linear heads classify row, column and colour (the code may stay faint and
    # ill-conditioned: the heads can scale up any direction). "code": the token itself must equal a
    # fixed one-hot code of its row, column and colour at ``code_scale`` in its first dimensions,
    # and the other dimensions are pulled towards zero (weight ``free_weight``), so the position is
    # the token's largest component, which is what the language model's normalisation keeps.
    objective: str = "heads"  # or "code", "palette", "digits" (module docstring)
    code_scale: float = 4.0
    free_weight: float = 0.1
    # More record folders whose train images it also learns from, the same number from each folder
    # (``records`` split evenly), so the images the language model will read the code on are among
    # them: a code tower pretrained on MuJoCo images alone was found wrong on synthetic squares
    # (lab/LOG.md, "Where the readout is learned").
    more_data: tuple[str, ...] = ()
    # the palette block's scale (None: ``code_scale``): how loud the colour is beside the position
    palette_scale: float | None = None

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        if self.steps < 1 or self.batch_size < 1 or self.records < 1:
            raise ValueError(
                f"steps, batch_size and records must be >= 1, got {self.steps}, "
                f"{self.batch_size}, {self.records}"
            )


def token_targets(image, rows: int, cols: int):
    """``(row, col, colour)`` per merged token in raster order: the colour class is 1 + the index of
    the ``SHAPES`` colour at the token's centre pixel, 0 when it is none of them."""
    import numpy as np
    from unilm_nav.finetune.synthetic import SHAPES

    colours = np.array([rgb for _, rgb in SHAPES])
    height, width = image.shape[:2]
    out = []
    for r in range(rows):
        for c in range(cols):
            pixel = image[
                min(height - 1, int((r + 0.5) * height / rows)), min(width - 1, int((c + 0.5) * width / cols))
            ]
            match = np.flatnonzero((colours == pixel[:3]).all(1))
            out.append((r, c, int(match[0]) + 1 if len(match) else 0))
    return out


CODE_GRID = 16  # rows / columns the "code" objective names one-hot (512 px at 32 px per token)
SUB_CELLS = 2  # the code also carries the mean colour of each of 2 x 2 sub-cells of a token


def palette_names() -> tuple[str, ...]:
    """The named colours of the scene palette, in the order of the palette code's dimensions."""
    from unilm_nav.data_gen.scenes.parts import PALETTE

    return tuple(PALETTE)


def colour_block_width(objective: str = "code") -> int:
    """Width of the code's colour block: one-hot synthetic colour class, or the palette histogram."""
    from unilm_nav.finetune.synthetic import SHAPES

    return len(palette_names()) if objective in PALETTE_OBJECTIVES else len(SHAPES) + 1


def code_width(objective: str = "code") -> int:
    """Dimensions the code objectives set: row, column, colour block, sub-cell mean colours."""
    return 2 * CODE_GRID + colour_block_width(objective) + 3 * SUB_CELLS * SUB_CELLS


def digit_shares(cells: int):
    """``(cells, DIGIT_BINS)``: the share of each of ``cells`` equal tokens along an image side that
    falls in each tenth of the side (rows sum to 1): the ``digits`` objective's position block."""
    import numpy as np

    token = np.arange(cells + 1) / cells
    tenth = np.arange(DIGIT_BINS + 1) / DIGIT_BINS
    overlap = np.minimum(token[1:, None], tenth[None, 1:]) - np.maximum(token[:-1, None], tenth[None, :-1])
    return (np.clip(overlap, 0.0, None) * cells).astype(np.float32)


def token_digit_positions(rows: int, cols: int):
    """``(rows * cols, 2, DIGIT_BINS)`` in raster order: the y then x ``digit_shares`` of every token."""
    import numpy as np

    y, x = digit_shares(rows), digit_shares(cols)
    return np.stack([np.repeat(y, cols, axis=0), np.tile(x, (rows, 1))], axis=1)


def pixel_palette_index(image):
    """Per pixel, the index of the palette colour closest to it after the best brightness scaling
    (the scale clipped to [0.3, 1.3], so a dark pixel stays black rather than a dim white; a small
    penalty on the scale's distance from 1 breaks near-ties, so pure black is black, not charcoal)."""
    import numpy as np
    from unilm_nav.data_gen.scenes.parts import PALETTE

    palette = np.array(list(PALETTE.values()), np.float32)  # (P, 3)
    rgb = image[..., :3].reshape(-1, 3).astype(np.float32) / 255.0
    scale = np.clip(rgb @ palette.T / (palette * palette).sum(1), 0.3, 1.3)  # (N, P)
    residual = ((rgb[:, None, :] - scale[..., None] * palette[None]) ** 2).sum(-1) + 0.002 * (
        scale - 1.0
    ) ** 2
    return residual.argmin(1).reshape(image.shape[:2])


def token_palette(image, rows: int, cols: int):
    """``(rows * cols, len(palette))``: per merged token (raster order), the square root of the
    fraction of its pixels nearest each palette colour (``pixel_palette_index``)."""
    import numpy as np

    index = pixel_palette_index(image)
    height, width = index.shape
    r_edges = np.linspace(0, height, rows + 1).round().astype(int)
    c_edges = np.linspace(0, width, cols + 1).round().astype(int)
    size = len(palette_names())
    out = np.zeros((rows * cols, size), np.float32)
    for i in range(rows):
        for j in range(cols):
            block = index[
                r_edges[i] : max(r_edges[i + 1], r_edges[i] + 1),
                c_edges[j] : max(c_edges[j + 1], c_edges[j] + 1),
            ]
            out[i * cols + j] = np.sqrt(np.bincount(block.ravel(), minlength=size) / block.size)
    return out


def token_colours(image, rows: int, cols: int):
    """Mean RGB in [-1, 1] of each of the ``SUB_CELLS`` x ``SUB_CELLS`` sub-cells of every merged
    token, raster order, ``(rows * cols, 3 * SUB_CELLS ** 2)``: what real images (no synthetic
    colours) give the code besides position: where in the token the colours are."""
    import numpy as np

    height, width = image.shape[:2]
    r_edges = np.linspace(0, height, rows * SUB_CELLS + 1).round().astype(int)
    c_edges = np.linspace(0, width, cols * SUB_CELLS + 1).round().astype(int)
    rgb = image[..., :3].astype(np.float32) / 127.5 - 1.0
    cells = np.zeros((rows * SUB_CELLS, cols * SUB_CELLS, 3), np.float32)
    for i in range(rows * SUB_CELLS):
        for j in range(cols * SUB_CELLS):
            block = rgb[
                r_edges[i] : max(r_edges[i + 1], r_edges[i] + 1),
                c_edges[j] : max(c_edges[j + 1], c_edges[j] + 1),
            ]
            cells[i, j] = block.reshape(-1, 3).mean(0)
    cells = cells.reshape(rows, SUB_CELLS, cols, SUB_CELLS, 3).transpose(0, 2, 1, 3, 4)
    return cells.reshape(rows * cols, 3 * SUB_CELLS * SUB_CELLS)


def code_targets(
    targets,
    width: int,
    scale: float,
    colours=None,
    palette=None,
    positions=None,
    palette_scale: float | None = None,
):
    """The code objectives' target per token: one-hot row and column (clipped to ``CODE_GRID``; or
    ``positions``, ``token_digit_positions`` rows, if given: the y and x tenths in the first
    ``DIGIT_BINS`` of each block), the colour block (the one-hot colour class, or ``palette``:
    ``token_palette`` rows, if given), then the sub-cell colours (``token_colours``, if given), all
    times ``scale`` (the palette times ``palette_scale`` if given), in the first ``code_width()``
    dimensions; zero elsewhere."""
    import torch
    from unilm_nav.finetune.synthetic import SHAPES

    code = torch.zeros(len(targets), width)
    block = len(SHAPES) + 1 if palette is None else palette.shape[1]
    if colours is not None:
        start = 2 * CODE_GRID + block
        code[:, start : start + colours.shape[1]] = scale * torch.as_tensor(colours, dtype=torch.float32)
    index = torch.arange(len(targets))
    if positions is None:
        code[index, targets[:, 0].clamp(max=CODE_GRID - 1)] = scale
        code[index, CODE_GRID + targets[:, 1].clamp(max=CODE_GRID - 1)] = scale
    else:
        positions = torch.as_tensor(positions, dtype=torch.float32)
        code[:, :DIGIT_BINS] = scale * positions[:, 0]
        code[:, CODE_GRID : CODE_GRID + DIGIT_BINS] = scale * positions[:, 1]
    if palette is None:
        code[index, 2 * CODE_GRID + targets[:, 2]] = scale
    else:
        loud = scale if palette_scale is None else palette_scale
        code[:, 2 * CODE_GRID : 2 * CODE_GRID + block] = loud * torch.as_tensor(palette, dtype=torch.float32)
    return code


def pretraining_images(cfg: VisionPretrainConfig) -> list:
    """The first image of ``cfg.records`` train records, the same number from ``cfg.data`` and
    each of ``cfg.more_data``, spread evenly over each folder's split."""
    import numpy as np
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.samples import record_text

    folders = (cfg.data, *cfg.more_data)
    images = []
    for k, folder in enumerate(folders):
        rows = load_split(folder, "train")
        share = max(1, cfg.records // len(folders) + (k < cfg.records % len(folders)))
        # spread over the split (shards of several robots come one after the other)
        picks = np.unique(np.linspace(0, len(rows) - 1, min(len(rows), share)).round().astype(int))
        images += [record_text(rows[int(i)]).images[0] for i in picks]
    return images


def run(cfg: VisionPretrainConfig) -> dict:
    """Train the vision tower and merger of ``cfg.model`` (module docstring); returns the last step's
    loss and head accuracies, and the first step's under ``"first"``."""
    import numpy as np
    import torch
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.engine_view import load_processor
    from unilm_nav.finetune.model import load_base_model
    from unilm_nav.finetune.synthetic import SHAPES

    checkpoint = resolve_checkpoint(cfg.model)
    processor = load_processor(checkpoint)
    model = load_base_model(checkpoint, "float32")
    images = pretraining_images(cfg)
    torch.manual_seed(cfg.seed)
    vision, width = model.model.visual, model.config.text_config.hidden_size
    coded = cfg.objective in CODED_OBJECTIVES
    if coded and width < code_width(cfg.objective):
        raise ValueError(
            f"{cfg.model}: the {cfg.objective} objective needs image tokens at least "
            f"{code_width(cfg.objective)} wide, this model's are {width}"
        )
    heads = torch.nn.ModuleDict()  # the "code" objective reads the token itself: no heads
    if cfg.objective == "heads":
        heads.update(
            {
                "row": torch.nn.Linear(width, GRID_CLASSES),
                "col": torch.nn.Linear(width, GRID_CLASSES),
                "colour": torch.nn.Linear(width, len(SHAPES) + 1),
            }
        )
    optimiser = torch.optim.AdamW(
        list(vision.parameters()) + list(heads.parameters()), lr=cfg.lr, weight_decay=0.01
    )
    merge = getattr(processor.image_processor, "merge_size", 2)
    last: dict = {}
    first: dict = {}
    palettes: dict = {}  # (image, rows, cols) -> token_palette, computed once per image
    with torch.enable_grad():
        for step in range(cfg.steps):
            picked = np.random.default_rng([cfg.seed, step]).choice(
                len(images), min(cfg.batch_size, len(images)), replace=False
            )
            batch = processor.image_processor(images=[images[i] for i in picked], return_tensors="pt")
            tokens = vision(batch["pixel_values"], grid_thw=batch["image_grid_thw"]).pooler_output
            targets, colours, palette, positions = [], [], [], []
            for i, (_, h, w) in zip(picked, batch["image_grid_thw"].tolist()):
                targets += token_targets(images[i], h // merge, w // merge)
                colours.append(token_colours(images[i], h // merge, w // merge))
                if cfg.objective == "digits":
                    positions.append(token_digit_positions(h // merge, w // merge))
                if cfg.objective in PALETTE_OBJECTIVES:
                    key = (int(i), h // merge, w // merge)
                    if key not in palettes:
                        palettes[key] = token_palette(images[i], h // merge, w // merge)
                    palette.append(palettes[key])
            targets = torch.tensor(targets)
            if coded:
                used, block = code_width(cfg.objective), colour_block_width(cfg.objective)
                code = code_targets(
                    targets,
                    width,
                    cfg.code_scale,
                    np.concatenate(colours),
                    np.concatenate(palette) if palette else None,
                    np.concatenate(positions) if positions else None,
                    cfg.palette_scale,
                )
                loss = (
                    torch.nn.functional.mse_loss(tokens[:, :used], code[:, :used])
                    + cfg.free_weight * tokens[:, used:].pow(2).mean()
                )
                logits = {
                    "row": tokens[:, :CODE_GRID],
                    "col": tokens[:, CODE_GRID : 2 * CODE_GRID],
                    "colour": tokens[:, 2 * CODE_GRID : 2 * CODE_GRID + block],
                }
                if palette:  # the dominant palette colour of the token is its "colour class"
                    targets[:, 2] = code[:, 2 * CODE_GRID : 2 * CODE_GRID + block].argmax(1)
                if (
                    positions
                ):  # "row" / "col": tenths, and a tie (a token covering 3 tenths whole) is right either way
                    logits["row"], logits["col"] = (
                        tokens[:, :DIGIT_BINS],
                        tokens[:, CODE_GRID : CODE_GRID + DIGIT_BINS],
                    )
                    for j, block in enumerate(
                        (code[:, :DIGIT_BINS], code[:, CODE_GRID : CODE_GRID + DIGIT_BINS])
                    ):
                        chosen = block.gather(1, logits[("row", "col")[j]].argmax(1, keepdim=True))[:, 0]
                        targets[:, j] = torch.where(
                            chosen >= block.amax(1) - 1e-4, logits[("row", "col")[j]].argmax(1), -1
                        )
            else:
                logits = {name: head(tokens) for name, head in heads.items()}
                loss = sum(
                    torch.nn.functional.cross_entropy(logits[name], targets[:, j])
                    for j, name in enumerate(("row", "col", "colour"))
                )
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            last = {
                "step": step + 1,
                "loss": float(loss.detach()),
                **{
                    f"{name}_accuracy": float((logits[name].argmax(1) == targets[:, j]).float().mean())
                    for j, name in enumerate(("row", "col", "colour"))
                },
            }
            first = first or dict(last)
    last["first"] = first
    out = Path(cfg.out)
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(checkpoint.path, partial)
    model.save_pretrained(partial, safe_serialization=True)
    (partial / "vision_pretrain.json").write_text(
        json.dumps({"config": asdict(cfg), "last": last}, indent=2) + "\n"
    )
    shutil.rmtree(out, ignore_errors=True)
    partial.rename(out)
    return last


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lab.vision_pretrain", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--model", required=True)
    parser.add_argument(
        "--data",
        required=True,
        nargs="+",
        help="record folders whose train images it learns from (several: the same number from each)",
    )
    parser.add_argument("--out", required=True, help="the checkpoint folder to write")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--records", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objective", choices=OBJECTIVES, default="heads")
    parser.add_argument("--code-scale", type=float, default=4.0)
    parser.add_argument("--free-weight", type=float, default=0.1)
    parser.add_argument(
        "--palette-scale", type=float, default=None, help="the palette block's scale (default: --code-scale)"
    )
    args = parser.parse_args(argv)
    last = run(
        VisionPretrainConfig(
            args.model,
            args.data[0],
            args.out,
            args.steps,
            args.batch_size,
            args.lr,
            args.records,
            args.seed,
            args.objective,
            args.code_scale,
            args.free_weight,
            tuple(args.data[1:]),
            args.palette_scale,
        )
    )
    print(f"vision pretraining: {json.dumps(last)} -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
