"""The frame wire format at its edges: a payload of exactly the right length is accepted, one byte
short or long is refused (by decode_frame and, as ``bad_frame``, by the daemon over Zenoh); the
prefix, header-length and measured-depth limits, each on both sides."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from grasp_daemon.protocol import MAX_HEADER_BYTES, FrameError, decode_frame, decode_header, encode_frame
from grasp_daemon.types import FrameHeader
from synthetic import SMALL_BOX, render

WIDTH, HEIGHT = 8, 6
PIXELS = WIDTH * HEIGHT


def header_dict(frame_id=3, width=WIDTH, height=HEIGHT, **extra) -> dict:
    return {
        "frame_id": frame_id, "stamp_ns": 123, "width": width, "height": height,
        "intrinsics": {"fx": 10.0, "fy": 10.0, "cx": 4.0, "cy": 3.0},
        "camera_to_base": [[1, 0, 0, 0.5], [0, -1, 0, 0], [0, 0, -1, 1.3], [0, 0, 0, 1]],
        **extra,
    }


def hand_built(header: dict, color: np.ndarray, depth: np.ndarray) -> bytes:
    """A payload built from docs/protocol.md alone, without encode_frame."""
    head = json.dumps(header).encode()
    return b"GDF1" + struct.pack("<I", len(head)) + head + color.tobytes() + depth.tobytes()


def payload(depth_encoding="16UC1", frame_id=3) -> bytes:
    color = np.arange(PIXELS * 3, dtype=np.uint8).reshape(HEIGHT, WIDTH, 3)
    depth = np.full((HEIGHT, WIDTH), 700, "<u2") if depth_encoding == "16UC1" else np.full((HEIGHT, WIDTH), 0.7, "<f4")
    return hand_built(header_dict(frame_id=frame_id, depth_encoding=depth_encoding), color, depth)


@pytest.mark.parametrize("depth_encoding, depth_bytes", [("16UC1", 2), ("32FC1", 4)])
def test_exact_length_is_accepted_and_one_byte_either_way_is_refused(depth_encoding, depth_bytes):
    exact = payload(depth_encoding, frame_id=17)
    image_bytes = PIXELS * (3 + depth_bytes)

    frame = decode_frame(exact)
    assert frame.frame_id == 17 and frame.depth.shape == (HEIGHT, WIDTH)
    assert np.allclose(frame.depth, 0.7)

    with pytest.raises(FrameError) as short:
        decode_frame(exact[:-1])
    assert str(short.value) == (
        f"frame 17: truncated payload: {image_bytes - 1} image bytes, header implies {PIXELS * 3} color "
        f"({WIDTH}x{HEIGHT}x3) + {PIXELS * depth_bytes} depth ({depth_encoding})"
    )
    with pytest.raises(FrameError) as long:
        decode_frame(exact + b"\0")
    assert str(long.value).startswith(f"frame 17: payload longer than its header says: {image_bytes + 1} image bytes")
    assert short.value.frame_id == long.value.frame_id == 17


def test_the_prefix_needs_all_eight_bytes():
    with pytest.raises(FrameError, match="^frame \\(id unreadable\\): truncated payload: 7 bytes, less than the 8-byte prefix$"):
        decode_frame(b"GDF1\0\0\0")
    with pytest.raises(FrameError, match=r"^frame \(id unreadable\): malformed header: header: not valid JSON \(EOF while parsing a value at line 1 column 0\)$"):
        decode_frame(b"GDF1" + struct.pack("<I", 0))  # a complete prefix, an empty header


def test_header_length_limit_is_inclusive():
    at_limit = b"GDF1" + struct.pack("<I", MAX_HEADER_BYTES)
    with pytest.raises(FrameError, match=f"truncated payload: header says {MAX_HEADER_BYTES} header bytes, only 0 present"):
        decode_header(at_limit)
    with pytest.raises(FrameError, match=f"header length {MAX_HEADER_BYTES + 1} exceeds {MAX_HEADER_BYTES} bytes"):
        decode_header(b"GDF1" + struct.pack("<I", MAX_HEADER_BYTES + 1))


def test_header_one_byte_short_is_refused_and_the_exact_header_gives_the_image_offset():
    exact = payload()
    (header_length,) = struct.unpack_from("<I", exact, 4)

    header, offset = decode_header(exact[: 8 + header_length])
    assert offset == 8 + header_length and header.frame_id == 3
    with pytest.raises(FrameError, match=f"header says {header_length} header bytes, only {header_length - 1} present"):
        decode_header(exact[: 8 + header_length - 1])


def test_magic_is_checked_byte_for_byte():
    good = payload()
    for index in range(4):
        damaged = good[:index] + b"?" + good[index + 1 :]
        with pytest.raises(FrameError, match="not a grasp-daemon frame"):
            decode_frame(damaged)


def measured(count: int, encoding: str = "32FC1") -> np.ndarray:
    """A 20x10 depth image with ``count`` measured pixels (NaN elsewhere for floats, 0 for millimetres)."""
    if encoding == "32FC1":
        depth = np.full(200, np.nan, "<f4")
        depth[:count] = 0.8
    else:
        depth = np.zeros(200, "<u2")
        depth[:count] = 800
    return depth.reshape(10, 20)


@pytest.mark.parametrize("encoding", ["32FC1", "16UC1"])
def test_five_percent_of_measured_pixels_is_enough_and_one_fewer_is_not(encoding):
    header = header_dict(width=20, height=10, depth_encoding=encoding)
    color = np.zeros((10, 20, 3), np.uint8)

    frame = decode_frame(hand_built(header, color, measured(10, encoding)))  # 10 of 200 = 5 %
    assert np.count_nonzero(frame.depth) == 10
    not_finite = 191 if encoding == "32FC1" else 0  # millimetres have no NaN: missing is 0
    with pytest.raises(FrameError) as caught:
        decode_frame(hand_built(header, color, measured(9, encoding)))
    assert caught.value.problem == (
        f"depth has only 9 of 200 pixels measured ({not_finite} NaN/inf, {191 - not_finite} zero); need 5%"
    )
    assert caught.value.frame_id == 3


def test_the_measured_share_comes_from_the_caller():
    header = header_dict(width=20, height=10, depth_encoding="32FC1")
    color = np.zeros((10, 20, 3), np.uint8)

    assert decode_frame(hand_built(header, color, measured(1)), min_valid_depth=0.005).depth.max() == pytest.approx(0.8)
    with pytest.raises(FrameError, match=r"depth has only 100 of 200 pixels measured \(100 NaN/inf, 0 zero\); need 51%"):
        decode_frame(hand_built(header, color, measured(100)), min_valid_depth=0.51)


def test_negative_depths_are_counted_and_zero_is_missing_not_negative():
    depth = np.full((HEIGHT, WIDTH), 0.7, "<f4")
    depth[0, :3] = -0.01
    depth[1, 0] = 0.0  # missing, not negative
    with pytest.raises(FrameError, match="^frame 3: depth has 3 negative values$"):
        decode_frame(hand_built(header_dict(depth_encoding="32FC1"), np.zeros((HEIGHT, WIDTH, 3), np.uint8), depth))
    depth[0, :3] = 0.0
    frame = decode_frame(hand_built(header_dict(depth_encoding="32FC1"), np.zeros((HEIGHT, WIDTH, 3), np.uint8), depth))
    assert np.count_nonzero(frame.depth == 0) == 4
    assert frame.depth.dtype == np.float32  # float metres in the daemon, whatever the wire had


def test_millimetres_become_metres_and_channels_keep_their_order():
    color = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    color[..., 0], color[..., 1], color[..., 2] = 10, 20, 30
    depth = np.arange(1, PIXELS + 1, dtype="<u2").reshape(HEIGHT, WIDTH) * 100

    rgb = decode_frame(hand_built(header_dict(color_encoding="rgb8"), color, depth))
    bgr = decode_frame(hand_built(header_dict(color_encoding="bgr8"), color, depth))

    assert rgb.color[0, 0].tolist() == [10, 20, 30] and bgr.color[0, 0].tolist() == [30, 20, 10]
    assert rgb.depth[0, 0] == pytest.approx(0.1) and rgb.depth[-1, -1] == pytest.approx(PIXELS * 0.1)
    assert rgb.depth.dtype == np.float32


def test_encode_refuses_images_that_do_not_match_the_header():
    header = FrameHeader.model_validate(header_dict())
    color, depth = np.zeros((HEIGHT, WIDTH, 3), np.uint8), np.zeros((HEIGHT, WIDTH), "<u2")

    encoded = encode_frame(header, color, depth)
    (header_length,) = struct.unpack_from("<I", encoded, 4)
    assert len(encoded) == 8 + header_length + PIXELS * (3 + 2)
    assert decode_header(encoded) == (header, 8 + header_length)
    with pytest.raises(ValueError, match="color must be 6x8x3 uint8"):
        encode_frame(header, color[:, :-1], depth)
    for wrong in (depth.astype(np.float32), depth.astype(np.int16), depth.astype(np.uint32), depth[:, :-1]):
        with pytest.raises(ValueError, match="depth must be 6x8 uint16 for 16UC1"):
            encode_frame(header, color, wrong)


def test_encode_writes_little_endian_whatever_the_input_byte_order():
    header = FrameHeader.model_validate(header_dict())
    color = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    depth = np.arange(PIXELS, dtype="<u2").reshape(HEIGHT, WIDTH) + 500

    big_endian = encode_frame(header, color, depth.astype(">u2"))

    assert big_endian == encode_frame(header, color, depth)
    assert np.allclose(decode_frame(big_endian).depth, depth * 0.001)


@pytest.mark.parametrize(
    "header, problem, frame_id",
    [
        ([1, 2], "malformed header: header: Input should be an object (got list; types are not coerced)", None),
        (header_dict(frame_id="seven"), "malformed header: frame_id: Input should be a valid integer "
                                        '(got "seven"; types are not coerced)', None),
        # each JSON type a field can have the wrong one of is named with what came
        (header_dict(intrinsics={"fx": "ten", "fy": 10.0, "cx": 4.0, "cy": 3.0}),
         'malformed header: intrinsics.fx: Input should be a valid number (got "ten"; types are not coerced)', 3),
        (header_dict(background="yes"),
         'malformed header: background: Input should be a valid boolean (got "yes"; types are not coerced)', 3),
        (header_dict(camera_to_base="eye"),
         'malformed header: camera_to_base: Input should be a valid array (got "eye"; types are not coerced)', 3),
        (header_dict(scene={"table_height": 0.6, "objects": [{"name": 5, "urdf": "a", "position": [0, 0, 0],
                                                              "orientation": [0, 0, 0, 1], "aabb_min": [0, 0, 0],
                                                              "aabb_max": [1, 1, 1]}]}),
         "malformed header: scene.objects.0.name: Input should be a valid string (got 5; types are not coerced)", 3),
        # the offending value is quoted up to 40 characters, then cut to 37 and "..."
        (header_dict(frame_id="x" * 38), "malformed header: frame_id: Input should be a valid integer "
                                         f'(got "{"x" * 38}"; types are not coerced)', None),
        (header_dict(frame_id="y" * 39), "malformed header: frame_id: Input should be a valid integer "
                                         f'(got "{"y" * 36}...; types are not coerced)', None),
        (header_dict(width=0, height=0), "malformed header: width: Input should be greater than 0; "
                                         "height: Input should be greater than 0", 3),
        (header_dict(protocol="grasp-daemon/rgbd/2"), "malformed header: protocol: Input should be 'grasp-daemon/rgbd/1'", 3),
        (header_dict(depth_encoding="mono16"), "malformed header: depth_encoding: unknown encoding 'mono16' "
                                               "(Input should be '16UC1' or '32FC1')", 3),
    ],
)
def test_header_problems_are_described_in_full(header, problem, frame_id):
    head = json.dumps(header).encode()
    with pytest.raises(FrameError) as caught:
        decode_frame(b"GDF1" + struct.pack("<I", len(head)) + head)
    assert (caught.value.problem, caught.value.frame_id) == (problem, frame_id)


def payload_of(frame) -> bytes:
    return encode_frame(frame.header, frame.color, np.round(frame.depth * 1000).astype("<u2"))


def send_and_wait(running, frame) -> dict:
    running.send(payload_of(frame))
    return running.grasps.next(where=lambda m: m["frame_id"] == frame.frame_id)


def test_daemon_reports_one_byte_short_or_long_as_bad_frame_and_answers_the_exact_one(start_daemon):
    running = start_daemon()
    assert send_and_wait(running, render(frame_id=0, background=True))["poses"] == []
    exact = payload_of(render([SMALL_BOX], frame_id=5))

    running.send(exact[:-1])
    short = running.errors.next(where=lambda m: m["frame_id"] == 5)
    running.send(exact + b"\0")
    long = running.errors.next(where=lambda m: m["frame_id"] == 5)
    message = send_and_wait(running, render([SMALL_BOX], frame_id=5))

    assert (short["kind"], long["kind"]) == ("bad_frame", "bad_frame")
    assert "truncated payload" in short["message"] and "payload longer than its header says" in long["message"]
    assert message["frame_id"] == 5 and len(message["poses"]) == 1
    assert running.errors.drain() == []


@pytest.mark.parametrize("frame_id, reported", [(0, 0), (2**63 - 1, 2**63 - 1), (2**63, None), (-1, None), (True, None)])
def test_a_bad_header_names_its_frame_id_only_when_it_is_an_int64_frame_id(frame_id, reported):
    head = json.dumps(header_dict(frame_id=frame_id, width=0)).encode()  # bad for the width either way
    with pytest.raises(FrameError) as caught:
        decode_frame(b"GDF1" + struct.pack("<I", len(head)) + head)
    assert caught.value.frame_id == reported
    assert "width: Input should be greater than 0" in caught.value.problem


def test_a_header_that_is_not_utf8_is_named_so():
    head = b'{"frame_id": "\xff"}'
    with pytest.raises(FrameError) as caught:
        decode_frame(b"GDF1" + struct.pack("<I", len(head)) + head)
    assert (caught.value.problem, caught.value.frame_id) == (
        "malformed header: not UTF-8 ('utf-8' codec can't decode byte 0xff in position 14: invalid start byte)", None)
