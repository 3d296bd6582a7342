"""Write the checked-in LeRobot fixtures with LeRobot itself, from a real MuJoCo episode.

Run once per LeRobot release, each installed apart from the project's venv (lerobot pins an older torch),
with the venv's Python:

    pip install --no-deps --target /tmp/lr033 lerobot==0.3.3 jsonlines   # writes codebase v2.1
    pip install --no-deps --target /tmp/lr044 lerobot==0.4.4             # writes codebase v3.0
    MUJOCO_GL=egl PYTHONPATH=/tmp/lr033 python tests/data/lerobot/make_fixtures.py
    MUJOCO_GL=egl PYTHONPATH=/tmp/lr044 python tests/data/lerobot/make_fixtures.py

The episode is the smoke split's Stretch pick leg at quarter size (120 x 160 portrait), the same scene the
bag tests render at half size. Each ``stretch_vX.Y`` folder is a LeRobot dataset of two episodes; episode 1
holds the leg's five views (and, in v2.1, a marker frame between each: the view's colours inverted, which a
wrong ``--stride`` would pick). ``expected.json`` holds what the reader must give back (SHA-256 of each view's
pixels, its poses and intrinsics, the replay pipeline's result on the original episode; the same for both
versions) and ``answers.jsonl`` the recorded answers that result was computed with.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
FPS = 10
TASKS = ("drive to the cabinet", "pick up the yellow cereal box from the cabinet")
RESULT_FIELDS = (
    "selected_view",
    "affordance_pixel",
    "target_base",
    "target_world",
    "local_pose",
    "world_pose",
    "arm_reach",
    "arm_lift",
)


def mujoco_leg():
    from unilm_nav.eval.episodes import EpisodeSettings, regenerate
    from unilm_nav.eval.splits import get_split

    spec = next(s for s in get_split("smoke") if s.robot == "stretch" and s.kind == "pick")
    return regenerate(spec, EpisodeSettings(image_scale=0.25)).legs[0]


def quaternion_xyzw(R: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method), w >= 0."""
    trace = np.trace(R)
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i], q[j], q[k] = s / 4, (R[j, i] + R[i, j]) / s, (R[k, i] + R[i, k]) / s
    q = np.asarray(q) * (1 if q[3] >= 0 else -1)
    return (q / np.linalg.norm(q)).tolist()


def joints(k: int) -> list[float]:
    return [0.8 + 0.01 * k, 0.1, 0.0, 0.05]  # lift, arm, wrist yaw, gripper: a Stretch standing by


def write_answers(path: Path, labels) -> None:
    pose = labels.base_pose
    rows = [
        {"_meta": {"grammar": labels.point_format}},
        {"stage": "view_selection", "text": json.dumps({"ID": labels.view.best_view})},
        {"stage": "affordance", "text": labels.answer_text},
        {
            "stage": "base_pose",
            "text": json.dumps(
                {
                    "x": pose.pose_local[0],
                    "y": pose.pose_local[1],
                    "arm_reach": pose.arm_reach,
                    "arm_lift": pose.arm_lift,
                }
            ),
        },
    ]
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")


def sha256(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


def expected(leg, answers: Path) -> dict:
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.pipeline import Pipeline
    from unilm_nav.engine.pipeline_config import get_preset

    episode = leg.episode
    result = Pipeline(
        create_backend("replay", BackendConfig(answers=str(answers))), get_preset("default")
    ).run(episode)
    assert result.ok, result.failure
    views = []
    for obs in episode.observations:
        K = obs.intrinsics
        views.append(
            {
                "rgb_sha256": sha256(obs.rgb),
                "depth_m_float32_sha256": sha256(obs.depth.astype(np.float32)),
                "depth_mm_uint16_sha256": sha256(np.round(obs.depth * 1000).astype(np.uint16)),
                "intrinsics": [K.fx, K.fy, K.cx, K.cy, K.width, K.height],
                "T_world_cam": np.asarray(obs.T_world_cam, dtype=np.float64).tolist(),
                "base_pose": list(map(float, obs.base_pose)),
            }
        )
    return {
        "task": {
            "kind": episode.task.kind,
            "object": episode.task.object_name,
            "receptacle": episode.task.receptacle_name,
        },
        "robot": episode.robot,
        "views": views,
        "result": {name: _plain(getattr(result, name)) for name in RESULT_FIELDS},
    }


def _plain(value):
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_plain(v) for v in value]
    return float(value) if isinstance(value, (float, np.floating)) else value


