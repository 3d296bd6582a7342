"""Small synthetic record sets in the ``data_gen`` record format, for tests, the benchmark and demos.

Real supervision comes from ``data_gen`` (MuJoCo scenes). These records are the same shape: real
RGB images (a coloured square on a plain floor, drawn with numpy), the engine's own prompts and
answer formats, a structured label, Parquet shards per split written with ``record_features``. The
affordance label is the square's centre; the view label the one view that shows the square; the
base pose label a pose in front of the target at 75 % of the arm's reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SHAPES = (
    ("red cube", (220, 30, 30)),
    ("blue ball", (30, 60, 220)),
    ("green box", (30, 170, 60)),
    ("yellow cup", (230, 200, 30)),
    ("purple block", (140, 50, 170)),
    ("orange can", (245, 130, 20)),
    ("black mug", (20, 20, 20)),
    ("white bottle", (250, 250, 250)),
)
RECEPTACLES = ("table", "shelf", "counter", "desk")


@dataclass(frozen=True)
class SyntheticConfig:
    """How many records per split and stage, image size, and the grounding format answers use."""

    train: int = 8
    val: int = 4
    stages: tuple[str, ...] = ("affordance",)
    image_size: tuple[int, int] = (128, 96)  # width, height
    num_views: int = 3
    grounding_format: str = "qwen3-vl"
    robot: str = "stretch"
    seed: int = 0
    # Other squares (of other colours) drawn first, so a pointer must read the name: a
    # (min, max) count per image. (0, 0) keeps the one-square records the tests use.
    distractors: tuple[int, int] = (0, 0)
    # Square half-side as a fraction of the shorter image side: (min, max); None = 1/10.
    size_range: tuple[float, float] | None = None
    # Nouns the target is called by, drawn per record ("the red mug", "the red book"): only the
    # colour word then says which square it is, as in a MuJoCo scene, where a mug can be any
    # colour. Empty: each colour keeps its one noun (``SHAPES``: "the red cube"), so a model can
    # learn either word. The draw uses its own stream: the images are the same either way.
    nouns: tuple[str, ...] = ()
    # Where the base-pose answer stands (``POSE_RULES``). "front": the base centre at 75 % of the
    # arm's maximum reach from the target, facing it with its front (the shipped models' base data).
    # "arm": the robot's own geometry, as data_gen labels a last-mile record: the standing distance
    # at which the target is at 75 % reach from the shoulder, heading so the arm faces it. Only "arm"
    # teaches the same function of the prompt's numbers that the last-mile records ask for.
    pose_rule: str = "front"
    # Target points of base-pose records: x, y, z ranges (m) in the robot's base frame.
    target_range: tuple[tuple[float, float], ...] = ((0.8, 2.0), (-0.6, 0.6), (0.4, 0.9))


POSE_RULES = ("front", "arm")


def scene_nouns() -> tuple[str, ...]:
    """The graspable object categories of the MuJoCo scenes, as prompts write them."""
    from unilm_nav.data_gen.scenes.catalog import OBJECTS

    return tuple(dict.fromkeys(kind.category.replace("_", " ") for kind in OBJECTS))


def _canvas(rng: np.random.Generator, size: tuple[int, int]) -> np.ndarray:
    width, height = size
    base = rng.integers(90, 160, 3)
    image = np.broadcast_to(base, (height, width, 3)).astype(np.int16)
    image = image + rng.integers(-6, 7, (height, width, 1))
    return np.clip(image, 0, 255).astype(np.uint8)


def _draw_square(image: np.ndarray, colour, centre: tuple[int, int], half: int) -> None:
    u, v = centre
    image[max(0, v - half) : v + half, max(0, u - half) : u + half] = colour


def _draw_distractors(image, rng, cfg: SyntheticConfig, target: int, centre, half: int) -> None:
    """Squares of other colours, none overlapping the target's (so its label pixel stays its own)."""
    height, width = image.shape[:2]
    others = [i for i in range(len(SHAPES)) if i != target]
    for _ in range(int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))):
        other_half = (
            half
            if cfg.size_range is None
            else max(3, round(min(width, height) * float(rng.uniform(*cfg.size_range))))
        )
        for _attempt in range(20):
            u = int(rng.integers(other_half, width - other_half))
            v = int(rng.integers(other_half, height - other_half))
            if max(abs(u - centre[0]), abs(v - centre[1])) > half + other_half + 2:
                _draw_square(image, SHAPES[others[int(rng.integers(len(others)))]][1], (u, v), other_half)
                break


