"""Image messages built and serialised by rosbags' own type stores, decoded as the reader decodes them:
every supported encoding, padded rows, big-endian depth, compressedDepth, and the header peek."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from unilm_nav.engine.robot_logs.bag_reader import peek_header
from unilm_nav.engine.robot_logs.errors import ImageEncodingError
from unilm_nav.engine.robot_logs.images import COMPRESSED_TYPE, IMAGE_TYPE, decode_depth, decode_rgb

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
RNG = np.random.default_rng(3)
RGB = RNG.integers(0, 256, (6, 5, 3), dtype=np.uint8)


def _header(stamp=(1_700_000_000, 123_456_789), frame="camera_color_optical_frame", store=ROS2):
    time = store.types["builtin_interfaces/msg/Time"](*stamp)
    return store.types["std_msgs/msg/Header"](*((7,) if store is ROS1 else ()), time, frame)


def _image(encoding: str, pixels: np.ndarray, pad: int = 0, bigendian: bool = False):
    """An ``Image`` through a CDR round trip, rows padded by ``pad`` bytes as some drivers align them."""
    height, width = pixels.shape[:2]
    rows = (
        pixels.astype(pixels.dtype.newbyteorder(">" if bigendian else "<")).reshape(height, -1).view(np.uint8)
    )
    data = np.concatenate([rows, np.zeros((height, pad), np.uint8)], axis=1).reshape(-1)
    msg = ROS2.types[IMAGE_TYPE](
        _header(), height, width, encoding, int(bigendian), rows.shape[1] + pad, data
    )
    return ROS2.deserialize_cdr(ROS2.serialize_cdr(msg, IMAGE_TYPE), IMAGE_TYPE)


def _compressed(fmt: str, data: bytes):
    msg = ROS2.types[COMPRESSED_TYPE](_header(), fmt, np.frombuffer(data, np.uint8))
    return ROS2.deserialize_cdr(ROS2.serialize_cdr(msg, COMPRESSED_TYPE), COMPRESSED_TYPE)


@pytest.mark.parametrize(
    "encoding, pixels",
    [
        ("rgb8", RGB),
        ("bgr8", RGB[:, :, ::-1]),
        ("rgba8", np.dstack([RGB, np.full(RGB.shape[:2], 9, np.uint8)])),
        ("bgra8", np.dstack([RGB[:, :, ::-1], np.full(RGB.shape[:2], 9, np.uint8)])),
    ],
)
@pytest.mark.parametrize("pad", [0, 3])
def test_raw_rgb_encodings_decode_to_rgb(encoding, pixels, pad):
    assert np.array_equal(
        decode_rgb(_image(encoding, np.ascontiguousarray(pixels), pad), IMAGE_TYPE, "b", "/rgb"), RGB
    )


def test_mono8_becomes_grey_rgb():
    grey = RGB[:, :, 0]
    assert np.array_equal(
        decode_rgb(_image("mono8", grey[:, :, None]), IMAGE_TYPE, "b", "/rgb"), np.dstack([grey] * 3)
    )


@pytest.mark.parametrize("bigendian", [False, True])
def test_depth_16uc1_is_millimetres_and_32fc1_metres(bigendian):
    mm = RNG.integers(0, 5000, (4, 7)).astype(np.uint16)
    got = decode_depth(_image("16UC1", mm, pad=2, bigendian=bigendian), IMAGE_TYPE, "b", "/depth")
    assert got.dtype == np.float32 and np.array_equal(got, mm.astype(np.float32) / 1000)
    metres = RNG.uniform(0.3, 4.0, (4, 7)).astype(np.float32)
    metres[0, 0] = np.nan
    got = decode_depth(_image("32FC1", metres, bigendian=bigendian), IMAGE_TYPE, "b", "/depth")
    assert np.array_equal(got, metres, equal_nan=True)


@pytest.mark.parametrize(
    "ext, fmt", [(".png", "rgb8; png compressed bgr8"), (".png", "png"), (".jpg", "jpeg")]
)
def test_compressed_rgb_decodes_from_opencvs_bgr(ext, fmt):
    smooth = cv2.resize(RGB, (40, 48), interpolation=cv2.INTER_LINEAR)
    data = cv2.imencode(ext, smooth[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 100])[1].tobytes()
    got = decode_rgb(_compressed(fmt, data), COMPRESSED_TYPE, "b", "/rgb/compressed")
    error = np.abs(got.astype(int) - smooth)
    assert error.max() == 0 if ext == ".png" else error.mean() < 3  # JPEG: lossy (~2), a channel swap is ~47


def _compressed_depth(encoding: str, png: np.ndarray, quant=(0.0, 0.0), codec: str = "png"):
    body = cv2.imencode(".png", png)[1].tobytes()
    return _compressed(f"{encoding}; compressedDepth {codec}", struct.pack("<iff", 0, *quant) + body)


def test_compressed_depth_png_in_both_encodings():
    mm = RNG.integers(1, 5000, (5, 6)).astype(np.uint16)
    got = decode_depth(_compressed_depth("16UC1", mm), COMPRESSED_TYPE, "b", "/d/compressedDepth")
    assert np.array_equal(got, mm / np.float32(1000))
    # 32FC1: compressed_depth_image_transport stores v = A / depth + B with A = q (q + 1), B = 1 - A / max_depth
    q, max_depth = 100.0, 10.0
    a, b = q * (q + 1), 1 - q * (q + 1) / max_depth
    depth = RNG.uniform(0.5, 5.0, (5, 6))
    inverse = np.round(a / depth + b).astype(np.uint16)
    inverse[0, 0] = 0  # no reading
    got = decode_depth(
        _compressed_depth("32FC1", inverse, (a, b)), COMPRESSED_TYPE, "b", "/d/compressedDepth"
    )
    assert np.isnan(got[0, 0])
    assert np.nanmax(np.abs(got - depth)[1:]) < depth.max() ** 2 / a  # one quantisation step at that depth


@pytest.mark.parametrize(
    "message, decoder, text",
    [
        (lambda: _image("yuv422", RGB[:, :, :2].copy()), decode_rgb, "'yuv422' is not an RGB encoding"),
        (
            lambda: _image("mono16", np.zeros((2, 2, 1), np.uint16)),
            decode_depth,
            "'mono16' is not a depth encoding",
        ),
        (lambda: _compressed("h264", b"\x00\x00\x01"), decode_rgb, "compressed format 'h264' is not decoded"),
        (lambda: _compressed("jpeg", b"not a jpeg"), decode_rgb, "10 bytes of format 'jpeg' do not decode"),
        (
            lambda: _compressed_depth("16UC1", np.zeros((2, 2), np.uint16), codec="rvl"),
            decode_depth,
            "compressedDepth codec 'rvl' in '16UC1; compressedDepth rvl' is not decoded",
        ),
        (
            lambda: _compressed_depth("16UC1", np.zeros((2, 2), np.uint16)),
            decode_rgb,
            "pass this topic as --depth-topic",
        ),
    ],
)
def test_what_is_not_decoded_is_refused_by_name(message, decoder, text):
    msg = message()
    with pytest.raises(ImageEncodingError, match=text) as caught:
        decoder(msg, IMAGE_TYPE if hasattr(msg, "encoding") else COMPRESSED_TYPE, "robot.bag", "/camera/x")
    assert str(caught.value).startswith("robot.bag: /camera/x: ")


def test_a_truncated_image_is_refused_with_its_sizes():
    msg = _image("rgb8", RGB)
    msg.data = msg.data[:-1]
    with pytest.raises(
        ImageEncodingError, match="rgb8 image of 5x6 with step 15 holds 89 bytes; expected at least 90"
    ):
        decode_rgb(msg, IMAGE_TYPE, "b", "/rgb")


@pytest.mark.parametrize("frame", ["", "cam", "/camera_color_optical_frame"])
@pytest.mark.parametrize("store, little_endian", [(ROS2, True), (ROS2, False), (ROS1, True)])
def test_the_header_peek_reads_what_rosbags_serialised(store, little_endian, frame):
    header = _header((1_699_999_999, 999_999_999), frame, store)
    msg = store.types[COMPRESSED_TYPE](header, "jpeg", np.zeros(3, np.uint8))
    raw = bytes(
        store.serialize_ros1(msg, COMPRESSED_TYPE)
        if store is ROS1
        else store.serialize_cdr(msg, COMPRESSED_TYPE, little_endian=little_endian)
    )
    assert peek_header(raw, ros1=store is ROS1) == (1_699_999_999_999_999_999, frame)
