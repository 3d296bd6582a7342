"""The text of each stage's request (view selection, affordance, base pose, and the ablation variants).

Written in our own words from what the UniLM-Nav method needs each prompt to convey. Every function
is pure: the same arguments give the same text, which is what training data must match. Units are
metres and radians; frames follow ROS REP-103 (x forward, y left, z up).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:
    from ..episode import Observation, Task
    from ..formats.base import AnswerFormat
    from ..robots import RobotConfig

PROMPT_VERSION = "2"

GRIPPER_HEIGHT_RULE = (
    "Set arm_lift to the target's height plus half of the object's estimated height plus the gripper "
    "offset of {offset} m."
)
THINK_STEP_BY_STEP = (
    "Think step by step: first describe what you see and reason about it, then give the final answer "
    "in the required format on the last line."
)


def _task_sentence(task: "Task") -> str:
    if task.kind == "pick":
        goal = f"pick up the {task.object_name} from the {task.receptacle_name}"
    else:
        goal = f"place the {task.object_name} on the {task.receptacle_name}"
    instruction = f' The instruction is: "{task.instruction.strip()}".' if task.instruction.strip() else ""
    return f"The robot's task is to {goal}.{instruction}"


def _target_phrase(task: "Task") -> str:
    return (
        f"the {task.object_name}" if task.kind == "pick" else f"the top surface of the {task.receptacle_name}"
    )


def _cot(cot: bool) -> str:
    return f"\n{THINK_STEP_BY_STEP}" if cot else ""


def view_selection_prompt(
    task: "Task", num_views: int, answer_format: "AnswerFormat", cot: bool = False
) -> str:
    """K first-person views (IDs drawn bottom-right, 0..K-1 oldest first) → one view ID."""
    target = _target_phrase(task)
    return (
        f"{_task_sentence(task)}\n"
        f"You see {num_views} images taken by the robot's camera as it approached, in time order. Each "
        f"image has its ID (0 to {num_views - 1}) written in its bottom-right corner.\n"
        f"Choose exactly one image that satisfies both conditions:\n"
        f"(a) {target} is clearly visible in it: sharp, not heavily occluded, and large enough to point "
        f"at a precise spot;\n"
        f"(b) from where that image was taken, the robot can realistically get close enough to manipulate, "
        f"with no obstacle or clutter blocking the way.\n"
        f"If you cannot find {target} in any image, still give your best guess.\n"
        f"{answer_format.instruction(num_views)}{_cot(cot)}"
    )


def _affordance_requirements(task: "Task") -> str:
    if task.kind == "pick":
        return (
            f"Point at one spot on the {task.object_name} where the robot's gripper can grasp it: on a "
            f"clearly visible, unoccluded part of the object, reachable from the robot's side, and not "
            f"behind any barrier."
        )
    relation = (
        " The point must satisfy the instruction's spatial relation." if task.instruction.strip() else ""
    )
    return (
        f"Point at one spot on the top surface of the {task.receptacle_name} where the {task.object_name} "
        f"can be put down safely: a flat, stable and free region, away from the surface's edges, not on "
        f"another object, and reachable by the robot.{relation}"
    )


def affordance_prompt(task: "Task", answer_format: "AnswerFormat", cot: bool = False) -> str:
    """One image → one point: graspable (pick) or a free, interior placement spot (place)."""
    return (
        f"{_task_sentence(task)}\n"
        f"{_affordance_requirements(task)}\n"
        f"If you cannot find it, still give your best guess.\n"
        f"{answer_format.instruction()}{_cot(cot)}"
    )


def merged_view_affordance_prompt(
    task: "Task", num_views: int, view_format: "AnswerFormat", point_format: "AnswerFormat", cot: bool = False
) -> str:
    """Ablation: the K views → the view ID and the point on that view, in one answer."""
    return (
        f"{view_selection_prompt(task, num_views, view_format)}\n"
        f"Then, in the image you chose: {_affordance_requirements(task)}\n"
        f"Give the ID first, then the point. For the point: {point_format.instruction()}{_cot(cot)}"
    )


def _fmt(value: float) -> str:
    return f"{value:.3f}"


def base_pose_prompt(
    task: "Task",
    robot: "RobotConfig",
    target_base: Sequence[float],
    answer_format: "AnswerFormat",
    cot: bool = False,
    feedback: str = "",
    view: "Observation | None" = None,
) -> str:
    """The red-dot image + the lifted 3D target + the robot → where the base should stand.

    ``view`` is the observation the red dot is drawn on: the robot's camera is then described as that
    view's (its image size, and its height, offsets, tilt and field of view from its intrinsics and
    ``T_base_cam``; ``RobotConfig.with_camera_of_view``), not as the robot's registered mount. A view
    taken by the mounted camera gives the same text as ``view=None``.
    """
    if view is not None:
        robot = robot.with_camera_of_view(view.intrinsics, view.T_base_cam)
    x, y, z = (float(v) for v in target_base)
    arm = robot.arm
    lo, hi = 0.7 * arm.max_reach, 0.8 * arm.max_reach
    verb = "grasp" if task.kind == "pick" else "place the object at"
    text = (
        f"{_task_sentence(task)}\n"
        f"The red dot in the image marks the point to {verb}. In the robot's base frame it is at "
        f"x = {_fmt(x)} m, y = {_fmt(y)} m, z = {_fmt(z)} m.\n"
        f"Frame: the robot stands at (0, 0) with heading 0; x points forward, y to the left, z up; theta is "
        f"measured counter-clockwise from x, in radians. All distances are in metres.\n"
        f"Robot: {robot.describe()}\n"
        f"Propose the base pose from which the robot should {task.kind} the target:\n"
        f"- the target should be at about 70-80 % of the arm's maximum reach ({_fmt(lo)} m to {_fmt(hi)} m) "
        f"from the arm's shoulder;\n"
        f"- the robot's arm should face the target;\n"
        f"- the footprint must not collide with furniture, walls or other obstacles visible in the image;\n"
        f"- {GRIPPER_HEIGHT_RULE.format(offset=_fmt(arm.gripper_offset))}\n"
        f"Give x, y, theta relative to the current base frame, arm_reach (m) and arm_lift (m).\n"
        f"{answer_format.instruction()}{_cot(cot)}"
    )
    return text + (f"\n{feedback}" if feedback else "")


def floor_point_prompt(task: "Task", answer_format: "AnswerFormat", cot: bool = False) -> str:
    """Ablation without base-pose reasoning: point at the floor spot where the robot should stand."""
    return (
        f"{_task_sentence(task)}\n"
        f"Point at a spot on the floor, free of obstacles, where the robot should stand to {task.kind} "
        f"{_target_phrase(task)}: close enough for its arm to reach, but not touching any furniture.\n"
        f"{answer_format.instruction()}{_cot(cot)}"
    )


def format_reminder(answer_format: "AnswerFormat", error: str, num_views: int | None = None) -> str:
    """Appended when an answer could not be parsed, before asking again."""
    return (
        f"\nYour previous answer could not be used ({error}). Answer again, in exactly this format and "
        f"nothing else: {answer_format.instruction(num_views)}"
    )


def pose_feedback(problems: Sequence[str]) -> str:
    """Appended when a proposed pose fails the obstacle-map or reach check, before asking once more."""
    listed = "; ".join(problems)
    return f"Your previous pose was rejected: {listed}. Propose a different pose that avoids these problems."
