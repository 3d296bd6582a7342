"""One episode's frames out of a LeRobot dataset: its Parquet rows, numeric features, images and video frames.

- Rows: the episode's light columns first (``frame_index``, ``timestamp``, ``index`` and the numeric features
  asked for), to choose the frames; the image columns then only for the chosen rows (``index`` filter), so an
  episode of a thousand inline PNGs is not decoded to take five.
- Numeric features come as pyarrow lists (``fixed_size_list`` from ``datasets.Sequence``, nested lists from
  ``Array2D``); they are flattened and reshaped to info.json's ``shape``, and any other count is refused.
- ``dtype: image`` cells are ``{bytes, path}`` structs holding a PNG (LeRobot embeds them) or a JPEG, decoded
  with OpenCV after the PNG header's size is checked. RGB comes back H x W x 3 ``uint8`` in RGB order; depth as
  16-bit millimetres (8-bit or colour depth is refused: it holds no millimetres).
- ``dtype: video`` frames are decoded with OpenCV's FFmpeg (``cv2.VideoCapture``): a seek to the first wanted
  time, then frames read forward, each matched to a wanted time by its presentation time within a quarter of a
  frame period (LeRobot's own loader asks for 0.1 ms; a quarter frame still cannot take a neighbour).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..input_limits import PNG_SIGNATURE, image_size_problem, png_header_problem
from .lerobot_errors import DatasetFileError, DatasetFormatError, FeatureError, VideoDecodeError
from .lerobot_format import FRAME_COLUMNS, NUMERIC_DTYPES, DatasetInfo, Feature, inside, read_parquet
from .lerobot_index import EpisodeEntry

RE_ENCODE_HINT = "re-encode it as H.264: ffmpeg -i IN.mp4 -c:v libx264 -pix_fmt yuv420p OUT.mp4"


def episode_rows(
    info: DatasetInfo, entry: EpisodeEntry, columns: Sequence[str], indices: Sequence[int] | None = None
):
    """The episode's rows (pyarrow ``Table`` of ``FRAME_COLUMNS`` + ``columns``) in frame order; only the rows whose
    ``index`` is in ``indices`` when given."""
    assert entry.data_file is not None
    wanted = list(dict.fromkeys([*FRAME_COLUMNS, *columns]))
    filters = [("episode_index", "==", entry.index)]
    if indices is not None:
        filters.append(("index", "in", list(indices)))
    table = read_parquet(info, entry.data_file, wanted, filters=filters)
    rel = info.relative(entry.data_file)
    if indices is None and table.num_rows != entry.length:
        raise DatasetFormatError(
            info.root,
            rel,
            f"holds {table.num_rows} rows of episode {entry.index}, but the episodes metadata says {entry.length} frames",
        )
    table = table.sort_by("frame_index")
    timestamps = table.column("timestamp").to_numpy()
    if (
        table.column("timestamp").null_count
        or not np.all(np.isfinite(timestamps))
        or np.any(np.diff(timestamps) <= 0)
    ):
        raise DatasetFormatError(
            info.root, rel, f"episode {entry.index}'s timestamps are not finite and increasing"
        )
    return table


def numeric_values(info: DatasetInfo, table, feature: Feature, rel: str) -> np.ndarray:
    """``feature``'s column of ``table`` as an array of shape ``(rows, *feature.shape)``."""
    import pyarrow as pa

    if feature.dtype not in NUMERIC_DTYPES:
        raise FeatureError(info.root, feature.name, f"is {feature.describe()}, not a numeric feature")
    column = table.column(feature.name)
    array = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    while True:
        if isinstance(array.type, pa.ExtensionType):  # datasets' Array2D..5D, when datasets is imported
            array = array.storage
        if array.null_count:
            raise DatasetFormatError(info.root, rel, f"column {feature.name!r} holds missing values")
        if not (
            pa.types.is_list(array.type)
            or pa.types.is_large_list(array.type)
            or pa.types.is_fixed_size_list(array.type)
        ):
            break
        array = array.flatten()
    values = array.to_numpy(zero_copy_only=False)
    rows = table.num_rows
    if values.size != rows * feature.size:
        per_row = values.size / max(rows, 1)
        raise DatasetFormatError(
            info.root,
            rel,
            f"column {feature.name!r} holds {per_row:g} values a frame, but meta/info.json says shape {list(feature.shape)}",
        )
    return values.reshape(rows, *feature.shape)


def _image_bytes(info: DatasetInfo, cell, feature: Feature, frame: int) -> bytes:
    where = f"{feature.name} (frame {frame})"
    if isinstance(cell, dict):
        data, path = cell.get("bytes"), cell.get("path")
    else:
        data, path = cell, None
    if data:
        return bytes(data)
    if path and not Path(path).is_absolute():
        file = inside(info.root, path, where)
        if file.is_file():
            return file.read_bytes()
    raise DatasetFileError(
        info.root,
        where,
        f"holds no embedded image bytes, only the path {path!r}, which is not a file in the dataset",
    )


