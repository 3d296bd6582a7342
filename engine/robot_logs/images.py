"""Pixels out of ``sensor_msgs/Image`` and ``sensor_msgs/CompressedImage`` messages.

RGB comes back H x W x 3 ``uint8`` in RGB order; depth H x W ``float32`` z-depth in metres with 0 or
NaN where there is no reading (REP-118: ``16UC1`` is millimetres, 0 = none; ``32FC1`` is metres, NaN
= none). Anything else is refused by name (:class:`ImageEncodingError`) rather than guessed, because
a depth image read in the wrong unit or a BGR image read as RGB gives a confident, wrong goal.

The messages are rosbags' deserialised objects; only their fields are read (``encoding``, ``step``,
``is_bigendian``, ``data``; ``format`` for compressed ones), so ROS 1 and ROS 2 messages decode alike.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from .errors import ImageEncodingError

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_TYPE)
# encoding -> (channels, order of the RGB channels in the pixel); mono8 is replicated to grey RGB.
RGB_ENCODINGS = {
    "rgb8": (3, (0, 1, 2)),
    "bgr8": (3, (2, 1, 0)),
    "rgba8": (4, (0, 1, 2)),
    "bgra8": (4, (2, 1, 0)),
    "mono8": (1, (0, 0, 0)),
}
DEPTH_ENCODINGS = {"16UC1": np.dtype(np.uint16), "32FC1": np.dtype(np.float32)}
MILLIMETRES_PER_METRE = 1000.0
# image_transport's compressed_depth_image_transport prefixes its PNG with this header:
# struct ConfigHeader { int32 format; float depthQuantA; float depthQuantB; } (little-endian).
_COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")


def _raw_pixels(msg: Any, dtype: np.dtype, channels: int, where: tuple[str, str]) -> np.ndarray:
    """H x W x C array of ``dtype`` from a raw ``Image``, honouring ``step`` padding and ``is_bigendian``."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if height <= 0 or width <= 0 or step < row_bytes or data.size < step * height:
        raise ImageEncodingError(
            *where,
            f"{msg.encoding} image of {width}x{height} with step {step} holds "
            f"{data.size} bytes; expected at least {max(step, row_bytes) * height}",
        )
    rows = data[: step * height].reshape(height, step)[:, :row_bytes]
    order = ">" if msg.is_bigendian else "<"
    pixels = np.ascontiguousarray(rows).view(dtype.newbyteorder(order) if dtype.itemsize > 1 else dtype)
    return pixels.reshape(height, width, channels).astype(dtype, copy=True)  # native order, owning its memory


def decode_rgb(msg: Any, msgtype: str, bag: str, topic: str) -> np.ndarray:
    """H x W x 3 ``uint8`` RGB from an ``Image`` (rgb8, bgr8, rgba8, bgra8, mono8) or a JPEG / PNG ``CompressedImage``."""
    where = (bag, topic)
    if msgtype == COMPRESSED_TYPE:
        return _decode_compressed_rgb(msg, where)
    encoding = str(msg.encoding)
    if encoding not in RGB_ENCODINGS:
        hint = " (a depth encoding: pass this topic as --depth-topic)" if encoding in DEPTH_ENCODINGS else ""
        raise ImageEncodingError(
            *where,
            f"encoding {encoding!r} is not an RGB encoding the reader decodes{hint}; "
            f"supported: {', '.join(RGB_ENCODINGS)}",
        )
    channels, order = RGB_ENCODINGS[encoding]
    pixels = _raw_pixels(msg, np.dtype(np.uint8), channels, where)
    return np.ascontiguousarray(pixels[:, :, list(order)])