def _record(stage, index, split, cfg, rng, shape_index):
    from unilm_nav.data_gen.records import SupervisionRecord
    from unilm_nav.engine.episode import Task
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.formats.types import GroundingAnswer, ImageGeometry, PixelPoint
    from unilm_nav.engine.prompts import (
        PROMPT_VERSION,
        affordance_prompt,
        base_pose_prompt,
        view_selection_prompt,
    )
    from unilm_nav.engine.robots import get_robot

    name, colour = SHAPES[shape_index % len(SHAPES)]
    if cfg.nouns:
        noun = cfg.nouns[int(np.random.default_rng([cfg.seed, index]).integers(len(cfg.nouns)))]
        name = f"{name.split()[0]} {noun}"
    task = Task("pick", name, RECEPTACLES[index % len(RECEPTACLES)])
    width, height = cfg.image_size
    half = max(4, min(width, height) // 10)
    if cfg.size_range is not None:
        half = max(3, round(min(width, height) * float(rng.uniform(*cfg.size_range))))
    centre = (int(rng.integers(half, width - half)), int(rng.integers(half, height - half)))
    image = _canvas(rng, cfg.image_size)
    if cfg.distractors != (0, 0):
        _draw_distractors(image, rng, cfg, shape_index % len(SHAPES), centre, half)
    _draw_square(image, colour, centre, half)
    label: dict = {
        "pixel": [float(centre[0]), float(centre[1])],
        "region": [centre[0] - half, centre[1] - half, centre[0] + half, centre[1] + half],
    }
    if stage == "affordance":
        fmt = get_format(cfg.grounding_format)
        geometry = ImageGeometry(width, height, *_resized(cfg, width, height))
        point = PixelPoint(float(centre[0]), float(centre[1]))
        answer = fmt.format_answer(GroundingAnswer(points=(point,), boxes=(), labels=(name,)), geometry)
        prompt, images, answer_format = affordance_prompt(task, fmt), (image,), fmt.name
    elif stage == "view_selection":
        best = int(rng.integers(0, cfg.num_views))
        images = tuple(image if k == best else _canvas(rng, cfg.image_size) for k in range(cfg.num_views))
        fmt = get_format("view-id")
        prompt, answer, answer_format = (
            view_selection_prompt(task, cfg.num_views, fmt),
            fmt.format_answer(best),
            fmt.name,
        )
        label = {"best_view": best, "scores": [1.0 if k == best else 0.0 for k in range(cfg.num_views)]}
    else:
        robot = get_robot(cfg.robot)
        target = tuple(float(rng.uniform(lo, hi)) for lo, hi in cfg.target_range)
        pose = _pose_answer(robot, target, cfg.pose_rule)
        fmt = get_format("base-pose")
        prompt, images = base_pose_prompt(task, robot, target, fmt), (image,)
        answer, answer_format = fmt.format_answer(pose), fmt.name
        label = {"pose": [pose.x, pose.y, pose.theta], "target_base": list(target)}
    return SupervisionRecord(
        stage=stage,
        images=images,
        prompt=prompt,
        answer=answer,
        answer_format=answer_format,
        label=label,
        episode_id=f"synthetic-{split}-{index:05d}",
        robot=cfg.robot,
        task_kind=task.kind,
        scene_family="synthetic",
        scene_seed=cfg.seed,
        scene_index=index,
        generator_version="finetune-synthetic-1",
        prompt_version=PROMPT_VERSION,
    )


def _pose_answer(robot, target, rule: str):
    """The base pose for ``target`` (base frame, m) under ``rule`` (``SyntheticConfig.pose_rule``)."""
    from unilm_nav.engine.formats.types import BasePoseAnswer
    from unilm_nav.engine.geometry import heading_to_face

    bearing = math.atan2(target[1], target[0])
    lift = round(target[2] + robot.arm.gripper_offset, 3)
    if rule == "front":
        reach = 0.75 * robot.arm.max_reach
        return BasePoseAnswer(
            x=round(target[0] - reach * math.cos(bearing), 3),
            y=round(target[1] - reach * math.sin(bearing), 3),
            theta=round(bearing, 3),
            arm_reach=round(reach, 3),
            arm_lift=lift,
        )
    if rule != "arm":
        raise ValueError(f"SyntheticConfig.pose_rule must be one of {POSE_RULES}, got {rule!r}")
    from unilm_nav.data_gen.labels.base_pose import standing_distance

    distance = standing_distance(robot, 0.75, float(target[2]))
    if distance is None:
        raise ValueError(
            f"SyntheticConfig.target_range: {robot.name} cannot reach height {target[2]:.3f} m at 75 % reach"
        )
    x, y = target[0] - distance * math.cos(bearing), target[1] - distance * math.sin(bearing)
    return BasePoseAnswer(
        x=round(x, 3),
        y=round(y, 3),
        theta=round(heading_to_face((x, y), target[:2], robot.arm.mount_angle), 3),
        arm_reach=round(0.75 * robot.arm.max_reach, 3),
        arm_lift=lift,
    )


def _resized(cfg: SyntheticConfig, width: int, height: int) -> tuple[int | None, int | None]:
    """Absolute-pixel formats answer in the resized image: the tiny checkpoints' default budget."""
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.formats.conventions import CoordinateConvention

    if get_format(cfg.grounding_format).convention is not CoordinateConvention.ABSOLUTE_RESIZED:
        return None, None
    from unilm_nav.engine.images import PixelBudget, resized_size

    size = resized_size(width, height, "qwen2_5_vl", PixelBudget(28 * 28 * 4, 640 * 480))
    return size.width, size.height


def write_synthetic_records(out_dir: str | Path, cfg: SyntheticConfig = SyntheticConfig()) -> Path:
    """Write ``train-00000.parquet`` and ``val-00000.parquet`` under ``out_dir``; returns it."""
    import datasets
    from unilm_nav.data_gen.records import record_features

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)
    offset = 0
    for split, count in (("train", cfg.train), ("val", cfg.val)):
        rows = [
            _record(cfg.stages[i % len(cfg.stages)], offset + i, split, cfg, rng, offset + i).to_row()
            for i in range(count)
        ]
        offset += count
        if rows:
            datasets.Dataset.from_list(rows, features=record_features()).to_parquet(
                str(out / f"{split}-00000.parquet")
            )
    return out


