"""Vision-only pretraining: every merged image token learns to say where it is (and what colour is under
it), before the language model is trained. ``python -m unilm_nav.finetune.vision_pretrain``.

Why: ``finetune.probe`` found that a small model trained from scratch never carries a token's position
strongly enough for the language model to read it out as coordinates (``docs/finetune.md``). This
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
code is lost again (``docs/finetune.md``).
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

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
    objective: str = "heads"
    code_scale: float = 4.0
    free_weight: float = 0.1

    def __post_init__(self) -> None:
        if self.objective not in ("heads", "code"):
            raise ValueError(f"objective must be 'heads' or 'code', got {self.objective!r}")
        if self.steps < 1 or self.batch_size < 1 or self.records < 1:
            raise ValueError(f"steps, batch_size and records must be >= 1, got {self.steps}, "
                             f"{self.batch_size}, {self.records}")


def token_targets(image, rows: int, cols: int):
    """``(row, col, colour)`` per merged token in raster order: the colour class is 1 + the index of
    the ``SHAPES`` colour at the token's centre pixel, 0 when it is none of them."""
    import numpy as np

    from .synthetic import SHAPES

    colours = np.array([rgb for _, rgb in SHAPES])
    height, width = image.shape[:2]
    out = []
    for r in range(rows):
        for c in range(cols):
            pixel = image[min(height - 1, int((r + 0.5) * height / rows)), min(width - 1, int((c + 0.5) * width / cols))]
            match = np.flatnonzero((colours == pixel[:3]).all(1))
            out.append((r, c, int(match[0]) + 1 if len(match) else 0))
    return out


CODE_GRID = 16  # rows / columns the "code" objective names one-hot (512 px at 32 px per token)
SUB_CELLS = 2  # the code also carries the mean colour of each of 2 x 2 sub-cells of a token


def code_width() -> int:
    """Dimensions the "code" objective sets: row, column, colour class, sub-cell mean colours."""
    from .synthetic import SHAPES

    return 2 * CODE_GRID + len(SHAPES) + 1 + 3 * SUB_CELLS * SUB_CELLS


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
            block = rgb[r_edges[i]:max(r_edges[i + 1], r_edges[i] + 1), c_edges[j]:max(c_edges[j + 1], c_edges[j] + 1)]
            cells[i, j] = block.reshape(-1, 3).mean(0)
    cells = cells.reshape(rows, SUB_CELLS, cols, SUB_CELLS, 3).transpose(0, 2, 1, 3, 4)
    return cells.reshape(rows * cols, 3 * SUB_CELLS * SUB_CELLS)


def code_targets(targets, width: int, scale: float, colours=None):
    """The "code" objective's target per token: one-hot row, column (clipped to ``CODE_GRID``) and
    colour class, then the sub-cell colours (``token_colours``, if given), times ``scale``, in the
    first ``code_width()`` dimensions; zero elsewhere."""
    import torch

    from .synthetic import SHAPES

    code = torch.zeros(len(targets), width)
    if colours is not None:
        start = 2 * CODE_GRID + len(SHAPES) + 1
        code[:, start:start + colours.shape[1]] = scale * torch.as_tensor(colours, dtype=torch.float32)
    index = torch.arange(len(targets))
    code[index, targets[:, 0].clamp(max=CODE_GRID - 1)] = scale
    code[index, CODE_GRID + targets[:, 1].clamp(max=CODE_GRID - 1)] = scale
    code[index, 2 * CODE_GRID + targets[:, 2]] = scale
    return code


