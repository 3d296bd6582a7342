"""The result picture: the K views with the chosen one framed, the red dot, the pose on a top-down map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .episode import Episode
from .overlay import draw_red_dot, draw_view_id
from .pipeline_result import PipelineResult


def _arrow(ax, x, y, theta, colour, label, length=0.35):
    ax.arrow(
        x,
        y,
        length * math.cos(theta),
        length * math.sin(theta),
        head_width=0.08,
        color=colour,
        length_includes_head=True,
        label=label,
    )


def draw_view_panel(ax, rgb: np.ndarray, index: int, chosen: bool, pixel, title: str) -> None:
    """One remembered view on ``ax``: its ID drawn as the model saw it, the red dot at ``pixel`` (u, v)
    on the chosen view (skipped when missing or not finite), a red frame and "(chosen)" on that one."""
    image = draw_view_id(rgb, index)
    if chosen and pixel is not None and all(math.isfinite(v) for v in pixel):
        image = draw_red_dot(image, *pixel)
    ax.imshow(image)
    ax.set_xticks([]), ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_edgecolor("red" if chosen else "grey")
        spine.set_linewidth(4 if chosen else 1)
    ax.set_title(title + (" (chosen)" if chosen else ""), fontsize=9, color="red" if chosen else "black")


def draw_result(episode: Episode, result: PipelineResult, path: str | Path, note: str = "") -> Path:
    """Write a PNG summarising one pipeline run (Agg backend: no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = episode.num_views
    fig = plt.figure(figsize=(2.2 * k + 4.5, 6.4))
    grid = fig.add_gridspec(2, k + 2)
    for i, obs in enumerate(episode.observations):
        chosen = i == result.selected_view
        draw_view_panel(fig.add_subplot(grid[0, i]), obs.rgb, i, chosen, result.affordance_pixel, f"view {i}")
    ax = fig.add_subplot(grid[:, k:])
    for i, obs in enumerate(episode.observations):
        x, y, theta = obs.base_pose
        _arrow(
            ax, x, y, theta, "red" if i == result.selected_view else "grey", "views" if i == 0 else None, 0.25
        )
        ax.annotate(str(i), (x, y), fontsize=8, textcoords="offset points", xytext=(-8, -10))
    if result.target_world is not None:
        ax.plot(result.target_world[0], result.target_world[1], "r*", markersize=14, label="target")
    if result.world_pose is not None:
        x, y, theta = result.world_pose
        robot = episode.robot_config
        c, s = math.cos(theta), math.sin(theta)
        half_l, half_w = robot.footprint_length / 2, robot.footprint_width / 2
        corners = np.array(
            [[half_l, half_w], [-half_l, half_w], [-half_l, -half_w], [half_l, -half_w], [half_l, half_w]]
        )
        world = corners @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.plot(world[:, 0], world[:, 1], "b-", label="goal footprint")
        _arrow(ax, x, y, theta, "blue", "goal heading (base forward)")
        _arrow(ax, x, y, theta + robot.arm.mount_angle, "orange", "arm direction", length=robot.arm.max_reach)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    status = "ok" if result.ok else f"FAILED at {result.failed_stage}: {result.failure[:80]}"
    ax.set_title(f"{result.preset}: {status}" + (f"\n{note}" if note else ""), fontsize=9)
    task = episode.task
    fig.suptitle(f"{task.kind} {task.object_name} / {task.receptacle_name} ({episode.robot})", fontsize=11)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
