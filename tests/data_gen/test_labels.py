"""The labellers on hand-made inputs whose right answer is known by construction (no rendering)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from unilm_nav.data_gen.labels import LabelError
from unilm_nav.data_gen.labels.affordance import distance_inside, pick_affordance, place_affordance
from unilm_nav.data_gen.labels.base_pose import (
    choose_base_pose,
    feasible_base_poses,
    standing_distance,
)
from unilm_nav.data_gen.labels.reachability import quick_reachable
from unilm_nav.data_gen.labels.relations import PlacementRelation, left_of_front, relation_for
from unilm_nav.data_gen.labels.view import ViewEvidence, projected_area, view_label
from unilm_nav.data_gen.navigation import clearance_map, path_length_field
from unilm_nav.data_gen.scenes import Rect2D, Surface
from unilm_nav.engine.geometry import CameraIntrinsics, base_pose_to_matrix, heading_to_face, world_to_base
from unilm_nav.engine.geometry.ik import solve_position_ik
from unilm_nav.engine.geometry.occupancy import OccupancyGrid, footprints_collide
from unilm_nav.engine.robots import get_robot

SURFACE = Surface(Rect2D((0.0, 0.0), (0.6, 0.4), 0.0), 0.75)


def _anchor(category: str, xy, yaw: float = 0.0, half=(0.15, 0.05)):
    return SimpleNamespace(
        name=f"the_{category}",
        category=category,
        display_name=f"black {category}",
        yaw=yaw,
        position=(xy[0], xy[1], 0.9),
        footprint=Rect2D(tuple(xy), half, yaw),
        half_extents=(*half, 0.1),
    )


# -- relations ---------------------------------------------------------------------------------------
def test_viewer_left_is_front_turned_clockwise():
    assert left_of_front((0.0, -1.0)).tolist() == [-1.0, 0.0]  # viewer at -y looking +y: left is -x
    assert left_of_front((1.0, 0.0)).tolist() == [0.0, -1.0]  # viewer at +x looking -x: left is -y


def test_anchor_relations_around_a_monitor_facing_minus_y():
    monitor = _anchor("monitor", (0.0, 0.2))  # body -y = world -y: the screen faces -y
    camera = (0.0, -3.0)
    cases = {
        "in_front_of": ([(0.0, 0.0), (0.05, -0.1)], [(0.0, 0.35), (0.5, 0.0)]),
        "behind": ([(0.0, 0.33)], [(0.0, 0.0)]),
        "left_of": ([(-0.3, 0.2)], [(0.3, 0.2), (0.0, -0.1)]),
        "right_of": ([(0.3, 0.2)], [(-0.3, 0.2)]),
    }
    for kind, (inside, outside) in cases.items():
        relation = relation_for(kind, SURFACE, 0.05, camera, anchor=monitor)
        assert relation.front == (0.0, -1.0)
        assert relation.holds(np.array(inside)).all(), kind
        assert not relation.holds(np.array(outside)).any(), kind
        assert "black monitor" in relation.instruction("red cup", "desk")


def test_a_faced_anchor_keeps_its_face_but_a_round_one_faces_the_viewer():
    camera = (3.0, 0.0)
    monitor = relation_for("in_front_of", SURFACE, 0.05, camera, anchor=_anchor("monitor", (0.0, 0.0)))
    lamp = relation_for("in_front_of", SURFACE, 0.05, camera, anchor=_anchor("lamp", (0.0, 0.0)))
    assert monitor.front == (0.0, -1.0) and lamp.front == (1.0, 0.0)
    turned = relation_for("in_front_of", SURFACE, 0.05, camera, anchor=_anchor("laptop", (0.0, 0.0), yaw=0.3))
    assert turned.front == (0.0, -1.0)  # snapped to the nearest surface axis


@pytest.mark.parametrize(
    "corner,point",
    [
        ("bottom-left", (-0.5, -0.3)),
        ("bottom-right", (0.5, -0.3)),
        ("top-left", (-0.5, 0.3)),
        ("top-right", (0.5, 0.3)),
    ],
)
def test_corners_imagined_facing_the_monitor(corner, point):
    monitor = _anchor("monitor", (0.0, 0.3))
    relation = relation_for("corner", SURFACE, 0.05, (0.0, -3.0), anchor=monitor, corner=corner)
    assert relation.holds(np.array([point]))[0]
    others = [(-x, y) for x, y in [point]] + [(x, -y) for x, y in [point]] + [(0.0, 0.0)]
    assert not relation.holds(np.array(others)).any()
    assert relation.instruction("cake", "table").startswith(
        "imagine facing the black monitor, place the cake at"
    )


def test_corner_seen_from_the_robot_when_there_is_no_anchor():
    relation = relation_for("corner", SURFACE, 0.05, (0.0, 3.0), corner="bottom-left")  # robot at +y
    assert relation.front == (0.0, 1.0) and relation.viewpoint == "viewer"
    assert relation.holds(np.array([[0.5, 0.3]]))[0]  # near side is +y, the robot's left is +x
    assert (
        relation.instruction("cup", "table")
        == "as seen from where you stand, place the cup at the bottom-left corner of the table"
    )
    with pytest.raises(ValueError, match="needs an anchor"):
        relation_for("left_of", SURFACE, 0.05, (0.0, 3.0))
    with pytest.raises(ValueError, match="corner must be"):
        PlacementRelation("corner", (0, 0), (1, 1), 0.0, (0.0, -1.0), 0.05, corner="middle")


# -- view ----------------------------------------------------------------------------------------------
def test_view_scores_and_the_best_view():
    evidence = [
        ViewEvidence(900, 1000.0, 10000, 1.0, 1.0),  # 0.9 visible, direct path
        ViewEvidence(1000, 1000.0, 10000, 4.0, 1.0),  # fully visible, long detour: (1 + 0.5) / 4
        ViewEvidence(10, 10.0, 10000, 1.0, 1.0),  # a sliver: size factor 10 / 20
        ViewEvidence(1000, 1000.0, 10000),  # no feasible pose reachable
        ViewEvidence(900, 1000.0, 10000, 1.2, 1.0),  # ties view 0: the later one wins
    ]
    label = view_label(evidence)
    assert label.scores == (0.9, 0.375, 0.5, 0.0, 0.9)
    assert label.best_view == 4 and label.reachable == (True, True, True, False, True)
    assert label.scores[label.best_view] == max(label.scores)
    with pytest.raises(LabelError, match="no_visible_view"):
        view_label([ViewEvidence(0, 100.0, 10000, 1.0, 1.0)])


def test_projected_area_of_a_square_facing_the_camera():
    K = CameraIntrinsics(200.0, 200.0, 100.0, 100.0, 200, 200)
    square = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
    assert projected_area(square, np.eye(4), K) == pytest.approx(40.0 * 40.0)
    behind = square + [0.0, 0.3, 0.0]
    behind[:2, 2] = -1.0  # half of it behind the camera (its plane misses the camera): clipped, finite
    assert 0 < projected_area(behind, np.eye(4), K) < np.inf


# -- affordance ------------------------------------------------------------------------------------------
def test_pick_pixel_is_deep_inside_the_silhouette():
    v, u = np.mgrid[0:60, 0:80]
    mask = (u - 30) ** 2 + (v - 25) ** 2 <= 12**2
    mask[:, 30:] &= v[:, 30:] < 20  # not a disc: the deepest pixels are left of centre
    label = pick_affordance(mask, np.random.default_rng(0))
    depth = distance_inside(mask)
    assert mask[int(label.v), int(label.u)]
    assert depth[int(label.v), int(label.u)] >= 0.8 * depth.max()
    assert label.region_pixels == mask.sum()
    with pytest.raises(LabelError, match="too_small"):
        pick_affordance(np.zeros((10, 10), bool), np.random.default_rng(0))


def test_place_pixel_on_a_tabletop_seen_from_above():
    """A camera 1 m above a 0.8 x 0.6 m top at 0.75 m, looking straight down; a mug on it."""
    K = CameraIntrinsics(200.0, 200.0, 100.0, 100.0, 200, 200)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical x = world x, y = -world y, z = down
    T[:3, 3] = (0.0, 0.0, 1.75)
    v, u = np.mgrid[0:200, 0:200] + 0.5
    x, y = (u - 100) / 200, -(v - 100) / 200
    top = np.abs(x) <= 0.4
    top &= np.abs(y) <= 0.3
    mug = (x - 0.2) ** 2 + (y - 0.1) ** 2 <= 0.05**2
    entity = np.where(mug, 4, np.where(top, 3, -1)).astype(np.int32)
    depth = np.where(mug, 0.9, np.where(top, 1.0, 1.75)).astype(np.float32)
    surface = Surface(Rect2D((0.0, 0.0), (0.4, 0.3), 0.0), 0.75)
    relation = relation_for("on", surface, 0.05, (0.0, -3.0))
    for seed in range(5):
        label = place_affordance(
            entity, depth, K, T, 3, surface, [((0.2, 0.1), 0.06)], 0.04, relation, np.random.default_rng(seed)
        )
        px, py = (label.u - 100) / 200, -(label.v - 100) / 200
        assert abs(px) <= 0.4 - label.margin and abs(py) <= 0.3 - label.margin
        assert math.hypot(px - 0.2, py - 0.1) >= 0.06 + 0.04 + 0.02
    left = relation_for("corner", surface, 0.05, (0.0, -3.0), corner="bottom-left")
    label = place_affordance(entity, depth, K, T, 3, surface, [], 0.04, left, np.random.default_rng(0))
    assert left.holds(np.array([[(label.u - 100) / 200, -(label.v - 100) / 200]]))[0]
    with pytest.raises(LabelError, match="no_free_place"):
        place_affordance(
            entity,
            depth,
            K,
            T,
            3,
            surface,
            [],
            0.04,
            relation,
            np.random.default_rng(0),
            reachable=lambda points: np.zeros(len(points), dtype=bool),
        )


# -- base pose -----------------------------------------------------------------------------------------
def _open_room(obstacle: bool = False) -> OccupancyGrid:
    occupied = np.zeros((120, 120), dtype=bool)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    occupied[57:63, 57:63] = True  # a 0.3 m stand under the target at (3, 3)
    if obstacle:
        occupied[:, 72:] = True  # everything east of x = 3.6 m
    return OccupancyGrid(occupied, (0.0, 0.0), 0.05)


@pytest.mark.parametrize("robot_name", ["stretch", "b2z1"])
def test_feasible_poses_reach_face_and_fit(robot_name):
    robot = get_robot(robot_name)
    grid = _open_room(obstacle=True)
    clearance = clearance_map(grid)
    target = np.array([3.0, 3.0, 0.8])
    feasible = feasible_base_poses(robot, grid, clearance, target, np.random.default_rng(0))
    assert len(feasible) > 20 and feasible.counts["collision_free"] < feasible.counts["sampled"]
    assert not footprints_collide(
        grid, feasible.poses, robot.footprint_length, robot.footprint_width, 0.03, outside_occupied=True
    ).any()
    for pose, fraction in zip(feasible.poses[::7], feasible.fraction[::7]):
        local = world_to_base(base_pose_to_matrix(*pose), target)
        assert robot.reach_of(local) == pytest.approx(fraction * robot.arm.max_reach, abs=1e-6)
        assert pose[2] == pytest.approx(
            heading_to_face(pose[:2], target[:2], robot.arm.mount_angle), abs=1e-9
        )
        assert solve_position_ik(robot, local, tolerance_m=0.01).success
    view_pose = (2.5, 0.9, 0.0)
    field = path_length_field(grid, [view_pose[:2]], robot.agent_radius)
    label = choose_base_pose(robot, feasible, grid, field, base_pose_to_matrix(*view_pose), 0.05)
    assert label.reach_fraction == 0.75 and np.isfinite(label.path_length)
    assert len(label.feasible["poses_local"]) == len(label.feasible["poses_world"]) == len(feasible)
    assert [round(v, 3) for v in label.pose_local] in label.feasible["poses_local"]
    assert label.arm_lift == pytest.approx(0.8 + 0.05 + robot.arm.gripper_offset)
    x, y, _ = label.pose_local
    world = base_pose_to_matrix(*view_pose) @ np.array([x, y, 0.0, 1.0])
    assert world[:2] == pytest.approx(label.pose_world[:2], abs=1e-9)
    ok, poses = quick_reachable(robot, grid, clearance, target[None], np.random.default_rng(0))
    assert (
        ok[0]
        and not footprints_collide(
            grid, poses, robot.footprint_length, robot.footprint_width, 0.03, outside_occupied=True
        ).any()
    )


def test_unreachable_targets_are_rejected():
    robot = get_robot("stretch")
    grid = _open_room()
    clearance = clearance_map(grid)
    assert standing_distance(robot, 0.75, 0.8) == pytest.approx(0.75 * robot.arm.max_reach + 0.15)
    high = feasible_base_poses(robot, grid, clearance, np.array([3.0, 3.0, 2.5]), np.random.default_rng(0))
    assert len(high) == 0 and high.counts["ik_feasible"] == 0  # above the lift's travel
    field = np.full(grid.shape, np.inf)
    feasible = feasible_base_poses(
        robot, grid, clearance, np.array([3.0, 3.0, 0.8]), np.random.default_rng(0)
    )
    with pytest.raises(LabelError, match="base_pose_unreachable"):
        choose_base_pose(robot, feasible, grid, field, np.eye(4), 0.05)
    with pytest.raises(LabelError, match="no_feasible_base_pose"):
        choose_base_pose(robot, high, grid, field, np.eye(4), 0.05)
