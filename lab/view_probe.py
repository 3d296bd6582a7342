"""Which view would a model choose, from its digit or from its pointer head? ``python -m
lab.view_probe --model M --data D``.

Why: the benchmark's view accuracy mixes the choice with the episodes' own views; this probe asks
the model (through the engine, under the view-id grammar, as the pipeline does) to select a view on
held-out view-selection records and reports how often the chosen view is acceptable by the
benchmark's rule (``eval.attribution.view_acceptable``: reachable, and scoring at least 0.8 of the
best view): the model's own digit, the view its pointer head attends most
(``--backend transformers-pointer-views``; only for a checkpoint with a pointer head), always the last view,
and a uniformly random view (its expectation).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class ViewProbeReport:
    records: int
    digit_acceptable: float
    pointer_acceptable: float | None  # None: the checkpoint has no pointer head
    last_view_acceptable: float
    random_acceptable: float
    config: dict


def acceptable(label: dict, view: int) -> bool:
    """The benchmark's rule (``eval.attribution.view_acceptable``) on a record's view label."""
    from unilm_nav.eval.attribution import VIEW_SCORE_RATIO

    scores, reachable = label["scores"], label["reachable"]
    if not 0 <= view < len(scores):
        return False
    return bool(reachable[view]) and scores[view] >= VIEW_SCORE_RATIO * scores[label["best_view"]] - 1e-9


def run(
    model: str, data: str, split: str = "val", records: int = 150, batch: int = 8, seed: int = 0
) -> ViewProbeReport:
    import random

    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.backends.pointer_readout import pointer_head_in
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.types import Request, SamplingParams
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.samples import record_text

    rows = [row for row in load_split(data, split) if row["stage"] == "view_selection"]
    if not rows:
        raise ValueError(f"{data}: split {split!r} has no view_selection records")
    random.Random(seed).shuffle(rows)  # records come scene by scene; a sample should span them
    texts = [record_text(row) for row in rows[:records]]
    fmt = get_format("view-id")
    has_head = pointer_head_in(resolve_checkpoint(model).path) is not None
    backend = create_backend(
        "transformers-pointer-views" if has_head else "transformers",
        BackendConfig(model=model, max_batch_size=batch),
    )
    requests = [
        Request(
            text=t.prompt,
            images=tuple(t.images),
            stage="view_selection",
            grammar=fmt.grammar(len(t.images)),
            sampling=SamplingParams(max_new_tokens=16),
            request_id=str(i),
        )
        for i, t in enumerate(texts)
    ]
    try:
        generations = backend.generate(requests)
    finally:
        backend.close()
    digit = pointer = 0
    for text, generation in zip(texts, generations):
        own = fmt.try_parse(generation.text, None, len(text.images))
        digit += own.ok and acceptable(text.label, own.value.view_id)
        view = generation.reading.view if generation.reading is not None else None
        pointer += view is not None and acceptable(text.label, view)
    n = len(texts)
    return ViewProbeReport(
        records=n,
        digit_acceptable=digit / n,
        pointer_acceptable=pointer / n if has_head else None,
        last_view_acceptable=sum(acceptable(t.label, len(t.images) - 1) for t in texts) / n,
        random_acceptable=sum(
            sum(acceptable(t.label, k) for k in range(len(t.images))) / len(t.images) for t in texts
        )
        / n,
        config={"model": model, "data": data, "split": split, "records": records, "seed": seed},
    )


def lines(report: ViewProbeReport) -> list[str]:
    pointer = (
        "n/a (no pointer head)" if report.pointer_acceptable is None else f"{report.pointer_acceptable:.3f}"
    )
    return [
        f"view probe of {report.config['model']} on {report.records} {report.config['split']} records",
        f"acceptable view: its digit {report.digit_acceptable:.3f}, its pointer head {pointer}, "
        f"always the last {report.last_view_acceptable:.3f}, random {report.random_acceptable:.3f}",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.view_probe", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="checkpoint: registry name or directory")
    parser.add_argument("--data", required=True, help="record shards (data_gen); sub-folders are read too")
    parser.add_argument("--split", default="val")
    parser.add_argument("--records", type=int, default=150)
    parser.add_argument(
        "--seed", type=int, default=0, help="which records, when there are more than --records"
    )
    parser.add_argument("--out", help="write the report as JSON here")
    args = parser.parse_args(argv)
    from unilm_nav.data_gen.shards import atomic_write_json

    report = run(args.model, args.data, args.split, args.records, seed=args.seed)
    print("\n".join(lines(report)))
    if args.out:
        atomic_write_json(Path(args.out), asdict(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
