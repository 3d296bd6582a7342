"""Named frames and the conversions between them (see docs/DESIGN conventions).

- World: metres, z up.
- Base (ROS REP-103): origin on the floor under the base centre, x forward, y left, z up.
- Camera (OpenCV optical): x right, y down, z forward.
- MuJoCo camera: looks down its -z, y up, x right.
"""

from __future__ import annotations

import numpy as np

# Rotation taking OpenCV optical axes to MuJoCo camera axes (and back: it is its own inverse).
# x stays, y and z flip sign.
_CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])


def mujoco_camera_rotation_to_opencv(R_world_mjcam: np.ndarray) -> np.ndarray:
    """World rotation of a MuJoCo camera (columns = its x, y, z axes in world) -> OpenCV camera rotation.

    This is the single place where the MuJoCo (-z forward, y up) and OpenCV (z forward, y down)
    camera conventions meet; everything else works in the OpenCV frame.
    """
    R = np.asarray(R_world_mjcam, dtype=np.float64).reshape(3, 3)
    return R @ _CV_FROM_MJ


def opencv_camera_rotation_to_mujoco(R_world_cvcam: np.ndarray) -> np.ndarray:
    """Inverse of :func:`mujoco_camera_rotation_to_opencv`."""
    R = np.asarray(R_world_cvcam, dtype=np.float64).reshape(3, 3)
    return R @ _CV_FROM_MJ


def pose_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a 3x3 rotation and a translation (metres)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def base_pose_to_matrix(x: float, y: float, theta: float) -> np.ndarray:
    """``T_world_base`` for a planar base pose (metres, radians CCW from world x)."""
    c, s = np.cos(theta), np.sin(theta)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (``T_a_b`` -> ``T_b_a``), using ``R^T`` rather than a general inverse."""
    T = np.asarray(T, dtype=np.float64).reshape(4, 4)
    R, t = T[:3, :3], T[:3, 3]
    return pose_matrix(R.T, -R.T @ t)


def transform_point(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``T_a_b @ p_b`` -> ``p_a``: a 3D point (metres) in frame b expressed in frame a.

    ``p`` may also be ``N x 3`` (one point per row); the result has the same shape.
    """
    T = np.asarray(T, dtype=np.float64).reshape(4, 4)
    points = np.asarray(p, dtype=np.float64)
    if points.shape[-1] != 3:
        raise ValueError(f"transform_point needs a 3-vector or N x 3 points, got shape {points.shape}")
    return points @ T[:3, :3].T + T[:3, 3]


def rigid_transform_problem(T: object, tol: float = 1e-4) -> str | None:
    """Why ``T`` is not a rigid 4x4 transform, or ``None`` if it is.

    Rigid means: shape 4x4, all finite, last row ``0 0 0 1``, ``R`` orthonormal
    (``|R^T R - I| <= tol``) and ``det R = +1`` (no reflection, no scale). Returned as text so
    that callers (episode loading, config checks) can name their own file and field around it.
    """
    try:
        M = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        return f"not numeric ({type(T).__name__})"
    if M.shape != (4, 4):
        return f"shape {M.shape}, expected (4, 4)"
    if not np.all(np.isfinite(M)):
        return "contains NaN or inf"
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        return f"last row {M[3].tolist()}, expected [0, 0, 0, 1]"
    R = M[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > tol:
        return f"rotation block is not orthonormal (max |R^T R - I| = {err:.3g} > {tol:g})"
    det = float(np.linalg.det(R))
    if det < 0:
        return f"rotation block is a reflection (det R = {det:.4f}, expected +1)"
    return None


def rotation_z(angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` radians counter-clockwise about +z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_y(angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` radians about +y (right-handed: +x turns towards -z)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# OpenCV optical axes of a camera looking along the base's +x with the image upright:
# optical x (right) = base -y, optical y (down) = base -z, optical z (forward) = base +x.
_BASE_FROM_FORWARD_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def optical_rotation(yaw: float, tilt: float) -> np.ndarray:
    """Rotation of an upright OpenCV camera in a z-up frame (base or world), from pan and tilt.

    ``yaw`` (radians) turns the viewing direction counter-clockwise from the frame's +x (0 looks
    along +x, ``pi/2`` along +y); ``tilt`` (radians) raises it: **negative looks down** (HomeRobot's
    head-tilt sign, so Stretch's navigation camera is ``tilt = -pi/6``). Roll is zero: image rows
    stay horizontal. Columns are the camera's x (right), y (down), z (forward) axes in the frame.
    """
    # rotation_y(-tilt) pitches +x up for tilt > 0 (+x turns towards +z).
    return rotation_z(yaw) @ rotation_y(-tilt) @ _BASE_FROM_FORWARD_OPTICAL


def rotation_to_quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a 3x3 rotation (MuJoCo's ``quat`` order), ``w >= 0``."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    trace = np.trace(R)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def mujoco_camera_pose_from_opencv(T_world_cvcam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (metres) and ``quat`` (w, x, y, z) for a MuJoCo camera placed at an OpenCV ``T_world_cam``.

    What scene builders pass to ``MjSpec`` camera ``pos`` / ``quat`` so that the rendered image
    is the one an OpenCV camera at ``T_world_cvcam`` would see.
    """
    T = np.asarray(T_world_cvcam, dtype=np.float64).reshape(4, 4)
    R_mj = opencv_camera_rotation_to_mujoco(T[:3, :3])
    return T[:3, 3].copy(), rotation_to_quaternion_wxyz(R_mj)


def opencv_pose_from_mujoco_camera(cam_xpos: np.ndarray, cam_xmat: np.ndarray) -> np.ndarray:
    """OpenCV ``T_world_cam`` of a compiled MuJoCo camera from ``data.cam_xpos[i]`` and ``data.cam_xmat[i]``."""
    R_mj = np.asarray(cam_xmat, dtype=np.float64).reshape(3, 3)
    return pose_matrix(mujoco_camera_rotation_to_opencv(R_mj), cam_xpos)
