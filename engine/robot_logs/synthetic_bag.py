"""Bags written from an episode the way a robot's drivers write them, with rosbags' own writers.

For the tests and the benchmark: the reader must get the episode back from a bag as awkward as a
real one. The robot stops at each of the K view poses for ``dwell_frames`` camera frames, drives to
the next in ``move_frames``, and after the last one drives on for ``tail_frames`` (so ``--before`` and
``--stride`` decide what is read). What a RealSense on a ROS robot publishes:

- ``/camera/color/image_raw`` (raw, ``rgb_encoding``) and ``.../compressed`` (image_transport's
  ``"rgb8; jpeg compressed bgr8"``) at ``camera_hz``, stamps jittered by up to ``jitter_s``;
  ``/camera/color/camera_info`` beside them (``K`` in OpenCV's pixel-centre convention);
- depth registered to colour in the colour optical frame, ``depth_offset_s`` after the RGB stamp:
  ``/camera/aligned_depth_to_color/image_raw`` (``16UC1`` mm), ``/camera/depth_registered/image``
  (``32FC1`` m) and ``.../image_raw/compressedDepth`` (``"16UC1; compressedDepth png"``);
- ``/tf``: ``odom -> base_link`` at ``odom_hz`` (wheel odometry) and ``map -> odom`` at ``map_hz`` (a
  localiser, drifting slowly); ``/tf_static`` (latched / transient local): ``base_link -> camera_link
  -> camera_color_optical_frame`` and the depth optical frame; ``/odom`` as traffic.

Every message is written in receive-time order with a realistic latency after its stamp. ``omit_tf``,
``camera_info=False``, ``depth_shift_s`` make the malformed bags the error tests read.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..geometry.frames import base_pose_to_matrix, invert_pose, rotation_to_quaternion_wxyz

STORAGES = ("sqlite3", "mcap", "ros1")
RGB_TOPIC, COMPRESSED_TOPIC = "/camera/color/image_raw", "/camera/color/image_raw/compressed"
COLOR_INFO_TOPIC = "/camera/color/camera_info"
DEPTH_TOPICS = {
    "16UC1": "/camera/aligned_depth_to_color/image_raw",
    "32FC1": "/camera/depth_registered/image",
    "compressedDepth": "/camera/aligned_depth_to_color/image_raw/compressedDepth",
}
CAMERA_FRAME, DEPTH_FRAME = "camera_color_optical_frame", "camera_depth_optical_frame"
NS = 1_000_000_000
# camera_link (x forward, y left, z up) -> its optical frame (x right, y down, z forward): columns are
# the optical axes in camera_link, the fixed rotation every ROS camera driver publishes.
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class BagSpec:
    """How to write the bag; defaults are a clean recording (see the module docstring)."""

    storage: str = "sqlite3"
    rgb_encoding: str | None = "rgb8"
    compressed_format: str | None = "png"
    depth_encodings: tuple[str, ...] = ("16UC1", "32FC1")
    compressed_depth: bool = False
    camera_hz: float = 30.0
    dwell_frames: int = 9
    move_frames: int = 6
    tail_frames: int = 12
    jitter_s: float = 0.003
    depth_offset_s: float = 0.004
    odom_hz: float = 100.0
    map_hz: float = 50.0
    start_sec: int = 1_700_000_000
    seed: int = 0
    omit_tf: tuple[str, ...] = ()  # child frames never published, e.g. ("odom",): no map -> odom
    camera_info: bool = True
    camera_info_size: tuple[int, int] | None = None  # (width, height) written instead of the image's
    depth_shift_s: float = 0.0
    depth_frame: str = CAMERA_FRAME  # DEPTH_FRAME: depth not registered to the colour image
    receive_offset_s: float = (
        0.0  # added to every receive time: stamps on a simulator's clock, received in wall time
    )


@dataclass(frozen=True)
class WrittenBag:
    path: Path
    view_stamps_ns: tuple[int, ...]  # the RGB stamps of the K frames taken at the episode's view poses
    stride: int  # camera frames between two view frames
    start_ns: int  # the bag's first receive time (``--before`` seconds count from it)
    messages: int
    frames: int  # camera frames on each image topic


class _Writer:
    """rosbags' ROS 1 or ROS 2 writer behind one interface: connections by topic, messages by type name."""

    def __init__(self, path: Path, storage: str):
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.ros1 = storage == "ros1"
        if self.ros1:
            from rosbags.rosbag1 import Writer

            self.ts = get_typestore(
                Stores.ROS1_NOETIC
            )  # Noetic's store lacks tf2_msgs: its one-line definition
            self.ts.register(
                get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            )
            self.writer = Writer(path)
            self.writer.set_compression(Writer.CompressionFormat.LZ4)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            self.ts = get_typestore(Stores.ROS2_HUMBLE)
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer(path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.connections: dict[str, object] = {}
        self.count = 0

    def add(self, topic: str, msgtype: str, latched: bool = False) -> None:
        if self.ros1:
            self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=self.ts, latching=1 if latched else None
            )
            return
        from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

        never = QosTime(0, 0)
        qos = (
            [
                Qos(
                    QosHistory.KEEP_LAST,
                    1,
                    QosReliability.RELIABLE,
                    QosDurability.TRANSIENT_LOCAL,
                    never,
                    never,
                    QosLiveliness.AUTOMATIC,
                    never,
                    False,
                )
            ]
            if latched
            else []
        )
        self.connections[topic] = self.writer.add_connection(
            topic, msgtype, typestore=self.ts, offered_qos_profiles=qos
        )

    def msg(self, msgtype: str, *args, **kwargs):
        return self.ts.types[msgtype](*args, **kwargs)

    def header(self, stamp_ns: int, frame: str):
        time = self.msg("builtin_interfaces/msg/Time", *divmod(int(stamp_ns), NS))
        return (
            self.msg("std_msgs/msg/Header", 0, time, frame)
            if self.ros1
            else self.msg("std_msgs/msg/Header", time, frame)
        )

    def write(self, topic: str, log_ns: int, message) -> None:
        serialize = self.ts.serialize_ros1 if self.ros1 else self.ts.serialize_cdr
        self.writer.write(self.connections[topic], int(log_ns), serialize(message, message.__msgtype__))
        self.count += 1

    def transform(self, stamp_ns: int, parent: str, child: str, T: np.ndarray):
        w, x, y, z = rotation_to_quaternion_wxyz(T[:3, :3])
        t = T[:3, 3]
        transform = self.msg(
            "geometry_msgs/msg/Transform",
            self.msg("geometry_msgs/msg/Vector3", *map(float, t)),
            self.msg("geometry_msgs/msg/Quaternion", float(x), float(y), float(z), float(w)),
        )
        return self.msg("geometry_msgs/msg/TransformStamped", self.header(stamp_ns, parent), child, transform)


