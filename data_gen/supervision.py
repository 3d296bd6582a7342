"""Supervision records of one labelled episode: exactly the requests the pipeline sends, with the
label's answer.

One record per stage (``records.SupervisionRecord``), built with the engine's own pieces so that
training matches inference (``engine/pipeline.py``):

- ``view_selection``: the K views with ``draw_view_id``, ``view_selection_prompt(task, K, view-id)``,
  answer ``{"ID": best}``;
- ``affordance``: the best view's raw RGB, ``affordance_prompt(task, point format)``, the label
  pixel written by the point format (its parse is the stored pixel, exactly);
- ``base_pose``: ``draw_red_dot`` at that pixel on the best view, ``base_pose_prompt(task, robot,
  target_base, base-pose)`` with the pixel lifted as the pipeline lifts it, answer the labelled pose
  in the best view's base frame with ``arm_reach`` and ``arm_lift``.

Labels carry what the answer was chosen from (scores, regions, the feasible set) and the image
geometry needed to parse the answer back.
"""

from __future__ import annotations

from unilm_nav.engine import prompts
from unilm_nav.engine.formats import BasePoseAnswer, ViewChoice, get_format
from unilm_nav.engine.overlay import draw_red_dot, draw_view_id

from .labelling import LabelledEpisode
from .records import SupervisionRecord

GENERATOR_NAME = "unilm_nav.data_gen"
# Bump when any label, record or episode a seed produces changes. 2: base poses checked for arm-scene
# collision; 3: labelled poses pass the scorer's collision checks (drive swept from the last view, the
# arm's motion from stow, the held object, the base body: motion_check) and pick points the 1 cm rule
LABEL_VERSION = 3


def generator_version() -> str:
    """``"<scene generator version>.<label version>"`` of the records this code writes."""
    from .scenes import GENERATOR_VERSION

    return f"{GENERATOR_VERSION}.{LABEL_VERSION}"


def episode_records(labelled: LabelledEpisode, extra: dict | None = None) -> list[SupervisionRecord]:
    """The three records of ``labelled`` (module docstring), in pipeline order."""
    from unilm_nav.engine.robots import get_robot

    from .dataset_robot import robot_reference

    episode, labels = labelled.episode, labelled.labels
    info = labelled.rendered.info
    task, robot = episode.task, get_robot(episode.robot)
    best = labels.view.best_view
    rgb = episode.observations[best].rgb
    view_format, pose_format = get_format("view-id"), get_format("base-pose")
    point_format = get_format(labels.point_format)
    common = {
        "episode_id": episode.episode_id,
        "robot": robot_reference(episode.robot),  # a robot file: its copy in the dataset folder
        "task_kind": task.kind,
        "scene_family": info.family,
        "scene_seed": info.base_seed,
        "scene_index": info.index,
        "generator_version": generator_version(),
        "prompt_version": prompts.PROMPT_VERSION,
        "extra": dict(extra or {}),
    }
    k = episode.num_views
    views = SupervisionRecord(
        stage="view_selection",
        images=tuple(draw_view_id(o.rgb, i) for i, o in enumerate(episode.observations)),
        prompt=prompts.view_selection_prompt(task, k, view_format),
        answer=view_format.format_answer(ViewChoice(best)),
        answer_format=view_format.name,
        label={**labels.view.to_dict(), "num_views": k},
        **common,
    )
    geometry = labels.geometry
    affordance = SupervisionRecord(
        stage="affordance",
        images=(rgb,),
        prompt=prompts.affordance_prompt(task, point_format),
        answer=labels.answer_text,
        answer_format=point_format.name,
        label={
            **labels.affordance.to_dict(),
            "view": best,
            "pixel": list(labels.pixel),
            "geometry": dict(vars(geometry)),
            "relation": None if labels.relation is None else labels.relation.to_dict(),
            "target_world": list(labels.target_world),
        },
        **common,
    )
    pose = labels.base_pose
    x, y, theta = pose.pose_local
    answer = BasePoseAnswer(x=x, y=y, theta=theta, arm_reach=pose.arm_reach, arm_lift=pose.arm_lift)
    base_pose = SupervisionRecord(
        stage="base_pose",
        images=(draw_red_dot(rgb, *labels.pixel),),
        prompt=prompts.base_pose_prompt(
            task, robot, labels.target_base, pose_format, view=episode.observations[best]
        ),
        answer=pose_format.format_answer(answer),
        answer_format=pose_format.name,
        label={
            **pose.to_dict(),
            "view": best,
            "pixel": list(labels.pixel),
            "target_base": list(labels.target_base),
            "target_world": list(labels.target_world),
        },
        **common,
    )
    return [views, affordance, base_pose]
