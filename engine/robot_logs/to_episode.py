"""A standard episode folder from a robot's bag: K synced RGB-D frames, their camera, their poses from tf.

``run(cfg)`` reads the bag once (``bag_reader``), pairs each RGB frame with the depth frame nearest in
stamp within ``SYNC_TOLERANCE_S`` (10 ms: a 30 Hz camera's two streams sit a few ms apart, and a
tolerance over half the frame period would pair any offset; frames without a partner are skipped and
counted), picks K pairs (the newest before ``--before``, ``--stride`` apart),
reads their pixels back, turns them into ``View`` objects (``frames_to_views``: where the frame and
pixel conventions are converted) and writes the episode through ``make_episode`` (every check of the
public API, the camera-mount check included) and ``save_episode``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from .bag_reader import (
    CAMERA_INFO_TYPE,
    BagContents,
    ImageHeader,
    check_topic,
    open_bag,
    read_image,
    scan_bag,
)
from .defaults import DEFAULT_BASE_FRAME, SYNC_TOLERANCE_S, TF_MAX_GAP_S, TF_NEAREST_TOLERANCE_S
from .errors import BagError, CameraInfoError, StampSyncError
from .frames_to_views import views_from_frames
from .images import IMAGE_TYPES
from .tf_tree import NANOSECONDS


@dataclass(frozen=True)
class BagEpisodeConfig:
    """``unilm-nav bag to-episode``: which bag and topics, which frames, which K views, the task, where.

    ``before``: seconds from the bag's start (``"12.5"``) or an absolute stamp after ``@``
    (``"@1700000012.5"``); only frames stamped at or before it are taken (default: the bag's end).
    ``stride``: the K views are the newest synced frames, every ``stride``-th one counting back.
    ``world_frame`` ``None``: ``map`` if the tf tree has it, else ``odom``. ``camera_frame`` ``None``:
    the RGB header's ``frame_id``. ``camera_info_topic`` ``None``: ``camera_info`` beside the RGB topic.
    """

    bag: str
    rgb_topic: str
    depth_topic: str
    out: str = ""  # read_episode does not need it
    task: str = "pick"
    object_name: str = ""
    receptacle_name: str = ""
    instruction: str = ""
    robot: str = "stretch"
    camera_info_topic: str | None = None
    views: int = 5
    stride: int = 1
    before: str | None = None
    world_frame: str | None = None
    base_frame: str = DEFAULT_BASE_FRAME
    camera_frame: str | None = None
    sync_tolerance_s: float = SYNC_TOLERANCE_S
    tf_tolerance_s: float = TF_NEAREST_TOLERANCE_S
    tf_max_gap_s: float = TF_MAX_GAP_S
    depth_format: str = "npy"
    overwrite: bool = False
    episode_id: str = ""


@dataclass(frozen=True)
class BagEpisodeReport:
    """What :func:`run` wrote and from what: the folder, the episode, the chosen stamps, counts, warnings."""

    out: Path | None  # None until written (read_episode)
    episode: object  # engine.episode.Episode
    stamps_ns: tuple[int, ...]
    rgb_frames: int
    depth_frames: int
    synced_frames: int
    world_frame: str
    camera_frame: str
    warnings: tuple[str, ...] = ()

    def summary(self) -> str:
        span = (self.stamps_ns[-1] - self.stamps_ns[0]) / NANOSECONDS
        return (
            f"wrote {self.out or '(not written)'}: {len(self.stamps_ns)} views over {span:.2f} s, {self.camera_frame} in "
            f"{self.world_frame}; {self.synced_frames} of {self.rgb_frames} RGB frames synced with the "
            f"{self.depth_frames} depth frames"
        )


def default_camera_info_topic(image_topic: str) -> str:
    """``camera_info`` beside an image topic, as image_transport names it (``/cam/image_raw[/compressed]``)."""
    parts = image_topic.rstrip("/").split("/")
    if parts[-1] in ("compressed", "compressedDepth", "theora", "zstd"):
        parts = parts[:-1]
    return "/".join(parts[:-1] + ["camera_info"])


def parse_before(text: str | None, bag: Path, start_ns: int, end_ns: int) -> int:
    """``--before`` as an absolute stamp in nanoseconds (see :class:`BagEpisodeConfig`)."""
    if text is None:
        return end_ns + 60 * NANOSECONDS  # no bound (images may be stamped after their receive time)
    absolute = text.startswith("@")
    try:
        seconds = Decimal(text[1:] if absolute else text)
    except InvalidOperation:
        seconds = Decimal("NaN")
    if not seconds.is_finite():
        raise BagError(
            bag, "--before", f"{text!r} is not seconds (from the bag's start) or @stamp (absolute)"
        )
    return int(seconds * NANOSECONDS) + (0 if absolute else start_ns)


def pair_frames(
    rgb: list[ImageHeader], depth: list[ImageHeader], tolerance_ns: int
) -> list[tuple[ImageHeader, ImageHeader]]:
    """Each RGB frame with the depth frame nearest in stamp, if within ``tolerance_ns``; oldest first."""
    depth_stamps = np.asarray([d.stamp_ns for d in depth], dtype=np.int64)
    pairs = []
    for frame in rgb if depth else ():
        i = int(np.searchsorted(depth_stamps, frame.stamp_ns))
        near = [j for j in (i - 1, i) if 0 <= j < len(depth)]
        j = min(near, key=lambda j: abs(int(depth_stamps[j]) - frame.stamp_ns))
        if abs(int(depth_stamps[j]) - frame.stamp_ns) <= tolerance_ns:
            pairs.append((frame, depth[j]))
    return pairs


def _nearest_offset_ms(rgb: list[ImageHeader], depth: list[ImageHeader]) -> float:
    depth_stamps = np.asarray([d.stamp_ns for d in depth], dtype=np.int64)
    return min(float(np.min(np.abs(depth_stamps - f.stamp_ns))) for f in rgb) / 1e6


def choose_frames(
    pairs: list, views: int, stride: int, before_ns: int, cfg: BagEpisodeConfig, contents: BagContents
) -> list[tuple[ImageHeader, ImageHeader]]:
    """The ``views`` newest synced pairs stamped at or before ``before_ns``, ``stride`` apart, oldest first."""
    bag = contents.path
    rgb, depth = contents.images[cfg.rgb_topic], contents.images[cfg.depth_topic]
    if not pairs:
        raise StampSyncError(
            bag,
            f"{cfg.rgb_topic} and {cfg.depth_topic}",
            f"no RGB frame has a depth frame within {cfg.sync_tolerance_s * 1e3:g} ms of its stamp "
            f"(nearest {_nearest_offset_ms(rgb, depth):.1f} ms; {len(rgb)} RGB, {len(depth)} depth "
            "frames): are both streams from one camera, stamped by one clock? (--sync-tolerance-ms)",
        )
    first, day = pairs[0][0].stamp_ns, 86_400 * NANOSECONDS
    if (
        cfg.before is not None
        and not cfg.before.startswith("@")
        and not (contents.start_ns - day < first < contents.end_ns + day)
    ):
        raise StampSyncError(
            bag,
            "--before",
            f"{cfg.before} s counts from the bag's first receive time "
            f"{contents.start_ns / NANOSECONDS:.3f} s, but the images are stamped "
            f"{first / NANOSECONDS:.3f} s, on another clock (simulation time?): "
            "give an image stamp, --before @STAMP",
        )
    before = [p for p in pairs if p[0].stamp_ns <= before_ns]
    chosen = before[::-1][::stride][:views][::-1]
    if len(chosen) < views:
        when = "" if cfg.before is None else f" stamped at or before --before {cfg.before}"
        raise StampSyncError(
            bag,
            f"{cfg.rgb_topic} and {cfg.depth_topic}",
            f"{len(before)} synced RGB-D frames{when} ({len(pairs)} in all, of {len(rgb)} RGB): "
            f"{views} views {stride} frames apart need {(views - 1) * stride + 1}",
        )
    return chosen


def read_episode(cfg: BagEpisodeConfig) -> BagEpisodeReport:
    """Read the bag, choose and check the K frames: the ``Episode`` in memory (``out`` is ``None``; ``cfg.out``
    unused), for a caller that hands it to ``Navigator.run`` without a folder."""
    from ..episode import Task

    bag = Path(cfg.bag)
    task = Task(
        cfg.task, cfg.object_name, cfg.receptacle_name, cfg.instruction
    )  # bad task: refused before reading
    if cfg.views < 1 or cfg.stride < 1:
        raise BagError(
            bag, "--views/--stride", f"must be positive, got {cfg.views} views, stride {cfg.stride}"
        )
    info_topic = cfg.camera_info_topic or default_camera_info_topic(cfg.rgb_topic)
    with open_bag(bag) as reader:
        check_topic(reader, bag, cfg.rgb_topic, IMAGE_TYPES, "--rgb-topic")
        check_topic(reader, bag, cfg.depth_topic, IMAGE_TYPES, "--depth-topic")
        check_topic(
            reader,
            bag,
            info_topic,
            (CAMERA_INFO_TYPE,),
            "--camera-info-topic"
            + ("" if cfg.camera_info_topic else " (default: camera_info beside --rgb-topic)"),
            CameraInfoError,
        )
        contents = scan_bag(
            reader,
            bag,
            [cfg.rgb_topic, cfg.depth_topic],
            [info_topic],
            nearest_tolerance_ns=int(cfg.tf_tolerance_s * NANOSECONDS),
            max_gap_ns=int(cfg.tf_max_gap_s * NANOSECONDS),
        )
        pairs = pair_frames(
            contents.images[cfg.rgb_topic],
            contents.images[cfg.depth_topic],
            int(cfg.sync_tolerance_s * NANOSECONDS),
        )
        before_ns = parse_before(cfg.before, bag, contents.start_ns, contents.end_ns)
        chosen = choose_frames(pairs, cfg.views, cfg.stride, before_ns, cfg, contents)
        images = [(read_image(reader, bag, rgb), read_image(reader, bag, depth)) for rgb, depth in chosen]
    views, world_frame, camera_frame, warnings = views_from_frames(cfg, contents, chosen, images, info_topic)
    episode = _episode(cfg, bag, task, views, world_frame, camera_frame, info_topic)
    return BagEpisodeReport(
        None,
        episode,
        tuple(rgb.stamp_ns for rgb, _ in chosen),
        len(contents.images[cfg.rgb_topic]),
        len(contents.images[cfg.depth_topic]),
        len(pairs),
        world_frame,
        camera_frame,
        warnings,
    )


def write_episode(cfg: BagEpisodeConfig, report: BagEpisodeReport) -> BagEpisodeReport:
    """Save ``report``'s episode to ``cfg.out`` (``episode.json`` last); the report with ``out`` set."""
    from ..episode import save_episode

    out = Path(cfg.out)
    if not cfg.out:
        raise BagError(cfg.bag, "--out", "give the folder to write the episode to")
    if out.exists() and not out.is_dir():
        raise BagError(out, "--out", "is a file; give a folder for the episode")
    try:
        saved = save_episode(report.episode, out, depth_format=cfg.depth_format, overwrite=cfg.overwrite)
    except FileExistsError:
        raise BagError(out, "--out", "already holds an episode; pass --overwrite to replace it") from None
    return dataclasses.replace(report, out=saved)


def run(cfg: BagEpisodeConfig) -> BagEpisodeReport:
    """``unilm-nav bag to-episode``: :func:`read_episode`, then :func:`write_episode` to ``cfg.out``."""
    return write_episode(cfg, read_episode(cfg))


def _episode(
    cfg: BagEpisodeConfig, bag: Path, task, views, world_frame: str, camera_frame: str, info_topic: str
):
    from ..api_inputs import make_episode
    from ..episode import EpisodeError

    try:
        episode = make_episode(task, cfg.robot, views, world_frame=world_frame, episode_id=cfg.episode_id)
    except EpisodeError as exc:
        raise BagError(
            bag, f"{exc.field} (views oldest first, {camera_frame} in {world_frame})", exc.problem
        ) from None
    source = {
        "bag": str(bag),
        "rgb_topic": cfg.rgb_topic,
        "depth_topic": cfg.depth_topic,
        "camera_info_topic": info_topic,
        "camera_frame": camera_frame,
        "base_frame": cfg.base_frame,
        "stride": cfg.stride,
        "before": cfg.before,
        "sync_tolerance_s": cfg.sync_tolerance_s,
    }
    return dataclasses.replace(episode, extras={**episode.extras, "source": source})
