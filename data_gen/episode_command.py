"""``unilm-nav episode``: one generated episode as a folder the pipeline runs on, with its labels.

Writes ``OUT/episode.json`` + ``rgb_k.png`` + ``depth_k.npy`` (``engine.episode.save_episode``), then
``OUT/labels.json`` (every label, ``labelling.EpisodeLabels.to_dict``) and ``OUT/answers.jsonl``: the
label's answers as a replay file, so ``unilm-nav run OUT --backend replay --answers OUT/answers.jsonl``
runs the pipeline as an oracle model would. Without ``index`` the first scene index from 0 whose
episode can be labelled is used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .config import DatasetConfig
from .episodes import RenderConfig


@dataclass(frozen=True)
class EpisodeCommandConfig:
    out: str
    seed: int = 0
    robot: str = "stretch"
    task: str = "pick"
    index: int | None = None
    family: str | None = None
    image_scale: float = 1.0
    point_format: str = "qwen3-vl"
    max_search: int = 50  # scene indices tried when ``index`` is None

    def __post_init__(self) -> None:
        from .dataset_robot import gen_robot

        gen_robot(self.robot)  # a registered name or a robot file, with an arm gen can label


def oracle_answers(labelled) -> list[dict]:
    """Replay lines (``engine.backends.replay``) answering each stage with its label."""
    from .point_formats import replay_meta
    from .supervision import episode_records

    records = episode_records(labelled)
    meta = replay_meta(labelled.labels.point_format)
    return [{"_meta": meta}] + [{"stage": r.stage, "text": r.answer} for r in records]


def write_episode_folder(labelled, out: str | Path) -> Path:
    """The episode, ``labels.json`` and ``answers.jsonl`` in ``out`` (module docstring)."""
    from unilm_nav.engine.episode import save_episode

    folder = save_episode(labelled.episode, out, overwrite=True)
    info = labelled.rendered.info
    doc = {
        "episode_id": labelled.episode.episode_id,
        "scene": {"family": info.family, "base_seed": info.base_seed, "index": info.index},
        **labelled.labels.to_dict(),
    }
    (folder / "labels.json").write_text(json.dumps(doc, indent=2))
    (folder / "answers.jsonl").write_text(
        "".join(json.dumps(line) + "\n" for line in oracle_answers(labelled))
    )
    return folder


def run(cfg: EpisodeCommandConfig):
    """Generate, label and write one episode; returns the ``LabelledEpisode``."""
    from .labels.errors import LabelError
    from .scene_job import labelled_episodes

    indices = [cfg.index] if cfg.index is not None else range(cfg.max_search)
    failures = []
    for index in indices:
        dataset = DatasetConfig(
            scenes=index + 1,
            seed=cfg.seed,
            robot=cfg.robot,
            point_format=cfg.point_format,
            tasks=(cfg.task,),
            families=(cfg.family,) if cfg.family else (),
            render=RenderConfig(image_scale=cfg.image_scale),
        )
        [(_, outcome)] = list(labelled_episodes(dataset, index))
        if isinstance(outcome, LabelError):
            failures.append(f"index {index}: {outcome}")
            continue
        folder = write_episode_folder(outcome, cfg.out)
        labels = outcome.labels
        print(
            f"{outcome.episode.episode_id}: {labels.task.instruction or labels.task.object_name} | best view "
            f"{labels.view.best_view} {labels.view.scores} | pixel ({labels.pixel[0]:.1f}, {labels.pixel[1]:.1f}) | "
            f"pose {tuple(round(v, 3) for v in labels.base_pose.pose_local)} -> {folder}"
        )
        return outcome
    raise LabelError(
        "no_episode",
        "; ".join(failures[-3:]) + (f" (and {len(failures) - 3} more)" if len(failures) > 3 else ""),
    )