def _decode_compressed_rgb(msg: Any, where: tuple[str, str]) -> np.ndarray:
    import cv2

    fmt = str(msg.format)
    lowered = fmt.lower()
    if "compresseddepth" in lowered:
        raise ImageEncodingError(
            *where, f"format {fmt!r} is a compressed depth image: pass this topic as --depth-topic"
        )
    if lowered and not any(name in lowered for name in ("jpeg", "jpg", "png")):
        raise ImageEncodingError(*where, f"compressed format {fmt!r} is not decoded; supported: jpeg, png")
    image = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ImageEncodingError(
            *where, f"{len(msg.data)} bytes of format {fmt!r} do not decode as JPEG or PNG"
        )
    if image.dtype != np.uint8:
        raise ImageEncodingError(
            *where, f"format {fmt!r} decodes to {image.dtype} pixels; an RGB topic needs 8-bit"
        )
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    if image.shape[2] == 4:
        return np.ascontiguousarray(image[:, :, [2, 1, 0]])  # OpenCV decodes to BGRA
    return np.ascontiguousarray(image[:, :, ::-1])  # OpenCV decodes colour to BGR


def decode_depth(msg: Any, msgtype: str, bag: str, topic: str) -> np.ndarray:
    """H x W ``float32`` metres from a ``16UC1`` / ``32FC1`` ``Image`` or a ``compressedDepth`` PNG."""
    where = (bag, topic)
    if msgtype == COMPRESSED_TYPE:
        return _decode_compressed_depth(msg, where)
    encoding = str(msg.encoding)
    if encoding not in DEPTH_ENCODINGS:
        hint = " (an RGB encoding: pass this topic as --rgb-topic)" if encoding in RGB_ENCODINGS else ""
        raise ImageEncodingError(
            *where,
            f"encoding {encoding!r} is not a depth encoding the reader decodes{hint}; "
            "supported: 16UC1 (millimetres), 32FC1 (metres)",
        )
    pixels = _raw_pixels(msg, DEPTH_ENCODINGS[encoding], 1, where)[:, :, 0]
    if encoding == "16UC1":
        return pixels.astype(np.float32) / np.float32(MILLIMETRES_PER_METRE)
    return pixels


def _decode_compressed_depth(msg: Any, where: tuple[str, str]) -> np.ndarray:
    """compressed_depth_image_transport's format: ``"<encoding>; compressedDepth [png]"``, a 12-byte header, a PNG.

    ``16UC1`` stores millimetres as 16-bit PNG; ``32FC1`` stores quantised inverse depth ``v`` with
    ``depth = depthQuantA / (v - depthQuantB)`` (``v = 0``: no reading). RVL is refused by name.
    """
    import cv2

    fmt = str(msg.format)
    encoding, _, method = (part.strip() for part in fmt.partition(";"))
    words = method.split()
    if not words or words[0].lower() != "compresseddepth":
        raise ImageEncodingError(
            *where,
            f"compressed format {fmt!r} is not a depth format; a depth topic needs "
            "raw 16UC1 / 32FC1 or '<encoding>; compressedDepth png'",
        )
    if len(words) > 1 and words[1].lower() != "png":
        raise ImageEncodingError(
            *where,
            f"compressedDepth codec {words[1]!r} in {fmt!r} is not decoded; "
            "record with the png codec or raw depth",
        )
    if encoding not in DEPTH_ENCODINGS:
        raise ImageEncodingError(
            *where, f"compressedDepth of {encoding!r} in {fmt!r}: supported 16UC1, 32FC1"
        )
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size <= _COMPRESSED_DEPTH_HEADER.size:
        raise ImageEncodingError(
            *where, f"compressedDepth message of {data.size} bytes has no PNG after its header"
        )
    _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack(data[: _COMPRESSED_DEPTH_HEADER.size].tobytes())
    png = cv2.imdecode(data[_COMPRESSED_DEPTH_HEADER.size :], cv2.IMREAD_UNCHANGED)
    if png is None or png.dtype != np.uint16 or png.ndim != 2:
        got = "nothing" if png is None else f"{png.dtype} {png.shape}"
        raise ImageEncodingError(
            *where, f"compressedDepth PNG in {fmt!r} decodes to {got}; expected 16-bit single channel"
        )
    if encoding == "16UC1":
        return png.astype(np.float32) / np.float32(MILLIMETRES_PER_METRE)
    with np.errstate(divide="ignore"):
        depth = np.float32(quant_a) / (png.astype(np.float32) - np.float32(quant_b))
    return np.where(png == 0, np.float32(np.nan), depth).astype(np.float32)
