"""Reading a model's answer as the steps act on it: the image geometry it was given, the backend's own
reading of a point or view (``Generation.reading``), and the votes of self-consistency."""

from __future__ import annotations

import collections
import dataclasses

import numpy as np

from ..formats import ImageGeometry
from ..formats.types import PixelPoint
from ..types import Generation


def _geometry(image: np.ndarray, generation: Generation, index: int = 0) -> ImageGeometry:
    height, width = image.shape[:2]
    if index < len(generation.resized_sizes):
        size = generation.resized_sizes[index]
        return ImageGeometry(width, height, size.width, size.height)
    return ImageGeometry(width, height)


def _read_point(answer, generation: Generation, geometry: ImageGeometry):
    """``answer`` with its first point replaced by the backend's ``Reading.point`` (kept inside the
    image), when it has both; a box-only answer or a plain backend's keeps its own."""
    reading = generation.reading
    if reading is None or reading.point is None or not answer.points:
        return answer
    u = min(max(float(reading.point[0]), 0.0), float(geometry.width))
    v = min(max(float(reading.point[1]), 0.0), float(geometry.height))
    return dataclasses.replace(answer, points=(PixelPoint(u, v),) + tuple(answer.points[1:]))


def _read_view(view_id: int, generation: Generation, num_views: int) -> int:
    """The backend's ``Reading.view`` when it gave a valid one, else the parsed ``view_id``."""
    reading = generation.reading
    if reading is None or reading.view is None or not 0 <= reading.view < num_views:
        return view_id
    return int(reading.view)


def _reading_notes(generation: Generation) -> list[str]:
    """The stage record's note that the answer's point or view came from the backend's reading."""
    reading = generation.reading
    if reading is None:
        return []
    what = [name for name, value in (("point", reading.point), ("view", reading.view)) if value is not None]
    return [f"{' and '.join(what)} read by {reading.source or 'the backend'}"] if what else []


def _pixel(fmt, generation: Generation, image: np.ndarray, index: int) -> tuple[float, float]:
    """The answer's target point on ``image`` (the ``index``-th image of the request), in its pixels."""
    geometry = _geometry(image, generation, index)
    point: PixelPoint = _read_point(fmt.parse(generation.text, geometry), generation, geometry).target_point()
    return float(point.u), float(point.v)


def _majority(values: list[int]) -> int:
    return collections.Counter(values).most_common(1)[0][0]


def _medoid(points: list[tuple[float, ...]]) -> tuple[float, ...]:
    array = np.asarray([p[:2] for p in points], dtype=np.float64)
    costs = np.linalg.norm(array[:, None, :] - array[None, :, :], axis=2).sum(axis=1)
    return points[int(np.argmin(costs))]