def run(cfg: VisionPretrainConfig) -> dict:
    """Train the vision tower and merger of ``cfg.model`` (module docstring); returns the last step's
    loss and head accuracies, and the first step's under ``"first"``."""
    import numpy as np
    import torch
    from unilm_nav.checkpoints.resolve import resolve_checkpoint

    from .data import load_split
    from .engine_view import load_processor
    from .model import load_base_model
    from .samples import record_text
    from .synthetic import SHAPES

    checkpoint = resolve_checkpoint(cfg.model)
    processor = load_processor(checkpoint)
    model = load_base_model(checkpoint, "float32")
    rows = load_split(cfg.data, "train")
    # spread over the split (shards of several robots come one after the other)
    picks = np.unique(np.linspace(0, len(rows) - 1, min(len(rows), cfg.records)).round().astype(int))
    images = [record_text(rows[int(i)]).images[0] for i in picks]
    torch.manual_seed(cfg.seed)
    vision, width = model.model.visual, model.config.text_config.hidden_size
    if cfg.objective == "code" and width < code_width():
        raise ValueError(f"{cfg.model}: the code objective needs image tokens at least {code_width()} wide, "
                         f"this model's are {width}")
    heads = torch.nn.ModuleDict()  # the "code" objective reads the token itself: no heads
    if cfg.objective == "heads":
        heads.update({"row": torch.nn.Linear(width, GRID_CLASSES), "col": torch.nn.Linear(width, GRID_CLASSES),
                      "colour": torch.nn.Linear(width, len(SHAPES) + 1)})
    optimiser = torch.optim.AdamW(list(vision.parameters()) + list(heads.parameters()), lr=cfg.lr, weight_decay=0.01)
    merge = getattr(processor.image_processor, "merge_size", 2)
    last: dict = {}
    first: dict = {}
    with torch.enable_grad():
        for step in range(cfg.steps):
            picked = np.random.default_rng([cfg.seed, step]).choice(len(images), min(cfg.batch_size, len(images)),
                                                                     replace=False)
            batch = processor.image_processor(images=[images[i] for i in picked], return_tensors="pt")
            tokens = vision(batch["pixel_values"], grid_thw=batch["image_grid_thw"]).pooler_output
            targets, colours = [], []
            for i, (_, h, w) in zip(picked, batch["image_grid_thw"].tolist()):
                targets += token_targets(images[i], h // merge, w // merge)
                colours.append(token_colours(images[i], h // merge, w // merge))
            targets = torch.tensor(targets)
            if cfg.objective == "code":
                used = code_width()
                code = code_targets(targets, width, cfg.code_scale, np.concatenate(colours))
                loss = (torch.nn.functional.mse_loss(tokens[:, :used], code[:, :used])
                        + cfg.free_weight * tokens[:, used:].pow(2).mean())
                logits = {"row": tokens[:, :CODE_GRID], "col": tokens[:, CODE_GRID:2 * CODE_GRID],
                          "colour": tokens[:, 2 * CODE_GRID:2 * CODE_GRID + len(SHAPES) + 1]}
            else:
                logits = {name: head(tokens) for name, head in heads.items()}
                loss = sum(torch.nn.functional.cross_entropy(logits[name], targets[:, j])
                           for j, name in enumerate(("row", "col", "colour")))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            last = {"step": step + 1, "loss": float(loss.detach()),
                    **{f"{name}_accuracy": float((logits[name].argmax(1) == targets[:, j]).float().mean())
                       for j, name in enumerate(("row", "col", "colour"))}}
            first = first or dict(last)
    last["first"] = first
    out = Path(cfg.out)
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(checkpoint.path, partial)
    model.save_pretrained(partial, safe_serialization=True)
    (partial / "vision_pretrain.json").write_text(json.dumps({"config": asdict(cfg), "last": last}, indent=2) + "\n")
    shutil.rmtree(out, ignore_errors=True)
    partial.rename(out)
    return last


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m unilm_nav.finetune.vision_pretrain", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--data", required=True, help="record shards whose train images it learns from")
    parser.add_argument("--out", required=True, help="the checkpoint folder to write")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--records", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objective", choices=("heads", "code"), default="heads")
    parser.add_argument("--code-scale", type=float, default=4.0)
    parser.add_argument("--free-weight", type=float, default=0.1)
    args = parser.parse_args(argv)
    last = run(VisionPretrainConfig(args.model, args.data, args.out, args.steps, args.batch_size, args.lr,
                                    args.records, args.seed, args.objective, args.code_scale, args.free_weight))
    print(f"vision pretraining: {json.dumps(last)} -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
