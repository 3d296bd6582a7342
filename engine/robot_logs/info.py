"""``unilm-nav bag info BAG``: what a bag holds, to choose the topics and frames of ``bag to-episode``.

Topics with their type, count and mean rate; for image topics the first message's encoding, size and
frame; for camera-info topics the image size; the tf tree (each edge static or dynamic, its rate).
Reads every tf message and the first message of each image topic, nothing else.
"""

from __future__ import annotations

from pathlib import Path

from .bag_reader import (
    CAMERA_INFO_TYPE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    open_bag,
    scan_bag,
    stamp_ns,
    storage_name,
    topic_types,
)
from .images import IMAGE_TYPE, IMAGE_TYPES
from .tf_tree import NANOSECONDS


def _first(reader, topic: str):
    connections = [c for c in reader.connections if c.topic == topic]
    for connection, _, raw in reader.messages(connections=connections):
        return reader.deserialize(raw, connection.msgtype)
    return None


def run_info(bag: str | Path) -> dict:
    """The bag's summary as a JSON-ready dict (``format_info`` prints it)."""
    path = Path(bag)
    with open_bag(path) as reader:
        start, end = int(reader.start_time), int(reader.end_time)
        duration = max(end - start, 1) / NANOSECONDS
        topics = []
        for topic, (msgtype, count) in topic_types(reader).items():
            row = {"topic": topic, "type": msgtype, "count": count, "rate_hz": round(count / duration, 1)}
            if msgtype in IMAGE_TYPES + (CAMERA_INFO_TYPE,) and count:
                msg = _first(reader, topic)
                row["frame_id"] = str(msg.header.frame_id)
                if msgtype == IMAGE_TYPE:
                    row.update(encoding=str(msg.encoding), width=int(msg.width), height=int(msg.height))
                elif msgtype in IMAGE_TYPES:
                    row["format"] = str(msg.format)
                else:
                    row.update(width=int(msg.width), height=int(msg.height))
                row["first_stamp_ns"] = stamp_ns(msg.header)
            topics.append(row)
        tf_topics = [t for t in (TF_TOPIC, TF_STATIC_TOPIC) if t in reader.topics]
        contents = scan_bag(reader, path, [], [], nearest_tolerance_ns=0, max_gap_ns=0) if tf_topics else None
    edges = (
        []
        if contents is None
        else [
            {
                "parent": e.parent,
                "child": e.child,
                "static": e.static,
                "samples": len(e.stamps),
                "rate_hz": round(e.rate_hz, 1),
            }
            for e in sorted(contents.tf.edges.values(), key=lambda e: (e.parent, e.child))
        ]
    )
    return {
        "bag": str(path),
        "storage": storage_name(path),
        "start_ns": start,
        "end_ns": end,
        "duration_s": round((end - start) / NANOSECONDS, 3),
        "messages": sum(t["count"] for t in topics),
        "topics": topics,
        "tf": edges,
    }


def format_info(info: dict) -> str:
    """Plain text of :func:`run_info`'s dict, one topic and one tf edge a line."""
    start = divmod(info["start_ns"], NANOSECONDS)
    head = (
        f"{info['bag']}: {info['storage']}, {info['duration_s']:.2f} s from {start[0]}.{start[1]:09d}, "
        f"{info['messages']} messages"
    )
    lines = [head, "topics:"]
    width = max([len(t["topic"]) for t in info["topics"]] + [5])
    for t in info["topics"]:
        detail = ""
        if "encoding" in t:
            detail = f"  {t['encoding']} {t['width']}x{t['height']} in {t['frame_id']!r}"
        elif "format" in t:
            detail = f"  {t['format']!r} in {t['frame_id']!r}"
        elif "width" in t:
            detail = f"  {t['width']}x{t['height']} in {t['frame_id']!r}"
        lines.append(
            f"  {t['topic']:<{width}}  {t['type']:<32} {t['count']:>6}  {t['rate_hz']:>6.1f} Hz{detail}"
        )
    lines.append("tf:" if info["tf"] else "tf: none (no /tf or /tf_static)")
    for e in info["tf"]:
        kind = "static" if e["static"] else f"{e['rate_hz']:.1f} Hz, {e['samples']} samples"
        lines.append(f"  {e['parent']} -> {e['child']}  ({kind})")
    return "\n".join(lines)