def write_v21(root: Path, leg) -> None:
    """Codebase v2.1 (lerobot 0.3.3): inline PNG colour and 16-bit depth, the colour again as H.264 video,
    the camera pose as xyz + quaternion (float32), the base pose inside observation.state."""
    import lerobot.datasets.lerobot_dataset as lerobot_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    lerobot_dataset.encode_video_frames = functools.partial(
        lerobot_dataset.encode_video_frames, vcodec="h264"
    )
    obs = leg.episode.observations
    H, W = obs[0].rgb.shape[:2]
    state_names = ["base_x", "base_y", "base_theta", "lift", "arm", "wrist_yaw", "gripper"]
    features = {
        "observation.images.head": {
            "dtype": "image",
            "shape": (H, W, 3),
            "names": ["height", "width", "channel"],
        },
        "observation.images.head_depth": {
            "dtype": "image",
            "shape": (H, W, 1),
            "names": ["height", "width", "channel"],
        },
        "observation.images.head_h264": {
            "dtype": "video",
            "shape": (H, W, 3),
            "names": ["height", "width", "channel"],
        },
        "observation.camera_pose": {
            "dtype": "float32",
            "shape": (7,),
            "names": ["x", "y", "z", "qx", "qy", "qz", "qw"],
        },
        "observation.state": {"dtype": "float32", "shape": (7,), "names": state_names},
        "action": {"dtype": "float32", "shape": (7,), "names": state_names},
    }
    dataset = LeRobotDataset.create("unilm-nav/stretch_v2.1", FPS, features, root=root, robot_type="stretch")

    def frame(k: int, invert: bool = False) -> dict:
        o = obs[k]
        state = np.asarray([*o.base_pose, *joints(k)], dtype=np.float32)
        T = np.asarray(o.T_world_cam, dtype=np.float64)
        return {
            "observation.images.head": 255 - o.rgb if invert else o.rgb,
            "observation.images.head_depth": Image.fromarray(np.round(o.depth * 1000).astype(np.uint16)),
            "observation.images.head_h264": 255 - o.rgb if invert else o.rgb,
            "observation.camera_pose": np.asarray([*T[:3, 3], *quaternion_xyzw(T[:3, :3])], dtype=np.float32),
            "observation.state": state,
            "action": state,
        }

    for k in (4, 3, 2):
        dataset.add_frame(frame(k), task=TASKS[0])
    dataset.save_episode()
    for k in range(5):
        dataset.add_frame(frame(k), task=TASKS[1])
        if k < 4:
            dataset.add_frame(frame(k, invert=True), task=TASKS[1])
    dataset.save_episode()


def write_v30(root: Path, leg) -> None:
    """Codebase v3.0 (lerobot 0.4.4): the colour as AV1 video (LeRobot's default codec), depth as a float32
    metres array, the camera pose as a 4x4 matrix and the base pose as (x, y, theta), float64."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    obs = leg.episode.observations
    H, W = obs[0].rgb.shape[:2]
    features = {
        "observation.images.head": {
            "dtype": "video",
            "shape": (H, W, 3),
            "names": ["height", "width", "channels"],
        },
        "observation.depth": {"dtype": "float32", "shape": (H, W), "names": ["height", "width"]},
        "observation.camera_pose": {"dtype": "float64", "shape": (16,), "names": None},
        "observation.base_pose": {"dtype": "float64", "shape": (3,), "names": ["x", "y", "theta"]},
        "observation.state": {
            "dtype": "float32",
            "shape": (4,),
            "names": ["lift", "arm", "wrist_yaw", "gripper"],
        },
        "action": {"dtype": "float32", "shape": (4,), "names": ["lift", "arm", "wrist_yaw", "gripper"]},
    }
    dataset = LeRobotDataset.create("unilm-nav/stretch_v3.0", FPS, features, root=root, robot_type="stretch")

    def frame(k: int, task: str) -> dict:
        o = obs[k]
        return {
            "observation.images.head": o.rgb,
            "observation.depth": o.depth.astype(np.float32),
            "observation.camera_pose": np.asarray(o.T_world_cam, dtype=np.float64).reshape(16),
            "observation.base_pose": np.asarray(o.base_pose, dtype=np.float64),
            "observation.state": np.asarray(joints(k), dtype=np.float32),
            "action": np.asarray(joints(k), dtype=np.float32),
            "task": task,
        }

    for k in (4, 3):
        dataset.add_frame(frame(k, TASKS[0]))
    dataset.save_episode()
    for k in range(5):
        dataset.add_frame(frame(k, TASKS[1]))
    dataset.save_episode()
    dataset.finalize()


def main() -> None:
    import lerobot
    from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION

    leg = mujoco_leg()
    folder = HERE / f"stretch_{CODEBASE_VERSION}"
    shutil.rmtree(folder, ignore_errors=True)
    {"v2.1": write_v21, "v3.0": write_v30}[CODEBASE_VERSION](folder, leg)
    # LeRobot's PNG staging folder: the images are embedded in the Parquet by now
    shutil.rmtree(folder / "images", ignore_errors=True)
    write_answers(HERE / "answers.jsonl", leg.labels)
    (HERE / "expected.json").write_text(json.dumps(expected(leg, HERE / "answers.jsonl"), indent=1) + "\n")
    print(f"wrote {folder} with lerobot {getattr(lerobot, '__version__', '?')} (codebase {CODEBASE_VERSION})")


if __name__ == "__main__":
    main()
