"""Does a model still write each stage's answer format when nothing constrains it? ``python -m
lab.format_probe --model M``.

Why: the pipeline decodes under each stage's grammar by default, so a tuned model that has
forgotten a format still parses on the benchmark; the ``cot`` preset, ``constrained=False`` and
vLLM without a grammar backend do not. A run that trains on one stage's records alone (the
default model's pose drill did) can overwrite the others' formats. This probe asks the pipeline's
own three stage prompts, unconstrained and greedy, on the synthetic episodes of every robot for a
pick and a place, and counts the answers that parse and end by themselves.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field
from pathlib import Path

STAGES = ("view_selection", "affordance", "base_pose")


@dataclass(frozen=True)
class FormatProbeReport:
    asked: int  # prompts per stage
    parsed: dict[str, int]  # stage -> answers that parse (and end by themselves)
    failures: dict[str, list[str]] = field(default_factory=dict)  # stage -> the first failing texts
    config: dict = field(default_factory=dict)


def run(
    model: str,
    robots: tuple[str, ...] = ("stretch", "b2z1"),
    tasks: tuple[str, ...] = ("pick", "place"),
    max_new_tokens: int = 96,
) -> FormatProbeReport:
    from unilm_nav.engine import prompts
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.formats.types import ImageGeometry
    from unilm_nav.engine.robots import get_robot
    from unilm_nav.engine.synthetic_episode import make_episode
    from unilm_nav.engine.types import Request, SamplingParams

    backend = create_backend("transformers", BackendConfig(model=model))
    try:
        point = get_format(backend.coordinate_format)
        view, pose = get_format("view-id"), get_format("base-pose")
        sampling = SamplingParams(max_new_tokens=max_new_tokens)
        requests, checks = [], []
        for robot in robots:
            for task in tasks:
                episode = make_episode(robot, task)
                rgb = episode.observations[0].rgb
                views = len(episode.observations)
                geometry = ImageGeometry(rgb.shape[1], rgb.shape[0])
                requests += [
                    Request(
                        prompts.view_selection_prompt(episode.task, views, view),
                        tuple(o.rgb for o in episode.observations),
                        stage="view_selection",
                        sampling=sampling,
                    ),
                    Request(
                        prompts.affordance_prompt(episode.task, point),
                        (rgb,),
                        stage="affordance",
                        sampling=sampling,
                    ),
                    Request(
                        prompts.base_pose_prompt(episode.task, get_robot(robot), (1.2, -0.3, 0.8), pose),
                        (rgb,),
                        stage="base_pose",
                        sampling=sampling,
                    ),
                ]
                checks += [
                    lambda t, n=views: view.try_parse(t, None, n).ok,
                    lambda t, g=geometry: point.try_parse(t, g).ok,
                    lambda t: pose.try_parse(t).ok,
                ]
        answers = backend.generate(requests)
    finally:
        backend.close()
    parsed = {stage: 0 for stage in STAGES}
    failures: dict[str, list[str]] = {}
    for request, check, answer in zip(requests, checks, answers):
        if check(answer.text) and answer.finish_reason == "stop":
            parsed[request.stage] += 1
        elif len(failures.setdefault(request.stage, [])) < 2:
            failures[request.stage].append(answer.text[:120])
    return FormatProbeReport(
        asked=len(robots) * len(tasks),
        parsed=parsed,
        failures=failures,
        config={"model": model, "robots": list(robots), "tasks": list(tasks)},
    )


def lines(report: FormatProbeReport) -> list[str]:
    out = [
        f"format probe of {report.config['model']}, unconstrained: "
        + ", ".join(f"{stage} {report.parsed[stage]}/{report.asked}" for stage in STAGES)
    ]
    for stage, texts in report.failures.items():
        out += [f"  {stage} failed: {text!r}" for text in texts]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.format_probe", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="checkpoint: registry name or directory")
    parser.add_argument("--out", help="write the report as JSON here")
    args = parser.parse_args(argv)
    from unilm_nav.data_gen.shards import atomic_write_json

    report = run(args.model)
    print("\n".join(lines(report)))
    if args.out:
        atomic_write_json(Path(args.out), asdict(report))
    return 0 if all(count == report.asked for count in report.parsed.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
