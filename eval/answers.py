"""Recorded answers from the labels, for the replay backend: the pipeline driven by the labels.

``label_answers(legs)`` writes, per leg, the answer a perfect model would give at each stage, in the
formats the pipeline parses (``view-id``, the label's point format, ``base-pose``), keyed by the
pipeline's request ids (``<leg id>/<stage>``). Running the benchmark with ``--backend replay
--answers FILE`` then exercises the whole path (prompting, parsing, lifting, the pipeline's own
heading and world transform, execution) and must score like the oracle up to the formats'
quantisation: the check that what the pipeline does with an answer is what the labels assumed.

    python -m unilm_nav.eval.answers --split smoke --out answers.jsonl [--episodes N] [--image-scale S]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def label_answers(legs) -> list[dict]:
    """Replay rows (``request_id``, ``stage``, ``text``) for every leg's three stages."""
    from unilm_nav.engine.formats import BasePoseAnswer, ViewChoice, get_format

    view_format, pose_format = get_format("view-id"), get_format("base-pose")
    rows = []
    for leg in legs:
        labels = leg.labels
        x, y, theta = labels.base_pose.pose_local
        pose = BasePoseAnswer(
            x=x, y=y, theta=theta, arm_reach=labels.base_pose.arm_reach, arm_lift=labels.base_pose.arm_lift
        )
        for stage, text in (
            ("view_selection", view_format.format_answer(ViewChoice(labels.view.best_view))),
            ("affordance", labels.answer_text),
            ("base_pose", pose_format.format_answer(pose)),
        ):
            rows.append({"request_id": f"{leg.leg_id}/{stage}", "stage": stage, "text": text})
    return rows


def write_answers(path: str | Path, specs, settings) -> Path:
    """Regenerate ``specs`` and write their label answers as a replay file (grammar: the point format)."""
    from unilm_nav.data_gen.point_formats import grammar_of, replay_meta

    from .episodes import EpisodeUnavailable, regenerate

    rows = [{"_meta": replay_meta(grammar_of(settings.point_format))}]
    for spec in specs:
        try:
            rows += label_answers(regenerate(spec, settings).legs)
        except EpisodeUnavailable:
            continue
    path = Path(path)
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def main(argv: list[str] | None = None) -> int:
    from unilm_nav.engine.offscreen import prepare_offscreen_rendering

    from .episodes import EpisodeSettings
    from .splits import get_split, stratified_subset

    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.eval.answers", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--split", default="smoke")
    parser.add_argument("--episodes", type=int)
    parser.add_argument("--image-scale", type=float, default=1.0)
    parser.add_argument("--format", default="qwen3-vl")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    prepare_offscreen_rendering()
    specs = stratified_subset(get_split(args.split), args.episodes)
    path = write_answers(
        args.out, specs, EpisodeSettings(image_scale=args.image_scale, point_format=args.format)
    )
    print(f"label answers for {len(specs)} episodes -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