def _pair(kind):
    def parse(text: str):
        try:
            low, high = (kind(v) for v in text.split(","))
        except ValueError:
            raise ValueError(f"expected two comma-separated numbers (low,high), got {text!r}") from None
        if low > high:
            raise ValueError(f"low must be <= high, got {text!r}")
        return low, high

    return parse


def main(argv: list[str] | None = None) -> int:
    """``python -m unilm_nav.finetune.synthetic --out DIR ...``: a synthetic record set, e.g. for a
    grounding curriculum or the probe experiments in ``lab/LOG.md``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m unilm_nav.finetune.synthetic", description=main.__doc__)
    parser.add_argument("--out", required=True)
    parser.add_argument("--train", type=int, default=8)
    parser.add_argument("--val", type=int, default=4)
    parser.add_argument(
        "--stages", default="affordance", help="comma separated: affordance,view_selection,base_pose"
    )
    parser.add_argument("--width", type=int, default=128)
    parser.add_argument("--height", type=int, default=96)
    parser.add_argument(
        "--distractors", type=_pair(int), default=(0, 0), help="min,max other squares per image"
    )
    parser.add_argument(
        "--size-range", type=_pair(float), default=None, help="min,max half-side / shorter side"
    )
    parser.add_argument("--format", default="qwen3-vl")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--scene-nouns",
        action="store_true",
        help="call the target by a random MuJoCo object noun (only its colour word names it)",
    )
    parser.add_argument("--robot", default="stretch", help="the robot of base-pose records (stretch | b2z1)")
    parser.add_argument(
        "--pose-rule",
        choices=POSE_RULES,
        default="front",
        help="where base-pose answers stand: 75 %% of max reach from the base centre (front) or "
        "the robot's arm geometry, as data_gen labels last-mile records (arm)",
    )
    args = parser.parse_args(argv)
    cfg = SyntheticConfig(
        train=args.train,
        val=args.val,
        stages=tuple(args.stages.split(",")),
        image_size=(args.width, args.height),
        grounding_format=args.format,
        seed=args.seed,
        distractors=args.distractors,
        size_range=args.size_range,
        nouns=scene_nouns() if args.scene_nouns else (),
        robot=args.robot,
        pose_rule=args.pose_rule,
    )
    print(f"wrote {args.train} train and {args.val} val records to {write_synthetic_records(args.out, cfg)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
