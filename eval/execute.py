"""Executing a method's goal in the simulator: drive to the base pose, then pick or place.

Per leg: the base drives from where the robot stands (``Leg.start_pose``: the end of object
navigation, or for a chained place leg the end of the scripted drive to the receptacle) to the
goal's world pose on the scene's true occupancy grid (``drive.drive_to_goal``: an unreachable or
colliding goal fails with its reason, and so does a drive whose swept robot touches the scene); then

- pick: ``manipulation.check_pick`` at the goal's lifted target point (on the target, IK, the arm's
  motion from stow);
- place: ``manipulation.check_place_reach`` (IK and the arm's motion from stow to the release point,
  the held object in hand), then ``manipulation.simulate_place`` (release and MuJoCo physics, OVMM's
  rest criteria).

The collision checks are the labeller's (``data_gen.motion_check.LegChecks``, built from the leg's
target as the labeller builds it); the execution's details record them (``drive_collisions``,
``arm_collisions``: steps checked, colliding steps, contacts, the first one's robot part, entity and
depth).

A chained pick-and-place runs its place leg only after a successful pick. Its scripted navigation
(FindRec's first half) drives from the pick goal pose to the place leg's route: the path from the
pick's labelled standing pose to 1-2 m of the receptacle (``episodes.receptacle_approach``).
Each failure carries the benchmark stage it belongs to (``stage``), used by the attribution.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .drive import drive_to_goal
from .manipulation import ManipulationResult, check_pick, check_place_reach, simulate_place


@dataclass(frozen=True)
class LegExecution:
    """``reached``: the base got to the goal pose; ``success``: the manipulation succeeded too;
    ``stage``: the benchmark stage of the failure (``outcome.FAILURE_STAGES``), '' on success."""

    reached: bool
    success: bool
    reason: str = ""
    stage: str = ""
    details: dict = field(default_factory=dict)


def execute_leg(leg, goal, start_pose=None) -> LegExecution:
    """Drive to ``goal.pose_world`` from ``start_pose`` (default ``leg.start_pose``) and manipulate."""
    from unilm_nav.engine.robots import get_robot

    from .goal import PIPELINE_STAGE_TO_FAILURE

    if not goal.ok:
        stage = PIPELINE_STAGE_TO_FAILURE.get(goal.failed_stage, "base_pose")
        return LegExecution(
            False, False, f"the method gave no goal ({goal.failed_stage}: {goal.failure})", stage
        )
    from unilm_nav.data_gen.motion_check import LegChecks

    robot = get_robot(leg.episode.robot)
    rendered = leg.rendered
    start = leg.start_pose if start_pose is None else start_pose
    checks = LegChecks.of_target(leg.scene, robot, rendered.approach.target)
    drive = drive_to_goal(rendered.grid, robot, start, goal.pose_world, leg.scene.info.room, checks)
    details = {"path_length_m": drive.path_length_m, "drive_collisions": drive.collisions}
    if not drive.success:
        return LegExecution(False, False, drive.reason, "base_pose", details)
    if leg.kind == "pick":
        result = check_pick(leg.scene, robot, goal.pose_world, goal.target_world, leg.object_name, checks)
    else:
        result = check_place_reach(
            leg.scene, robot, goal.pose_world, goal.target_world, leg.object_name, checks
        )
        if result.success:
            details.update(result.details or {})
            result = simulate_place(leg.scene, leg.object_name, goal.target_world, leg.receptacle_name)
            details["placed"] = True
            if result.success:
                result = relation_at_rest(leg.labels.relation, result)
    details.update(result.details or {})
    stage = "" if result.success else (details.pop("stage", None) or "manipulation")
    details.pop("stage", None)
    return LegExecution(True, result.success, result.reason, stage, details)


def relation_at_rest(relation, placed: ManipulationResult) -> ManipulationResult:
    """A place that came to rest on the receptacle succeeds only if the instruction's relation holds
    where the object rests (its centre's xy, ``details["rest_position"]``), not merely where it was
    released: "in front of the plate" is judged by where the object ends up. ``relation`` None or
    ``on`` (the plain instruction) holds anywhere on the surface."""
    if relation is None or relation.kind == "on":
        return placed
    rest = placed.details["rest_position"]
    if bool(relation.holds([rest[:2]])[0]):
        return placed
    if relation.kind == "corner":
        where = f"at the {relation.corner} corner"
    else:
        where = f"{relation.kind.replace('_', ' ')} the {relation.anchor_words}"
    return ManipulationResult(
        False,
        f"the object came to rest on the receptacle but not {where} "
        f"(rest at x={rest[0]:.2f}, y={rest[1]:.2f} m)",
        {**placed.details, "relation_holds": False, "stage": "affordance"},
    )


def scripted_navigation(leg, from_pose) -> LegExecution:
    """The chained place leg's scripted drive: from ``from_pose`` (where the pick left the robot) to
    the start of the leg's route, whose path then leads to its last view (``leg.start_pose``)."""
    from unilm_nav.data_gen.navigation import NoPathError, plan_path
    from unilm_nav.engine.robots import get_robot

    robot = get_robot(leg.episode.robot)
    route = leg.rendered.approach
    try:
        to_route = plan_path(leg.rendered.grid, from_pose[:2], route.start, robot.agent_radius)
    except NoPathError as error:
        return LegExecution(
            False, False, f"scripted navigation to the receptacle failed: {error.reason}", "navigation"
        )
    return LegExecution(True, True, "", "", {"path_length_m": to_route.length + route.path.length})
