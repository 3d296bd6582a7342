"""A contact sheet of a few scenes, for eyeballing the generator after a change: per scene, one view
from a high room corner (ceiling drawn) and one from above (ceiling hidden), with labels.

    python -c "from unilm_nav.data_gen.scenes.preview import contact_sheet; contact_sheet(range(6), 'sheet.png')"
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .registry import build_scene, list_families
from .types import SceneInfo


def corner_view(info: SceneInfo) -> tuple[np.ndarray, np.ndarray]:
    """(eye, target) for a camera near the ceiling in the room corner farthest from the furniture."""
    room = info.room
    inset, eye_z = 0.25, room.wall_height - 0.25
    corners = [
        (x, y)
        for x in (room.x_min + inset, room.x_max - inset)
        for y in (room.y_min + inset, room.y_max - inset)
    ]
    furniture = np.array([e.position[:2] for e in info.receptacles]).reshape(-1, 2)
    centroid = furniture.mean(axis=0) if len(furniture) else np.zeros(2)
    eye_xy = max(corners, key=lambda c: float(np.linalg.norm(np.asarray(c) - centroid)))
    target = 0.8 * centroid + 0.2 * np.asarray(room.centre)
    return np.array([*eye_xy, eye_z]), np.array([*target, 0.3])


def overview_views(info: SceneInfo, width: int, height: int):
    """The two (T_world_cam, intrinsics, geom_groups) views a contact sheet shows of one scene."""
    from ..render import CameraIntrinsics, look_at

    eye, target = corner_view(info)
    corner = (look_at(eye, target), CameraIntrinsics.from_fovy(np.radians(60.0), width, height), (0, 1, 2, 3))
    span = max(info.room.size[0] * height / width, info.room.size[1]) + 2 * info.room.wall_thickness
    fovy = 30.0  # narrow, from high up: little perspective, so furniture tops stay over their footprints
    top_z = 0.5 * span / np.tan(np.radians(fovy / 2)) * 1.05 + info.room.wall_height
    top_intr = CameraIntrinsics.from_fovy(np.radians(fovy), width, height)
    top = (look_at((0.0, 0.0, top_z), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0)), top_intr, (0, 1, 2))
    return [corner, top]


def _label(image: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    pil = Image.fromarray(image)
    draw = ImageDraw.Draw(pil)
    draw.rectangle([0, 0, 8 + 6 * len(text), 14], fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(pil)


def contact_sheet(
    seeds: Iterable[int],
    out_png: str | Path,
    family: str | None = None,
    index: int = 0,
    width: int = 320,
    height: int = 240,
) -> Path:
    """Render scenes ``(family, seed, index)`` for each seed (``family=None`` cycles through all
    registered families) and save one PNG grid: a row per scene, corner view then top view."""
    from PIL import Image

    from ..render import SceneRenderer

    rows = []
    families = list_families()
    for k, seed in enumerate(seeds):
        name = family or families[k % len(families)]
        scene = build_scene(name, int(seed), index)
        with SceneRenderer(scene.model, width, height) as renderer:
            tiles = [
                renderer.render(
                    scene.data, T, intrinsics, depth=False, segmentation=False, geom_groups=groups
                ).rgb
                for T, intrinsics, groups in overview_views(scene.info, width, height)
            ]
        counts = f"{len(scene.info.receptacles)}R {len(scene.info.objects)}O {len(scene.info.anchors)}A"
        tiles[0] = _label(tiles[0], f"{name} seed={seed} idx={index} {counts}")
        rows.append(np.concatenate(tiles, axis=1))
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(rows, axis=0)).save(out)
    return out
