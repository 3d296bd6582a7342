"""Opening a bag with rosbags' ``AnyReader`` and reading what an episode needs from it in one pass.

A bag is a ROS 1 ``.bag`` file, a ROS 2 bag folder (``metadata.yaml`` beside sqlite3 ``.db3`` or
``.mcap`` files), or one bare ``.db3`` / ``.mcap`` file. Message definitions come from the bag; a
ROS 2 bag recorded without them (Humble's sqlite3 bags) is read with Humble's type store.

:func:`scan_bag` reads every message on the asked topics once, keeping only the image headers (stamp,
frame, encoding, the bag's log time), every camera info and the whole tf tree, so memory does not
grow with the bag; :func:`read_image` reads a chosen image's pixels back by its log time.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import BagError, BagTopicError
from .images import IMAGE_TYPES
from .tf_tree import NANOSECONDS, TfTree, frame_name

CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")  # ROS 2 / ROS 1 (and ROS 1's older tf package)
TF_TOPIC, TF_STATIC_TOPIC = "/tf", "/tf_static"


def stamp_ns(header: Any) -> int:
    """A ``std_msgs/Header``'s stamp as integer nanoseconds (ROS 1's ``secs``/``nsecs`` arrive as ``sec``/``nanosec``)."""
    return int(header.stamp.sec) * NANOSECONDS + int(header.stamp.nanosec)


def storage_name(path: Path) -> str:
    """``ROS 1``, ``ROS 2 sqlite3`` or ``ROS 2 mcap``: how the bag at ``path`` stores its messages."""
    if path.suffix == ".bag":
        return "ROS 1"
    files = [path] if path.is_file() else sorted(path.iterdir())
    kinds = sorted(
        {{".db3": "sqlite3", ".mcap": "mcap"}[f.suffix] for f in files if f.suffix in (".db3", ".mcap")}
    )
    return "ROS 2 " + ("+".join(kinds) or "(no storage file)")


@contextlib.contextmanager
def open_bag(path: str | Path) -> Iterator[Any]:
    """An open ``AnyReader`` on the bag at ``path``; a missing or unreadable bag is a :class:`BagError`."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    bag = Path(path)
    if not bag.exists():
        raise BagError(
            bag, "file", "does not exist; give a ROS 1 .bag file or a ROS 2 bag folder (metadata.yaml)"
        )
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise BagError(
            bag,
            "metadata.yaml",
            "missing: a ROS 2 bag is the folder `ros2 bag record` wrote, "
            "with metadata.yaml beside its .db3 / .mcap files",
        )
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, FileNotFoundError, OSError, KeyError, ValueError) as exc:
        raise BagError(bag, "file", f"cannot be read as a bag: {exc}") from None
    try:
        yield reader
    finally:
        reader.close()


def peek_header(raw: bytes, ros1: bool) -> tuple[int, str]:
    """``(stamp ns, frame_id)`` of a serialised message that starts with a ``std_msgs/Header``, without
        deserialising the rest: an image's pixels would be copied for nothing (the reading times are in
    docs/own_robot.md, "From a robot's bag").

        ROS 1: ``uint32 seq, uint32 secs, uint32 nsecs, uint32 length, frame bytes``. ROS 2 (CDR): a 4-byte
        encapsulation header (its second byte 1: little-endian, 0: big-endian), ``int32 sec, uint32 nanosec,
        uint32 length`` (counting a closing NUL), frame bytes. :func:`read_image` checks the stamp against
        rosbags' full deserialisation.
    """
    if ros1:
        _, sec, nanosec, length = struct.unpack_from("<IIII", raw, 0)
        return sec * NANOSECONDS + nanosec, bytes(raw[16 : 16 + length]).decode()
    order = "<" if raw[1] == 1 else ">"
    sec, nanosec, length = struct.unpack_from(order + "iII", raw, 4)
    return sec * NANOSECONDS + nanosec, bytes(raw[16 : 16 + max(length - 1, 0)]).decode()


@dataclass(frozen=True)
class ImageHeader:
    """One image message's header and where it sits in the bag; its pixels are read on demand."""

    topic: str
    msgtype: str
    stamp_ns: int
    log_ns: int
    frame_id: str
    connection: Any = field(compare=False, repr=False)