def _encoded_rgb(rgb: np.ndarray, encoding: str) -> np.ndarray:
    if encoding == "mono8":
        return np.round(rgb.astype(np.float64) @ [0.299, 0.587, 0.114]).astype(np.uint8)[:, :, None]
    channels = rgb[:, :, ::-1] if encoding.startswith("bgr") else rgb
    if encoding.endswith("a8"):
        channels = np.concatenate([channels, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=2)
    return np.ascontiguousarray(channels)


class _Motion:
    """The base's planar pose in ``map`` over time: still at each view pose, straight lines between them."""

    def __init__(self, poses, dwell_windows, drive_on_until_ns: int):
        times, keys = [], []
        for (x, y, yaw), (start, end) in zip(poses, dwell_windows):
            times += [start, end]
            keys += [(x, y, yaw), (x, y, yaw)]
        x, y, yaw = keys[-1]
        times.append(drive_on_until_ns)
        keys.append((x + 0.5 * math.cos(yaw), y + 0.5 * math.sin(yaw), yaw + 0.6))
        self.times = np.asarray(times, dtype=np.float64)
        keys = np.asarray(keys)
        self.keys = np.column_stack([keys[:, 0], keys[:, 1], np.unwrap(keys[:, 2])])

    def T_map_base(self, t_ns: int) -> np.ndarray:
        return base_pose_to_matrix(*(float(np.interp(t_ns, self.times, self.keys[:, i])) for i in range(3)))


def T_map_odom(t_ns: int, start_ns: int) -> np.ndarray:
    """A localiser's correction drifting 1 cm/s and 0.01 rad/s from ``(0.3, -0.2, 0.05)``."""
    s = (t_ns - start_ns) / NS
    return base_pose_to_matrix(0.3 + 0.01 * s, -0.2 + 0.005 * s, 0.05 + 0.01 * s)


def write_robot_bag(episode, path: str | Path, spec: BagSpec = BagSpec()) -> WrittenBag:
    """Write ``episode`` (its views, intrinsics, camera mount and base poses) as a robot's bag at ``path``."""
    import cv2

    if spec.storage not in STORAGES:
        raise ValueError(f"BagSpec.storage must be one of {STORAGES}, got {spec.storage!r}")
    path = Path(path)
    rng = np.random.default_rng(spec.seed)
    obs = episode.observations
    K, cycle, period = len(obs), spec.dwell_frames + spec.move_frames, NS / spec.camera_hz
    view_frames = [k * cycle + spec.dwell_frames // 2 for k in range(K)]
    n_frames = view_frames[-1] + 1 + spec.tail_frames
    t0 = spec.start_sec * NS + 200_000_000  # tf and the static tree start 0.2 s before the first image
    nominal = [int(t0 + n * period) for n in range(n_frames)]
    windows = [
        (nominal[k * cycle] - period / 2, nominal[k * cycle + spec.dwell_frames - 1] + period / 2)
        for k in range(K)
    ]
    end_ns = nominal[-1] + int(0.3 * NS)
    motion = _Motion([o.base_pose for o in obs], windows, end_ns)
    T_base_cam = obs[0].T_base_cam
    T_base_link = T_base_cam @ invert_pose(
        np.block([[R_LINK_OPTICAL, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]])
    )
    T_link_optical = np.eye(4)
    T_link_optical[:3, :3] = R_LINK_OPTICAL
    T_link_depth = T_link_optical.copy()
    T_link_depth[1, 3] = -0.015  # the depth imager sits 15 mm to the colour camera's right

    w = _Writer(path, spec.storage)
    events: list[tuple[int, int, str, tuple]] = []  # (receive ns, order, kind, args): written sorted
    events.append((spec.start_sec * NS, 0, "tf_static", ()))
    for rate, child in ((spec.odom_hz, "base_link"), (spec.map_hz, "odom")):
        for i in range(int((end_ns - spec.start_sec * NS) / NS * rate)):
            stamp = int(spec.start_sec * NS + i * NS / rate + rng.uniform(-1e6, 1e6))
            events.append((stamp + int(rng.uniform(0.5e6, 2e6)), len(events), "tf", (stamp, child)))
            if child == "base_link" and i % 2 == 0:
                events.append((stamp + int(rng.uniform(1e6, 3e6)), len(events), "odom", (stamp,)))
    rgb_stamps = []
    for n, t in enumerate(nominal):
        stamp = int(t + rng.uniform(-spec.jitter_s, spec.jitter_s) * NS)
        depth_stamp = int(stamp + (spec.depth_offset_s + spec.depth_shift_s + rng.uniform(-5e-4, 5e-4)) * NS)
        rgb_stamps.append(stamp)
        view = min(n // cycle, K - 1)
        events.append((stamp + int(rng.uniform(20e6, 35e6)), len(events), "rgb", (stamp, view)))
        events.append((depth_stamp + int(rng.uniform(20e6, 35e6)), len(events), "depth", (depth_stamp, view)))

    w.add("/tf_static", "tf2_msgs/msg/TFMessage", latched=True)
    w.add("/tf", "tf2_msgs/msg/TFMessage")
    w.add("/odom", "nav_msgs/msg/Odometry")
    rgb_raw = (
        {k: _encoded_rgb(o.rgb, spec.rgb_encoding).reshape(-1) for k, o in enumerate(obs)}
        if spec.rgb_encoding
        else {}
    )
    if spec.rgb_encoding:
        w.add(RGB_TOPIC, "sensor_msgs/msg/Image")
    compressed = {}
    if spec.compressed_format:
        w.add(COMPRESSED_TOPIC, "sensor_msgs/msg/CompressedImage")
        ext, params = (
            (".png", []) if spec.compressed_format == "png" else (".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95])
        )
        compressed = {
            k: cv2.imencode(ext, o.rgb[:, :, ::-1], params)[1].reshape(-1) for k, o in enumerate(obs)
        }
    if spec.camera_info:
        w.add(COLOR_INFO_TOPIC, "sensor_msgs/msg/CameraInfo")
    depth_names = list(spec.depth_encodings) + (["compressedDepth"] if spec.compressed_depth else [])
    for name in depth_names:
        w.add(
            DEPTH_TOPICS[name],
            "sensor_msgs/msg/CompressedImage" if name == "compressedDepth" else "sensor_msgs/msg/Image",
        )
    depth_mm = {
        k: np.where(np.isfinite(o.depth), np.round(o.depth * 1000.0), 0).astype(np.uint16)
        for k, o in enumerate(obs)
    }
    depth_png = (
        {
            k: np.concatenate(
                [
                    np.frombuffer(struct.pack("<iff", 0, 0.0, 0.0), np.uint8),
                    cv2.imencode(".png", mm)[1].reshape(-1),
                ]
            )
            for k, mm in depth_mm.items()
        }
        if spec.compressed_depth
        else {}
    )

    def image(stamp, frame, encoding, pixels, width, height):
        step = pixels.size * pixels.dtype.itemsize // height
        data = pixels.reshape(-1).view(np.uint8)
        return w.msg("sensor_msgs/msg/Image", w.header(stamp, frame), height, width, encoding, 0, step, data)

    for log_ns, _, kind, args in sorted(events):
        log_ns += int(spec.receive_offset_s * NS)
        if kind == "tf_static":
            transforms = [
                w.transform(spec.start_sec * NS, "base_link", "camera_link", T_base_link),
                w.transform(spec.start_sec * NS, "camera_link", CAMERA_FRAME, T_link_optical),
                w.transform(spec.start_sec * NS, "camera_link", DEPTH_FRAME, T_link_depth),
            ]
            w.write(
                "/tf_static",
                log_ns,
                w.msg(
                    "tf2_msgs/msg/TFMessage", [t for t in transforms if t.child_frame_id not in spec.omit_tf]
                ),
            )
        elif kind == "tf" and args[1] not in spec.omit_tf:
            stamp, child = args
            T_odom = T_map_odom(stamp, spec.start_sec * NS)
            T = invert_pose(T_odom) @ motion.T_map_base(stamp) if child == "base_link" else T_odom
            w.write(
                "/tf",
                log_ns,
                w.msg(
                    "tf2_msgs/msg/TFMessage",
                    [w.transform(stamp, "odom" if child == "base_link" else "map", child, T)],
                ),
            )
        elif kind == "odom":
            w.write(
                "/odom",
                log_ns,
                _odometry(
                    w,
                    args[0],
                    invert_pose(T_map_odom(args[0], spec.start_sec * NS)) @ motion.T_map_base(args[0]),
                ),
            )
        elif kind == "rgb":
            stamp, view = args
            o = obs[view]
            height, width = o.rgb.shape[:2]
            if spec.rgb_encoding:
                w.write(
                    RGB_TOPIC,
                    log_ns,
                    image(stamp, CAMERA_FRAME, spec.rgb_encoding, rgb_raw[view], width, height),
                )
            if spec.compressed_format:
                fmt = f"rgb8; {'png' if spec.compressed_format == 'png' else 'jpeg'} compressed bgr8"
                w.write(
                    COMPRESSED_TOPIC,
                    log_ns,
                    w.msg(
                        "sensor_msgs/msg/CompressedImage",
                        w.header(stamp, CAMERA_FRAME),
                        fmt,
                        compressed[view],
                    ),
                )
            if spec.camera_info:
                w.write(COLOR_INFO_TOPIC, log_ns, _camera_info(w, stamp, o.intrinsics, spec.camera_info_size))
        elif kind == "depth":
            stamp, view = args
            o = obs[view]
            height, width = o.depth.shape
            for name in depth_names:
                if name == "compressedDepth":
                    message = w.msg(
                        "sensor_msgs/msg/CompressedImage",
                        w.header(stamp, spec.depth_frame),
                        "16UC1; compressedDepth png",
                        depth_png[view],
                    )
                else:
                    pixels = (
                        depth_mm[view] if name == "16UC1" else np.ascontiguousarray(o.depth, dtype=np.float32)
                    )
                    message = image(stamp, spec.depth_frame, name, pixels, width, height)
                w.write(DEPTH_TOPICS[name], log_ns, message)
    w.writer.close()
    return WrittenBag(
        path,
        tuple(rgb_stamps[n] for n in view_frames),
        cycle,
        min(e[0] for e in events) + int(spec.receive_offset_s * NS),
        w.count,
        n_frames,
    )


def _camera_info(w: _Writer, stamp: int, intrinsics, size: tuple[int, int] | None = None):
    """``CameraInfo`` of our intrinsics, ``K`` and ``P`` in OpenCV's convention (half a pixel less than ours)."""
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx - 0.5, intrinsics.cy - 0.5
    k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
    p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = w.msg("sensor_msgs/msg/RegionOfInterest", 0, 0, 0, 0, False)
    width, height = size or (intrinsics.width, intrinsics.height)
    return w.msg(
        "sensor_msgs/msg/CameraInfo",
        w.header(stamp, CAMERA_FRAME),
        height,
        width,
        "plumb_bob",
        np.zeros(5),
        k,
        np.eye(3).reshape(-1),
        p,
        0,
        0,
        roi,
    )


def _odometry(w: _Writer, stamp: int, T_odom_base: np.ndarray):
    v3, q = w.ts.types["geometry_msgs/msg/Vector3"], rotation_to_quaternion_wxyz(T_odom_base[:3, :3])
    pose = w.msg(
        "geometry_msgs/msg/Pose",
        w.msg("geometry_msgs/msg/Point", *map(float, T_odom_base[:3, 3])),
        w.msg("geometry_msgs/msg/Quaternion", float(q[1]), float(q[2]), float(q[3]), float(q[0])),
    )
    twist = w.msg("geometry_msgs/msg/Twist", v3(0.0, 0.0, 0.0), v3(0.0, 0.0, 0.0))
    return w.msg(
        "nav_msgs/msg/Odometry",
        w.header(stamp, "odom"),
        "base_link",
        w.msg("geometry_msgs/msg/PoseWithCovariance", pose, np.zeros(36)),
        w.msg("geometry_msgs/msg/TwistWithCovariance", twist, np.zeros(36)),
    )
