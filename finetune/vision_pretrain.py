"""Vision-only pretraining: every merged image token learns to say where it is (and what colour is under
it), before the language model is trained. ``python -m unilm_nav.finetune.vision_pretrain``.

Why: ``finetune.probe`` found that a small model trained from scratch never carries a token's position
strongly enough for the language model to read it out as coordinates (``docs/finetune.md``). This
step trains only the vision tower and the merger, with three linear heads on the merged tokens (the
language model's image embeddings): the token's row and column in the merged grid and the
synthetic-square colour at its centre (``finetune.synthetic.SHAPES``; 0 = none of them, so real
images only teach position). The heads are thrown away; the output is a full checkpoint folder
(written beside, then renamed into place) that ``unilm-nav tune`` starts from.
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
    records: int = 1024  # images drawn from the train split (the first image of each record)
    seed: int = 0

    def __post_init__(self) -> None:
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
    images = [record_text(rows[i]).images[0] for i in range(min(len(rows), cfg.records))]
    torch.manual_seed(cfg.seed)
    vision, width = model.model.visual, model.config.text_config.hidden_size
    heads = torch.nn.ModuleDict({"row": torch.nn.Linear(width, GRID_CLASSES), "col": torch.nn.Linear(width, GRID_CLASSES),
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
            targets = []
            for i, (_, h, w) in zip(picked, batch["image_grid_thw"].tolist()):
                targets += token_targets(images[i], h // merge, w // merge)
            targets = torch.tensor(targets)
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
    args = parser.parse_args(argv)
    last = run(VisionPretrainConfig(args.model, args.data, args.out, args.steps, args.batch_size, args.lr,
                                    args.records, args.seed))
    print(f"vision pretraining: {json.dumps(last)} -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
