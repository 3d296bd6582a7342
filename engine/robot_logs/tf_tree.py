"""A tf tree read from a bag's ``/tf`` and ``/tf_static``, looked up at a stamp as tf2 would.

Each ``geometry_msgs/TransformStamped`` with parent ``header.frame_id`` and ``child_frame_id`` gives
``T_parent_child``: the child frame's pose in the parent (metres; rotation a unit quaternion, ROS's
``x, y, z, w`` order). :meth:`TfTree.lookup` composes the edges along the path between two frames.
A dynamic edge is interpolated between its two samples around the stamp (translation linearly, the
rotation by slerp, as tf2 does); before its first or after its last sample the nearest one is taken
if it lies within ``nearest_tolerance_ns`` (tf2 refuses any extrapolation, which loses the first and
last image of every bag), else the lookup fails. A gap over ``max_gap_ns`` between two samples is not
bridged: odometry missing for a second is not a straight line. Static edges hold at every stamp.

Leading slashes (ROS 1's ``/base_link``) are dropped from frame names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .defaults import TF_MAX_GAP_S, TF_NEAREST_TOLERANCE_S
from .errors import TfLookupError

NANOSECONDS = 1_000_000_000


def frame_name(name: str) -> str:
    return str(name).lstrip("/")


def quaternion_xyzw_to_rotation(q: np.ndarray) -> np.ndarray:
    """3x3 rotation of a quaternion ``(x, y, z, w)`` (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def slerp(q0: np.ndarray, q1: np.ndarray, fraction: float) -> np.ndarray:
    """Unit quaternion a ``fraction`` of the way from ``q0`` to ``q1`` along the shorter arc."""
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    if float(np.dot(q0, q1)) < 0.0:
        q1 = -q1
    # The angle between the two 4-vectors from atan2, not arccos(dot): arccos loses half the digits near 1,
    # which is where consecutive tf samples sit.
    angle = 2.0 * np.arctan2(np.linalg.norm(q1 - q0), np.linalg.norm(q1 + q0))
    if angle < 1e-9:
        q = q0 + fraction * (q1 - q0)
        return q / np.linalg.norm(q)
    return (np.sin((1 - fraction) * angle) * q0 + np.sin(fraction * angle) * q1) / np.sin(angle)


def _matrix(translation: np.ndarray, q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quaternion_xyzw_to_rotation(q)
    T[:3, 3] = translation
    return T


@dataclass
class _Edge:
    """One parent -> child link: its samples sorted by stamp (one sample, any stamp, if static)."""

    parent: str
    child: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    translations: list[tuple[float, float, float]] = field(default_factory=list)
    rotations: list[tuple[float, float, float, float]] = field(default_factory=list)
    _arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._arrays is None:
            order = np.argsort(np.asarray(self.stamps, dtype=np.int64), kind="stable")
            self._arrays = (
                np.asarray(self.stamps, dtype=np.int64)[order],
                np.asarray(self.translations, dtype=np.float64)[order],
                np.asarray(self.rotations, dtype=np.float64)[order],
            )
        return self._arrays

    @property
    def rate_hz(self) -> float:
        stamps = self.arrays()[0]
        span = (stamps[-1] - stamps[0]) / NANOSECONDS if len(stamps) > 1 else 0.0
        return (len(stamps) - 1) / span if span > 0 else 0.0


class TfTree:
    """``T_parent_child`` samples of every edge; ``lookup(target, source, stamp)`` gives ``T_target_source``."""

    def __init__(
        self,
        bag: str,
        *,
        nearest_tolerance_ns: int = int(TF_NEAREST_TOLERANCE_S * NANOSECONDS),
        max_gap_ns: int = int(TF_MAX_GAP_S * NANOSECONDS),
    ):
        self.bag, self.nearest_tolerance_ns, self.max_gap_ns = bag, nearest_tolerance_ns, max_gap_ns
        self.edges: dict[str, _Edge] = {}  # by child: tf is a tree, so a frame has one parent

    def add(
        self, parent: str, child: str, stamp_ns: int, translation, rotation_xyzw, *, static: bool
    ) -> None:
        parent, child = frame_name(parent), frame_name(child)
        edge = self.edges.get(child)
        if edge is not None and edge.parent != parent:
            raise TfLookupError(
                self.bag,
                "/tf_static" if static else "/tf",
                f"frame {child!r} has two parents, {edge.parent!r} and {parent!r}; tf is a tree",
            )
        if edge is None:
            edge = self.edges[child] = _Edge(parent, child, static)
        if static and edge.static:  # a re-published static transform replaces the earlier one
            edge.stamps, edge.translations, edge.rotations = [], [], []
        edge.static = edge.static and static  # also published on /tf: interpolated like any dynamic edge
        edge.stamps.append(int(stamp_ns))
        edge.translations.append(tuple(float(v) for v in translation))
        edge.rotations.append(tuple(float(v) for v in rotation_xyzw))
        edge._arrays = None

    @property
    def frames(self) -> list[str]:
        return sorted({e.child for e in self.edges.values()} | {e.parent for e in self.edges.values()})

    def has_frame(self, name: str) -> bool:
        name = frame_name(name)
        return name in self.edges or any(e.parent == name for e in self.edges.values())

    def _chain(self, frame: str) -> list[_Edge]:
        """Edges from ``frame`` up to its tree's root, nearest first."""
        chain, seen = [], {frame}
        while frame in self.edges:
            edge = self.edges[frame]
            chain.append(edge)
            frame = edge.parent
            if frame in seen:
                raise TfLookupError(self.bag, "/tf", f"the tf tree has a cycle through {frame!r}")
            seen.add(frame)
        return chain

    def _sample(self, edge: _Edge, stamp_ns: int, target: str, source: str) -> np.ndarray:
        stamps, translations, rotations = edge.arrays()
        if edge.static or len(stamps) == 1 and stamps[0] == stamp_ns:
            return _matrix(translations[0], rotations[0])
        i = int(np.searchsorted(stamps, stamp_ns))
        if i < len(stamps) and stamps[i] == stamp_ns:
            return _matrix(translations[i], rotations[i])
        what = f"tf {edge.parent} -> {edge.child} (on the way from {target!r} to {source!r})"
        if 0 < i < len(stamps):
            t0, t1 = int(stamps[i - 1]), int(stamps[i])
            if t1 - t0 > self.max_gap_ns:
                raise TfLookupError(
                    self.bag,
                    what,
                    f"has a gap of {(t1 - t0) / 1e9:.3f} s around stamp "
                    f"{_seconds(stamp_ns)} (at most {self.max_gap_ns / 1e9:g} s is bridged)",
                )
            fraction = (stamp_ns - t0) / (t1 - t0)
            translation = translations[i - 1] + fraction * (translations[i] - translations[i - 1])
            return _matrix(translation, slerp(rotations[i - 1], rotations[i], fraction))
        nearest = 0 if i == 0 else len(stamps) - 1
        if abs(int(stamps[nearest]) - stamp_ns) <= self.nearest_tolerance_ns:
            return _matrix(translations[nearest], rotations[nearest])
        raise TfLookupError(
            self.bag,
            what,
            f"has no sample within {self.nearest_tolerance_ns / 1e9:g} s of stamp "
            f"{_seconds(stamp_ns)}; its {len(stamps)} samples span "
            f"{_seconds(stamps[0])} to {_seconds(stamps[-1])}",
        )

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        """4x4 ``T_target_source``: the pose of frame ``source`` in frame ``target`` at ``stamp_ns``."""
        target, source = frame_name(target), frame_name(source)
        for name in (target, source):
            if not self.has_frame(name):
                raise TfLookupError(
                    self.bag,
                    f"frame {name!r}",
                    f"is in no transform on /tf or /tf_static; "
                    f"frames there: {', '.join(self.frames) or 'none'}",
                )
        up_target, up_source = self._chain(target), self._chain(source)
        root_target = up_target[-1].parent if up_target else target
        root_source = up_source[-1].parent if up_source else source
        if root_target != root_source:
            raise TfLookupError(
                self.bag,
                f"tf {target!r} -> {source!r}",
                f"no path: {target!r} hangs under {root_target!r} and {source!r} under "
                f"{root_source!r}; a transform between those trees is missing from /tf and /tf_static",
            )
        # Drop the common part of the two chains, then T_target_source = inv(T_common_target) @ T_common_source.
        while up_target and up_source and up_target[-1] is up_source[-1]:
            up_target.pop()
            up_source.pop()
        T_common_target, T_common_source = np.eye(4), np.eye(4)
        for edge in up_target:
            T_common_target = self._sample(edge, stamp_ns, target, source) @ T_common_target
        for edge in up_source:
            T_common_source = self._sample(edge, stamp_ns, target, source) @ T_common_source
        R, t = T_common_target[:3, :3], T_common_target[:3, 3]
        T_target_common = np.eye(4)
        T_target_common[:3, :3], T_target_common[:3, 3] = R.T, -R.T @ t
        return T_target_common @ T_common_source


def _seconds(stamp_ns: int) -> str:
    """Exact seconds ``sec.nnnnnnnnn`` of a nanosecond stamp (a float drops an epoch stamp's nanoseconds)."""
    sec, nanosec = divmod(int(stamp_ns), NANOSECONDS)
    return f"{sec}.{nanosec:09d}"
