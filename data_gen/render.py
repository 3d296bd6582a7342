"""Offscreen RGB, metric depth and segmentation from an OpenCV camera pose and pinhole intrinsics.

Why not a model camera: MuJoCo cameras are defined by a vertical field of view and a centred
principal point, and a free ``MjvCamera`` cannot roll. Instead, after ``mjv_updateScene`` this module
overwrites the scene's GL camera (position, forward, up, and the near-plane frustum) so the OpenGL
projection equals the pinhole ``u = fx X/Z + cx``, ``v = fy Y/Z + cy`` for any fx, fy, cx, cy and any
image shape (portrait 480x640 included), and points the headlight along the new view. Pixel
coordinates are continuous from the top-left image corner (pixel (0, 0) spans [0, 1) x [0, 1)), so a
centred principal point is ``cx = W / 2``, ``cy = H / 2``: the convention of the engine's
``CameraIntrinsics`` (``unilm_nav.engine.geometry.camera``), which is the intrinsics type used here.

Outputs: ``rgb`` H x W x 3 uint8; ``depth`` H x W float32 metres along the optical axis (z-depth,
what ``mujoco.Renderer`` returns after undoing its reversed-z projection), 0 where nothing was hit;
``segmentation`` H x W int32 geom id per pixel, -1 for background. One ``mujoco.Renderer`` (and GL
context) is created per ``SceneRenderer`` and reused for every view.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from unilm_nav.engine.offscreen import prepare_offscreen_rendering

prepare_offscreen_rendering()  # MUJOCO_GL=egl, and Triton before any GL context (see engine.offscreen)

import mujoco
import numpy as np
from unilm_nav.engine.geometry.camera import CameraIntrinsics
from unilm_nav.engine.geometry.frames import opencv_camera_rotation_to_mujoco

__all__ = ["CameraIntrinsics", "RenderedView", "SceneRenderer", "look_at", "project_points"]


@dataclass(frozen=True)
class RenderedView:
    """One rendered view and the camera that produced it (``T_world_cam`` OpenCV, 4x4)."""

    rgb: np.ndarray | None
    depth: np.ndarray | None
    segmentation: np.ndarray | None
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_cam`` (OpenCV: x right, y down, z forward) of a camera at ``eye`` looking at ``target``
    (world, m) with the image's up as close to ``up`` as possible."""
    eye, target = np.asarray(eye, dtype=float), np.asarray(target, dtype=float)
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=float)
    if abs(float(z @ up)) > 0.999 * np.linalg.norm(up):  # looking along "up": pick any image up
        up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


