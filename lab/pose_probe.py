"""Does a model's base pose follow the point it is given? ``python -m lab.pose_probe
--model M --data D``.

Why: the base-pose prompt gives the target's 3D point in numbers, and a pose is feasible only near
that point's ring (at the arm's reach from it, on free floor). The benchmark's pose feasibility
mixes this with the model's own affordance point (a wrong point makes any pose look wrong) and with
driving. This probe asks the model for the base pose on held-out base-pose records, whose prompts
carry the *label's* point, and reports:

- the median distance (m) from the answer to the nearest reachable pose of the label's feasible
  set, and the share of answers within 0.1 m and 0.25 m of it (about the slack that the arm's
  reach range leaves around the ring);
- the spread (standard deviation, m) of the answers' x and y over the records against the spread
  of the targets' x and y: a model that ignores the point answers with almost no spread;
- the correlation of the answers' x (y) with the target's x (y): about 1 when the answer follows
  the point, about 0 when it does not.

Answers that do not parse count as misses (``unparsed``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass
from pathlib import Path

NEAR_M = (0.1, 0.25)


@dataclass(frozen=True)
class PoseProbeReport:
    records: int
    unparsed: int
    median_distance_to_feasible_m: float | None
    within_0_1_m: float
    within_0_25_m: float
    answer_spread_m: tuple[float, float]
    target_spread_m: tuple[float, float]
    correlation_with_target: tuple[float | None, float | None]
    config: dict


def distance_to_feasible(label: dict, x: float, y: float) -> float | None:
    """Metres from ``(x, y)`` to the nearest reachable feasible pose of ``label`` (selected-view
    frame), or ``None`` when the label has no feasible set."""
    feasible = label.get("feasible") or {}
    poses = feasible.get("poses_local") or []
    reachable = feasible.get("reachable") or [True] * len(poses)
    candidates = [p for p, ok in zip(poses, reachable) if ok] or poses
    return min((math.hypot(p[0] - x, p[1] - y) for p in candidates), default=None)


def _correlation(a, b) -> float | None:
    import numpy as np

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or a.std() < 1e-9 or b.std() < 1e-9:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def run(model: str, data: str, split: str = "val", records: int = 64, batch: int = 8) -> PoseProbeReport:
    import numpy as np
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.types import Request, SamplingParams
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.samples import record_text

    rows = [row for row in load_split(data, split) if row["stage"] == "base_pose"][:records]
    if not rows:
        raise ValueError(f"{data}: split {split!r} has no base_pose records")
    fmt = get_format("base-pose")
    backend = create_backend("transformers", BackendConfig(model=model, max_batch_size=batch))
    texts = [record_text(row) for row in rows]
    requests = [
        Request(
            text=t.prompt,
            images=tuple(t.images),
            stage="base_pose",
            grammar=fmt.grammar(),
            sampling=SamplingParams(max_new_tokens=96),
            request_id=str(i),
        )
        for i, t in enumerate(texts)
    ]
    try:
        generations = backend.generate(requests)
    finally:
        backend.close()
    distances, answers, targets, unparsed = [], [], [], 0
    for text, generation in zip(texts, generations):
        parsed = fmt.try_parse(generation.text)
        target = (text.label or {}).get("target_base")
        if not parsed.ok or target is None:
            unparsed += 1
            continue
        x, y = parsed.value.x, parsed.value.y
        distance = distance_to_feasible(text.label, x, y)
        if distance is not None:
            distances.append(distance)
        answers.append((x, y))
        targets.append(tuple(target[:2]))
    answers_np, targets_np = np.asarray(answers).reshape(-1, 2), np.asarray(targets).reshape(-1, 2)
    near = [float(np.mean([d <= limit for d in distances])) if distances else 0.0 for limit in NEAR_M]
    return PoseProbeReport(
        records=len(rows),
        unparsed=unparsed,
        median_distance_to_feasible_m=float(np.median(distances)) if distances else None,
        within_0_1_m=near[0] * len(distances) / len(rows),
        within_0_25_m=near[1] * len(distances) / len(rows),
        answer_spread_m=tuple(float(v) for v in answers_np.std(0)) if len(answers) else (0.0, 0.0),
        target_spread_m=tuple(float(v) for v in targets_np.std(0)) if len(targets) else (0.0, 0.0),
        correlation_with_target=(
            _correlation(answers_np[:, 0], targets_np[:, 0]),
            _correlation(answers_np[:, 1], targets_np[:, 1]),
        ),
        config={"model": model, "data": data, "split": split, "records": records},
    )


def _number(value) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def lines(report: PoseProbeReport) -> list[str]:
    (ax, ay), (tx, ty) = report.answer_spread_m, report.target_spread_m
    cx, cy = report.correlation_with_target
    return [
        (
            f"base-pose probe of {report.config['model']} on {report.records} {report.config['split']} records "
            f"({report.unparsed} unparsed)"
        ),
        (
            f"distance to the nearest reachable feasible pose: median {_number(report.median_distance_to_feasible_m)} m; "
            f"within 0.1 m {report.within_0_1_m:.3f}, within 0.25 m {report.within_0_25_m:.3f}"
        ),
        (
            f"spread of the answers x {ax:.3f} y {ay:.3f} m (of the targets x {tx:.3f} y {ty:.3f} m); "
            f"correlation with the target x {_number(cx)} y {_number(cy)}"
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.pose_probe", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="checkpoint: registry name or directory")
    parser.add_argument("--data", required=True, help="record shards (data_gen)")
    parser.add_argument("--split", default="val")
    parser.add_argument("--records", type=int, default=64)
    parser.add_argument("--out", help="write the report as JSON here")
    args = parser.parse_args(argv)
    from unilm_nav.data_gen.shards import atomic_write_json

    report = run(args.model, args.data, args.split, args.records)
    print("\n".join(lines(report)))
    if args.out:
        atomic_write_json(Path(args.out), asdict(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