@dataclass
class BagContents:
    """What :func:`scan_bag` kept: image headers and camera infos by topic, the tf tree, the bag's span."""

    path: Path
    start_ns: int
    end_ns: int
    images: dict[str, list[ImageHeader]]
    camera_infos: dict[str, list[tuple[int, Any]]]  # topic -> (stamp ns, CameraInfo message), by stamp
    tf: TfTree


def topic_types(reader: Any) -> dict[str, tuple[str, int]]:
    """topic -> (message type, message count), every topic of the bag."""
    return {name: (info.msgtype or "?", info.msgcount) for name, info in sorted(reader.topics.items())}


def check_topic(
    reader: Any,
    bag: Path,
    topic: str,
    allowed: Sequence[str],
    flag: str,
    error: type[BagError] = BagTopicError,
) -> None:
    """Refuse a topic that is absent, of another type or empty (``error``), listing the bag's topics of the right type."""
    topics = topic_types(reader)
    candidates = [name for name, (msgtype, _) in topics.items() if msgtype in allowed] or ["none"]
    kinds = " or ".join(t.replace("/msg/", "/") for t in allowed)
    if topic not in topics:
        raise error(
            bag, topic, f"no such topic in the bag ({flag}); its {kinds} topics: {', '.join(candidates)}"
        )
    msgtype, count = topics[topic]
    if msgtype not in allowed:
        raise error(
            bag, topic, f"is {msgtype}, but {flag} needs {kinds}; such topics: {', '.join(candidates)}"
        )
    if count == 0:
        raise error(bag, topic, "holds no message")


def scan_bag(
    reader: Any,
    bag: Path,
    image_topics: Sequence[str],
    info_topics: Sequence[str],
    *,
    nearest_tolerance_ns: int,
    max_gap_ns: int,
) -> BagContents:
    """One pass over the image, camera-info and tf topics (checked with :func:`check_topic` first)."""
    wanted = set(image_topics) | set(info_topics) | {TF_TOPIC, TF_STATIC_TOPIC}
    connections = [c for c in reader.connections if c.topic in wanted]
    images: dict[str, list[ImageHeader]] = {topic: [] for topic in image_topics}
    infos: dict[str, list[tuple[int, Any]]] = {topic: [] for topic in info_topics}
    tf = TfTree(str(bag), nearest_tolerance_ns=nearest_tolerance_ns, max_gap_ns=max_gap_ns)
    for connection, log_ns, raw in reader.messages(connections=connections):
        topic, msgtype = connection.topic, connection.msgtype
        if topic in images and msgtype in IMAGE_TYPES:
            stamp, frame = peek_header(raw, ros1=not reader.is2)
            images[topic].append(
                ImageHeader(topic, msgtype, stamp, int(log_ns), frame_name(frame), connection)
            )
        elif topic in infos and msgtype == CAMERA_INFO_TYPE:
            msg = reader.deserialize(raw, msgtype)
            infos[topic].append((stamp_ns(msg.header), msg))
        elif topic in (TF_TOPIC, TF_STATIC_TOPIC) and msgtype in TF_TYPES:
            for transform in reader.deserialize(raw, msgtype).transforms:
                t, q = transform.transform.translation, transform.transform.rotation
                tf.add(
                    transform.header.frame_id,
                    transform.child_frame_id,
                    stamp_ns(transform.header),
                    (t.x, t.y, t.z),
                    (q.x, q.y, q.z, q.w),
                    static=topic == TF_STATIC_TOPIC,
                )
    for frames in images.values():
        frames.sort(key=lambda f: f.stamp_ns)
    for messages in infos.values():
        messages.sort(key=lambda m: m[0])
    return BagContents(bag, int(reader.start_time), int(reader.end_time), images, infos, tf)


def read_image(reader: Any, bag: Path, header: ImageHeader) -> Any:
    """The message of ``header``, read back by its log time (an indexed seek in sqlite3, MCAP and ROS 1 bags)."""
    for _, _, raw in reader.messages(
        connections=[header.connection], start=header.log_ns, stop=header.log_ns + 1
    ):
        msg = reader.deserialize(raw, header.msgtype)
        if stamp_ns(msg.header) == header.stamp_ns:
            return msg
    raise BagTopicError(
        bag,
        header.topic,
        f"the message stamped {header.stamp_ns} ns (read at {header.log_ns}) cannot be read back",
    )
