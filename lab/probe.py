"""Does a small model use its image, and where does the coordinate get lost? ``python -m
lab.probe --model M --data D``.

Why: a Qwen-VL-architecture model trained from scratch can learn the answer format and the pointer
head's attention, and still answer at chance. Three teacher-forced measurements on affordance
records locate the break along the path the answer has to take:

1. **attention**: the supervised pointer head's attention mass on the labelled patch's token at the
   positions that predict coordinate digits (``lab.pointer_loss``), with the right images and with
   the images rolled by one record (a head that follows the image drops to about 0 then);
2. **linear probes** for the first x digit (hundreds, in the 0-1000 answer) from (a) the target
   token's normalised hidden state at the pointer layer's input, (b) that token's value for the
   pointer head, (c) the head's output at the query; a logistic regression on 75 % of the records,
   scored on the rest, against the majority class;
3. **digits**: the model's own teacher-forced accuracy on the coordinate digits, right vs rolled images;
4. **colour**: on pick records whose prompt names a palette colour ("pick up the *blue* mug"), the
   head's attention mass on the tokens holding at least 10 % of that colour (from the pixels,
   ``vision_pretrain.token_palette``), against those tokens' share of the image (what uniform attention
   gets). Far above the share but the target mass low: the head looks for the colour and picks the
   wrong object of it; near the share: the query does not carry the colour word.
5. **readout**: on records with a region box, how often the head's most-attended image token (at
   the first coordinate digit) is one of the region's tokens, and how often the point the engine's
   pointer readout makes of that attention (``--backend transformers-pointer``) lies in the region box.

If (a) is high and (b) low, the value projection drops the position; if (c) is high and 3 at
chance, the unembedding never learned to read it. The probes standardise their features (is the
information there at all?); (a) is also fitted on the raw features, and the report gives the spread
of the target hidden states' covariance (largest / median eigenvalue): a position code in directions
of tiny variance is there for a probe but slow for gradient descent to learn to read.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path


@dataclass(frozen=True)
class ProbeConfig:
    model: str
    data: str
    split: str = "val"
    records: int = 200
    layer: int = -2
    head: int = 0
    seed: int = 0
    out: str | None = None


@dataclass(frozen=True)
class ProbeReport:
    records: int
    attention_mass: float
    attention_mass_rolled: float
    first_digit_majority: float
    probe_target_hidden: float
    probe_target_hidden_raw: float
    target_hidden_spread: float
    probe_target_value: float
    probe_head_output: float
    digit_accuracy: float
    digit_accuracy_rolled: float
    first_digit_accuracy: float = 0.0  # the model's own first x digit (the one the linear probes read)
    first_digit_accuracy_rolled: float = 0.0
    colour_records: int = 0  # pick records whose colour word is a palette name (item 4)
    attention_on_colour: float = 0.0
    colour_token_share: float = 0.0
    region_records: int = 0  # records whose label has a region box (data_gen's; --pointer-target region)
    attention_on_region: float = 0.0
    region_token_share: float = 0.0
    top_token_in_region: float = 0.0  # the head's most-attended image token is a region token (first digit)
    readout_in_region: float = (
        0.0  # the pointer readout's point (engine --backend transformers-pointer) lies in the region box
    )
    config: dict = field(default_factory=dict)

    def lines(self) -> list[str]:
        return [
            f"probe of {self.config.get('model')} on {self.records} {self.config.get('split')} affordance records",
            f"pointer head attention on the target: {self.attention_mass:.3f} (images rolled: {self.attention_mass_rolled:.3f})",
            (
                f"first x digit, linear probe (majority {self.first_digit_majority:.2f}): target hidden "
                f"{self.probe_target_hidden:.2f} (unstandardised {self.probe_target_hidden_raw:.2f}), target value "
                f"{self.probe_target_value:.2f}, head output {self.probe_head_output:.2f}"
            ),
            f"target hidden covariance, largest / median eigenvalue: {self.target_hidden_spread:.3g}",
            (
                f"coordinate digits, teacher-forced: {self.digit_accuracy:.3f} "
                f"(images rolled: {self.digit_accuracy_rolled:.3f}); "
                f"first x digit {self.first_digit_accuracy:.3f} (rolled {self.first_digit_accuracy_rolled:.3f})"
            ),
            (
                f"attention on the named colour's tokens, {self.colour_records} pick records: "
                f"{self.attention_on_colour:.3f} (their share of the image: {self.colour_token_share:.3f})"
            ),
            (
                f"attention on the label region's tokens, {self.region_records} records: "
                f"{self.attention_on_region:.3f} (their share of the image: {self.region_token_share:.3f})"
            ),
            (
                f"pointer readout at the first digit, {self.region_records} records: most-attended token in the region "
                f"{self.top_token_in_region:.3f}; readout point in the region box {self.readout_in_region:.3f}"
            ),
        ]


def linear_probe_accuracy(
    features, labels, seed: int = 0, classes: int = 10, steps: int = 400, standardise: bool = True
) -> float:
    """Held-out accuracy of a logistic regression (centred and, by default, standardised features;
    Adam, weight decay 1e-3) trained on the first 75 % of ``features`` (N x D) to predict ``labels``."""
    import torch

    X = torch.as_tensor(features, dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.long)
    split = int(0.75 * len(y))
    if split < 2 or split == len(y):
        raise ValueError(f"a linear probe needs at least 4 records, got {len(y)}")
    mean, std = X[:split].mean(0), X[:split].std(0) + 1e-6
    X = (X - mean) / std if standardise else X - mean
    generator = torch.Generator().manual_seed(seed)
    linear = torch.nn.Linear(X.shape[1], classes)
    with torch.no_grad():
        linear.weight.copy_(torch.randn(linear.weight.shape, generator=generator) * 0.01)
        linear.bias.zero_()
    optimiser = torch.optim.Adam(linear.parameters(), lr=1e-2, weight_decay=1e-3)
    with torch.enable_grad():
        for _ in range(steps):
            optimiser.zero_grad()
            torch.nn.functional.cross_entropy(linear(X[:split]), y[:split]).backward()
            optimiser.step()
    with torch.no_grad():
        return float((linear(X[split:]).argmax(1) == y[split:]).float().mean())


def _starts_or_continues_a_number(tokenizer, input_ids, query: int) -> bool:
    """Whether the digit predicted at ``query`` belongs to a number, not to a key such as ``point_2d``
    (its preceding token ends in a letter or ``_``)."""
    from unilm_nav.engine.backends.pointer_readout import begins_a_number

    return begins_a_number(tokenizer.decode([int(input_ids[query])]))


COLOUR_SHARE = 0.1  # a token "holds" a colour when at least this share of its pixels is nearest it


def named_colour_mask(row, image, rows: int, cols: int):
    """Raster-order bool mask of the tokens holding the prompt's colour word (``COLOUR_SHARE``), or
    ``None`` when ``row`` is not a pick record whose colour word is a palette name."""
    from lab.colour_probe import pick_colour
    from lab.vision_pretrain import token_palette

    colour = pick_colour(row)
    if colour is None:
        return None
    return token_palette(image, rows, cols)[:, colour] >= COLOUR_SHARE**0.5


def _readout_hits(attention, sample, region, image_token: int, merge: int, image, box) -> tuple[bool, bool]:
    """``(most-attended image token is a region token, pointer readout point in the region box)`` for
    one query's attention row; the readout is the engine's own (``engine.backends.pointer_readout``)."""
    from unilm_nav.engine.backends.pointer_readout import attention_point

    positions = (sample["input_ids"] == image_token).nonzero()[:, 0]
    _, h, w = sample["image_grid_thw"][0].tolist()
    weights = attention[positions].float().numpy()
    top = bool(region[positions[int(weights.argmax())]])
    height, width = image.shape[:2]
    u, v = attention_point(weights, h // merge, w // merge, width, height)
    return top, bool(box[0] <= u <= box[2] and box[1] <= v <= box[3])


def _rows(cfg: ProbeConfig):
    from unilm_nav.finetune.data import load_split

    rows = load_split(cfg.data, cfg.split)
    picked = [rows[i] for i in range(len(rows)) if rows[i]["stage"] == "affordance"][: cfg.records]
    if len(picked) < 4:
        raise ValueError(
            f"{cfg.data}: split {cfg.split!r} has {len(picked)} affordance records; the probe needs >= 4"
        )
    return picked


def run(cfg: ProbeConfig) -> ProbeReport:
    import numpy as np
    import torch
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.engine_view import EngineView, load_processor
    from unilm_nav.finetune.model import load_base_model
    from unilm_nav.finetune.samples import SampleEncoder, label_of, record_text

    from lab.pointer_loss import MASK_KEY as MASK
    from lab.pointer_loss import QUERIES_KEY as QUERIES
    from lab.pointer_loss import PointerLoss

    checkpoint = resolve_checkpoint(cfg.model)
    view = EngineView(checkpoint, load_processor(checkpoint))
    pointer = PointerLoss(layer=cfg.layer, head=cfg.head, max_queries=16)
    encoder = SampleEncoder(view, aux_losses=(pointer,))
    # the same samples' region-box targets (lab.pointer_loss, target "region"), for the attention on them
    region_encoder = SampleEncoder(view, aux_losses=(replace(pointer, target="region"),))
    model = load_base_model(checkpoint, "float32", "eager").eval()
    text = model.config.text_config
    head_dim, group = int(text.head_dim), text.num_attention_heads // text.num_key_value_heads
    kv = slice((cfg.head // group) * head_dim, (cfg.head // group + 1) * head_dim)
    own = slice(cfg.head * head_dim, (cfg.head + 1) * head_dim)
    layer = model.model.language_model.layers[cfg.layer]
    layer_index = cfg.layer % len(model.model.language_model.layers)
    captured: dict = {}
    hooks = [
        layer.input_layernorm.register_forward_hook(lambda m, i, o: captured.__setitem__("normed", o)),
        layer.self_attn.o_proj.register_forward_hook(lambda m, i, o: captured.__setitem__("heads", i[0])),
    ]
    rows = _rows(cfg)
    samples = [encoder.encode(record_text(row)) for row in rows]
    tokenizer = view.tokenizer
    image_token = tokenizer.convert_tokens_to_ids("<|image_pad|>")
    merge = int(getattr(view.processor.image_processor, "merge_size", 2))

    def forward(sample, pixel_values):
        with torch.no_grad():
            return model(
                input_ids=sample["input_ids"][None],
                attention_mask=sample["attention_mask"][None],
                pixel_values=pixel_values,
                image_grid_thw=sample["image_grid_thw"],
                mm_token_type_ids=sample["mm_token_type_ids"][None],
                output_attentions=True,
            )

    found = {
        "mass": [],
        "mass_rolled": [],
        "hidden": [],
        "value": [],
        "head": [],
        "digit": [],
        "hits": [],
        "hits_rolled": [],
        "first": [],
        "first_rolled": [],
        "colour": [],
        "colour_share": [],
        "region": [],
        "region_share": [],
        "top_in_region": [],
        "readout_in_region": [],
    }
    for i, sample in enumerate(samples):
        if MASK not in sample:  # a record the pointer loss has no target for
            continue
        queries, target = sample[QUERIES].tolist(), int(sample[MASK].nonzero()[0, 0])
        coordinate = [q for q in queries if _starts_or_continues_a_number(tokenizer, sample["input_ids"], q)]
        if not coordinate:
            continue
        rolled = samples[(i + 1) % len(samples)]["pixel_values"]
        for key, pixels in (("", sample["pixel_values"]), ("_rolled", rolled)):
            if pixels.shape != sample["pixel_values"].shape:
                pixels = sample["pixel_values"]
            out = forward(sample, pixels)
            weights = out.attentions[layer_index][0, cfg.head]
            found["mass" + key].append(float(weights[coordinate][:, sample[MASK]].sum(-1).mean()))
            predicted = out.logits[0, coordinate].argmax(-1)
            truth = sample["labels"][[q + 1 for q in coordinate]]
            found["hits" + key] += (predicted == truth).tolist()
            found["first" + key].append(bool(predicted[0] == truth[0]))
            if not key:
                _, h, w = sample["image_grid_thw"][0].tolist()
                named = named_colour_mask(
                    rows[i], np.asarray(record_text(rows[i]).images[0]), h // merge, w // merge
                )
                if named is not None and named.any():
                    positions = (sample["input_ids"] == image_token).nonzero()[: len(named), 0][
                        torch.from_numpy(named)
                    ]
                    found["colour"].append(float(weights[coordinate][:, positions].sum(-1).mean()))
                    found["colour_share"].append(float(named.mean()))
                if "region_bbox" in (label_of(rows[i]) or {}):
                    region = region_encoder.encode(record_text(rows[i]))[MASK]
                    found["region"].append(float(weights[coordinate][:, region].sum(-1).mean()))
                    found["region_share"].append(
                        float(region.sum()) / max(1, int((sample["input_ids"] == image_token).sum()))
                    )
                    top, inside = _readout_hits(
                        weights[coordinate[0]],
                        sample,
                        region,
                        image_token,
                        merge,
                        record_text(rows[i]).images[0],
                        label_of(rows[i])["region_bbox"],
                    )
                    found["top_in_region"].append(top)
                    found["readout_in_region"].append(inside)
                first = coordinate[0]
                normed = captured["normed"][0]
                found["hidden"].append(normed[target].numpy())
                found["value"].append(layer.self_attn.v_proj(normed[target])[kv].detach().numpy())
                found["head"].append(captured["heads"][0, first, own].numpy())
                found["digit"].append(int(tokenizer.decode([int(sample["labels"][first + 1])]).strip()))
    for hook in hooks:
        hook.remove()
    digit = np.array(found["digit"])
    held_out = digit[int(0.75 * len(digit)) :]
    hidden = np.array(found["hidden"])
    eigenvalues = np.linalg.eigvalsh(np.cov(hidden.T))
    report = ProbeReport(
        records=len(samples),
        attention_mass=float(np.mean(found["mass"])),
        attention_mass_rolled=float(np.mean(found["mass_rolled"])),
        first_digit_majority=float(np.bincount(held_out, minlength=10).max() / len(held_out)),
        probe_target_hidden=linear_probe_accuracy(hidden, digit, cfg.seed),
        probe_target_hidden_raw=linear_probe_accuracy(hidden, digit, cfg.seed, standardise=False),
        target_hidden_spread=float(eigenvalues.max() / max(float(np.median(eigenvalues)), 1e-12)),
        probe_target_value=linear_probe_accuracy(np.array(found["value"]), digit, cfg.seed),
        probe_head_output=linear_probe_accuracy(np.array(found["head"]), digit, cfg.seed),
        digit_accuracy=float(np.mean(found["hits"])),
        digit_accuracy_rolled=float(np.mean(found["hits_rolled"])),
        first_digit_accuracy=float(np.mean(found["first"])),
        first_digit_accuracy_rolled=float(np.mean(found["first_rolled"])),
        colour_records=len(found["colour"]),
        attention_on_colour=float(np.mean(found["colour"])) if found["colour"] else 0.0,
        colour_token_share=float(np.mean(found["colour_share"])) if found["colour"] else 0.0,
        region_records=len(found["region"]),
        attention_on_region=float(np.mean(found["region"])) if found["region"] else 0.0,
        region_token_share=float(np.mean(found["region_share"])) if found["region"] else 0.0,
        top_token_in_region=float(np.mean(found["top_in_region"])) if found["region"] else 0.0,
        readout_in_region=float(np.mean(found["readout_in_region"])) if found["region"] else 0.0,
        config=asdict(cfg),
    )
    if cfg.out:
        out = Path(cfg.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_suffix(out.suffix + ".partial")
        partial.write_text(json.dumps(asdict(report), indent=2) + "\n")
        partial.replace(out)
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.probe", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="checkpoint: registry name or directory")
    parser.add_argument("--data", required=True, help="record shards (data_gen or finetune.synthetic)")
    parser.add_argument("--split", default="val")
    parser.add_argument("--records", type=int, default=200)
    parser.add_argument("--layer", type=int, default=-2, help="the pointer head's text layer")
    parser.add_argument("--head", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the report as JSON here")
    args = parser.parse_args(argv)
    report = run(
        ProbeConfig(args.model, args.data, args.split, args.records, args.layer, args.head, out=args.out)
    )
    print("\n".join(report.lines()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