def decode_image(info: DatasetInfo, cell, feature: Feature, frame: int, *, depth: bool) -> np.ndarray:
    """An image cell's pixels: RGB ``uint8`` H x W x 3, or (``depth``) H x W ``uint16`` millimetres."""
    import cv2

    where = f"{feature.name} (frame {frame})"
    data = _image_bytes(info, cell, feature, frame)
    if data.startswith(PNG_SIGNATURE):
        problem, _ = png_header_problem(data[:24])
        if problem:
            raise FeatureError(info.root, where, problem)
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetFileError(info.root, where, f"{len(data)} bytes do not decode as PNG or JPEG")
    problem = image_size_problem(image.shape[1], image.shape[0])
    if problem:
        raise FeatureError(info.root, where, f"image {problem}")
    channels = 1 if image.ndim == 2 else image.shape[2]
    if depth:
        if image.dtype != np.uint16 or channels != 1:
            kind = f"{channels}-channel {image.dtype}"
            raise FeatureError(
                info.root,
                where,
                f"decodes to {kind} pixels; a depth image feature must be a single-channel 16-bit PNG of millimetres "
                "(8-bit or colour pixels hold no millimetres), or store depth as a float32 array feature in metres",
            )
        return image.reshape(image.shape[:2])
    if image.dtype != np.uint8:
        raise FeatureError(
            info.root,
            where,
            f"decodes to {image.dtype} pixels; an RGB feature needs 8-bit colour (a depth image? pass it as --depth-key)",
        )
    if channels == 1:
        return np.repeat(image.reshape(image.shape[:2])[:, :, None], 3, axis=2)
    order = [2, 1, 0]  # OpenCV decodes to BGR / BGRA
    return np.ascontiguousarray(image[:, :, order])


def _open_video(info: DatasetInfo, path: Path, feature: Feature):
    import os

    # FFmpeg's own lines about a broken file would precede the one-line refusal; set the variable to see them.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # read at the first capture: AV_LOG_QUIET
    import cv2

    rel = info.relative(path)
    if not path.is_file():
        raise DatasetFileError(info.root, rel, f"is missing: the video of {feature.name} for this episode")
    capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not capture.isOpened():
        codec = feature.info.get("video.codec", "unknown")
        raise VideoDecodeError(
            info.root,
            rel,
            f"does not open with OpenCV's FFmpeg (meta/info.json: codec {codec}); {RE_ENCODE_HINT}",
        )
    return capture


def video_frames(
    info: DatasetInfo, path: Path, feature: Feature, times_s: Sequence[float], frames: Sequence[int]
) -> list[np.ndarray]:
    """The frames of the video at ``path`` shown at ``times_s`` (seconds in the file, increasing), RGB ``uint8``."""
    import cv2

    rel, codec = info.relative(path), feature.info.get("video.codec", "unknown")
    tolerance = 0.25 / info.fps
    found: list[np.ndarray] = []
    capture, seek, last = _open_video(info, path, feature), times_s[0] > tolerance, None
    if seek:
        capture.set(cv2.CAP_PROP_POS_MSEC, (times_s[0] - tolerance) * 1000.0)
    while len(found) < len(times_s):
        ok, image = capture.read()
        if not ok:
            break
        shown = capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        wanted = times_s[len(found)]
        if seek and last is None and shown > wanted + tolerance:  # the seek overshot: read from the start
            capture.release()
            capture, seek = _open_video(info, path, feature), False
            continue
        last = shown
        if shown > wanted + tolerance:
            raise VideoDecodeError(
                info.root,
                rel,
                f"has no frame at {wanted:.4f} s (frame {frames[len(found)]} of {feature.name}): the frames go from "
                f"{shown:.4f} s on; a video of another frame rate than meta/info.json's {info.fps:g} fps?",
            )
        if abs(shown - wanted) <= tolerance:
            found.append(image)
    capture.release()
    if len(found) < len(times_s):
        wanted = times_s[len(found)]
        end = "no frame decodes" if last is None else f"the last decoded frame is at {last:.4f} s"
        raise VideoDecodeError(
            info.root,
            rel,
            f"has no frame at {wanted:.4f} s (frame {frames[len(found)]} of {feature.name}): {end} "
            f"(codec {codec}; truncated, or a codec this OpenCV build does not decode? {RE_ENCODE_HINT})",
        )
    expected = feature.image_hw()
    if expected and found[0].shape[:2] != tuple(expected):
        raise FeatureError(
            info.root,
            rel,
            f"frames are {found[0].shape[1]}x{found[0].shape[0]} (W x H) but meta/info.json says {feature.name} is "
            f"{expected[1]}x{expected[0]}",
        )
    return [np.ascontiguousarray(image[:, :, ::-1]) for image in found]