class SceneRenderer:
    """Renders any number of views of one model with one reused ``mujoco.Renderer``.

    ``geom_groups`` are the geom groups drawn (see ``scenes.builder``: 0 structure, 1 furniture,
    2 movable things, 3 ceiling); drop 3 for views from above the room. Use as a context manager or
    call ``close()``; the GL context is freed there.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int,
        height: int,
        *,
        geom_groups: tuple[int, ...] = (0, 1, 2, 3),
        shadows: bool = True,
    ) -> None:
        if width <= 0 or height <= 0:
            raise ValueError(f"SceneRenderer: width and height must be > 0 px, got {width} x {height}")
        # The offscreen framebuffer must hold the image; growing it on the model is harmless.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.model, self.width, self.height = model, int(width), int(height)
        try:
            self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
        except mujoco.FatalError as error:
            # MuJoCo picks its GL backend when it is first imported, from MUJOCO_GL at that moment.
            raise RuntimeError(
                f"SceneRenderer: no OpenGL context ({error}). MuJoCo chose its backend when first "
                f"imported (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} now); on a headless machine import "
                "unilm_nav.data_gen.render (or set MUJOCO_GL=egl) before anything imports mujoco"
            ) from error
        self._geom_groups = tuple(geom_groups)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()  # a free camera; its pose is overwritten per view
        self._shadows = shadows

    def __enter__(self) -> SceneRenderer:  # noqa: PYI034 - py3.10 target has no typing.Self
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _set_view(
        self, data: mujoco.MjData, T_world_cam: np.ndarray, K: CameraIntrinsics, geom_groups: tuple[int, ...]
    ) -> None:
        if (K.width, K.height) != (self.width, self.height):
            raise ValueError(
                f"SceneRenderer: intrinsics are for {K.width} x {K.height} px but this renderer draws "
                f"{self.width} x {self.height}; make a renderer of that size or rescale the intrinsics"
            )
        T = np.asarray(T_world_cam, dtype=float)
        if T.shape != (4, 4):
            raise ValueError(f"SceneRenderer: T_world_cam must be 4x4, got shape {T.shape}")
        self._option.geomgroup[:] = 0
        for group in geom_groups:
            self._option.geomgroup[group] = 1
        self._renderer.update_scene(data, camera=self._camera, scene_option=self._option)
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self._shadows
        R_mj = opencv_camera_rotation_to_mujoco(T[:3, :3])  # columns: MuJoCo camera x, y (up), z (back)
        forward, up, pos = -R_mj[:, 2], R_mj[:, 1], T[:3, 3]
        near = self.model.vis.map.znear * self.model.stat.extent  # what mujoco.Renderer decodes depth with
        far = self.model.vis.map.zfar * self.model.stat.extent
        for gl_camera in scene.camera:  # both eyes: mono rendering averages them
            gl_camera.pos[:] = pos
            gl_camera.forward[:] = forward
            gl_camera.up[:] = up
            gl_camera.orthographic = 0
            gl_camera.frustum_near, gl_camera.frustum_far = near, far
            # glFrustum(center - width, center + width, bottom, top) at the near plane, GL y up:
            gl_camera.frustum_center = near * (K.width / 2 - K.cx) / K.fx
            gl_camera.frustum_width = near * K.width / (2 * K.fx)
            gl_camera.frustum_top = near * K.cy / K.fy
            gl_camera.frustum_bottom = -near * (K.height - K.cy) / K.fy
        for light in scene.lights[: scene.nlight]:
            if light.headlight:
                light.pos[:] = pos
                light.dir[:] = forward

    def render(
        self,
        data: mujoco.MjData,
        T_world_cam: np.ndarray,
        intrinsics: CameraIntrinsics,
        *,
        rgb: bool = True,
        depth: bool = True,
        segmentation: bool = True,
        geom_groups: tuple[int, ...] | None = None,
    ) -> RenderedView:
        """Render the requested images of ``data``'s current state from one OpenCV camera;
        ``geom_groups`` overrides the renderer's default for this view."""
        if self._renderer is None:
            raise RuntimeError("SceneRenderer.render called after close()")
        self._set_view(
            data, T_world_cam, intrinsics, self._geom_groups if geom_groups is None else tuple(geom_groups)
        )
        r = self._renderer
        rgb_image = depth_image = seg_image = None
        if rgb:
            r.disable_depth_rendering()
            r.disable_segmentation_rendering()
            rgb_image = r.render().copy()
        if depth:
            r.enable_depth_rendering()
            depth_image = r.render().astype(np.float32, copy=True)
            r.disable_depth_rendering()
            far = self.model.vis.map.zfar * self.model.stat.extent
            depth_image[~np.isfinite(depth_image) | (depth_image >= 0.999 * far)] = 0.0
        if segmentation:
            r.enable_segmentation_rendering()
            pair = r.render()
            r.disable_segmentation_rendering()
            is_geom = pair[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            seg_image = np.where(is_geom, pair[..., 0], -1).astype(np.int32)
        return RenderedView(rgb_image, depth_image, seg_image, intrinsics, np.array(T_world_cam, dtype=float))


def project_points(
    points_world: np.ndarray, T_world_cam: np.ndarray, intrinsics: CameraIntrinsics
) -> np.ndarray:
    """N x 3 world points -> N x 3 (u, v, z) with pixels from the top-left corner and z-depth in m."""
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=float))
    p = np.asarray(points_world, dtype=float).reshape(-1, 3) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    u = intrinsics.fx * p[:, 0] / p[:, 2] + intrinsics.cx
    v = intrinsics.fy * p[:, 1] / p[:, 2] + intrinsics.cy
    return np.stack([u, v, p[:, 2]], axis=1)
