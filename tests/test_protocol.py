"""The frame wire format: what a publisher in another language must get right, and what is refused."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from grasp_daemon.protocol import FrameError, decode_frame, encode_frame
from grasp_daemon.types import FrameHeader, GraspPose
from synthetic import render


def hand_built(header: dict, color: np.ndarray, depth: np.ndarray) -> bytes:
    """A payload built from docs/protocol.md alone, without encode_frame."""
    head = json.dumps(header).encode()
    return b"GDF1" + struct.pack("<I", len(head)) + head + color.tobytes() + depth.tobytes()


def header_dict(frame_id=3, width=8, height=6, **extra) -> dict:
    return {
        "frame_id": frame_id, "stamp_ns": 123, "width": width, "height": height,
        "intrinsics": {"fx": 10.0, "fy": 10.0, "cx": 4.0, "cy": 3.0},
        "camera_to_base": [[1, 0, 0, 0.5], [0, -1, 0, 0], [0, 0, -1, 1.3], [0, 0, 0, 1]],
        **extra,
    }


def test_hand_built_16uc1_frame_decodes_to_metres_and_rgb():
    color = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3)
    depth = np.full((6, 8), 700, "<u2")
    frame = decode_frame(hand_built(header_dict(depth_encoding="16UC1", color_encoding="bgr8"), color, depth))
    assert frame.frame_id == 3
    assert frame.depth.dtype == np.float32 and np.allclose(frame.depth, 0.7)
    assert np.array_equal(frame.color, color[:, :, ::-1])  # bgr8 on the wire, RGB in the daemon


def test_float_depth_nan_and_inf_mean_no_measurement():
    depth = np.full((6, 8), 0.8, "<f4")
    depth[0, :] = np.nan
    depth[1, :3] = np.inf
    frame = decode_frame(hand_built(header_dict(depth_encoding="32FC1"), np.zeros((6, 8, 3), np.uint8), depth))
    assert np.all(frame.depth[0] == 0) and np.all(frame.depth[1, :3] == 0)
    assert np.isfinite(frame.depth).all()


def test_encode_decode_round_trip_keeps_header_and_images():
    frame = render(width=64, height=48, frame_id=9)
    depth_mm = np.round(frame.depth * 1000).astype(np.uint16)
    decoded = decode_frame(encode_frame(frame.header, frame.color, depth_mm))
    assert decoded.header == frame.header
    assert np.array_equal(decoded.color, frame.color)
    assert np.allclose(decoded.depth, frame.depth, atol=1e-6)


@pytest.mark.parametrize(
    "mangle, expected",
    [
        (lambda p: p[:5], "truncated payload"),
        (lambda p: p[:-10], "truncated payload"),
        (lambda p: p + b"\0" * 4, "longer than its header says"),
        (lambda p: b"XXXX" + p[4:], "not a grasp-daemon frame"),
        (lambda p: p[:8] + b"[" + p[9:], "malformed header"),
    ],
)
def test_damaged_payloads_are_refused_with_the_problem_named(mangle, expected):
    payload = hand_built(header_dict(), np.zeros((6, 8, 3), np.uint8), np.full((6, 8), 500, "<u2"))
    with pytest.raises(FrameError, match=expected):
        decode_frame(mangle(payload))


def test_truncated_frame_error_names_the_frame():
    payload = hand_built(header_dict(frame_id=41), np.zeros((6, 8, 3), np.uint8), np.full((6, 8), 500, "<u2"))
    with pytest.raises(FrameError) as caught:
        decode_frame(payload[:-1])
    assert caught.value.frame_id == 41
    assert "frame 41" in str(caught.value)


@pytest.mark.parametrize(
    "header_change, expected",
    [
        ({"depth_encoding": "mono8"}, "unknown encoding 'mono8'"),
        ({"color_encoding": "yuv422"}, "unknown encoding 'yuv422'"),
        ({"width": 9}, "header implies"),
        ({"frame_idd": 1}, "frame_idd: unknown field"),
        ({"camera_to_base": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "camera_to_base"),
        ({"intrinsics": {"fx": -1, "fy": 10, "cx": 0, "cy": 0}}, "intrinsics.fx"),
    ],
)
def test_bad_headers_are_refused_with_field_named(header_change, expected):
    header = {**header_dict(frame_id=5), **header_change}
    payload = hand_built(header, np.zeros((6, 8, 3), np.uint8), np.full((6, 8), 500, "<u2"))
    with pytest.raises(FrameError, match=expected) as caught:
        decode_frame(payload)
    assert caught.value.frame_id == 5


@pytest.mark.parametrize(
    "depth, expected",
    [
        (np.full((6, 8), np.nan, "<f4"), "48 NaN/inf"),
        (np.full((6, 8), np.inf, "<f4"), "48 NaN/inf"),
        (np.zeros((6, 8), "<f4"), "48 zero"),
        (np.full((6, 8), -0.5, "<f4"), "negative"),
    ],
)
def test_depth_without_measurements_is_refused(depth, expected):
    payload = hand_built(header_dict(depth_encoding="32FC1"), np.zeros((6, 8, 3), np.uint8), depth)
    with pytest.raises(FrameError, match=expected):
        decode_frame(payload)


def test_header_model_checks_rotation():
    with pytest.raises(ValueError, match="orthonormal"):
        FrameHeader.model_validate(header_dict(camera_to_base=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    with pytest.raises(ValueError, match="reflection"):  # one axis flipped: OpenGL vs OpenCV
        FrameHeader.model_validate(header_dict(camera_to_base=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 1], [0, 0, 0, 1]]))


def test_grasp_pose_quaternion_is_the_gripper_frame():
    pose = GraspPose.from_axes(
        np.array([0.5, 0.0, 0.7]), np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.2]),
        width=0.04, score=1.0, detector="t", frame_id=0, stamp_ns=0, segment_id=0,
    )
    from grasp_daemon.geometry import matrix_from_quaternion

    rotation = matrix_from_quaternion(np.array(pose.orientation))
    assert np.allclose(rotation[:, 2], pose.approach) and np.allclose(rotation[:, 0], pose.closing_axis)
    assert np.allclose(pose.closing_axis, [0, 1, 0])  # made perpendicular to the approach


IDENTITY = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


@pytest.mark.parametrize(
    "header_change, expected",
    [
        ({"width": "8"}, "width: Input should be a valid integer"),  # types are checked, not coerced
        ({"height": 6.0}, "height: Input should be a valid integer"),
        ({"background": "yes"}, "background: Input should be a valid boolean"),
        ({"background": 1}, "background: Input should be a valid boolean"),
        ({"camera_to_base": [["1", 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "camera_to_base.0.0"),
        ({"intrinsics": {"fx": 10.0, "fy": 10.0, "cx": float("nan"), "cy": 3.0}}, "intrinsics.cx: Input should be a finite number"),
        ({"intrinsics": {"fx": float("inf"), "fy": 10.0, "cx": 4.0, "cy": 3.0}}, "intrinsics.fx"),
        ({"intrinsics": {"fx": 10.0, "fy": 10.0, "cx": 4.0e9, "cy": 3.0}}, "cx, cy .* far outside"),
        ({"camera_to_base": [[1, 0, 0, 5e4], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "more than 100 m"),
        ({"stamp_ns": 2**63}, "stamp_ns: Input should be less than or equal to"),  # int64
    ],
)
def test_header_types_and_ranges_are_checked_strictly(header_change, expected):
    header = {**header_dict(frame_id=5), **header_change}
    payload = hand_built(header, np.zeros((6, 8, 3), np.uint8), np.full((6, 8), 500, "<u2"))
    with pytest.raises(FrameError, match=expected) as caught:
        decode_frame(payload)
    assert caught.value.frame_id == 5


def raw_header_payload(text: str) -> bytes:
    head = text.encode()
    return b"GDF1" + struct.pack("<I", len(head)) + head


@pytest.mark.parametrize(
    "text, expected",
    [
        ('{"frame_id": ' + "[" * 50_000 + "]" * 50_000 + "}", "recursion limit exceeded"),
        ('{"frame_id": ' + "9" * 50_000 + "}", "number out of range"),
        ('{"frame_id": 1e999}', "frame_id"),
    ],
)
def test_hostile_json_headers_are_malformed_not_crashes(text, expected):
    with pytest.raises(FrameError, match=f"malformed header: .*{expected}") as caught:
        decode_frame(raw_header_payload(text))
    assert caught.value.frame_id is None


def test_frames_over_max_frame_pixels_are_refused_before_their_images_are_read():
    header = header_dict(frame_id=7, width=4096, height=4096, intrinsics={"fx": 3000.0, "fy": 3000.0, "cx": 2048.0, "cy": 2048.0})
    # Only the header is sent: the cap must refuse the frame before looking at (or allocating) the images.
    with pytest.raises(FrameError, match="4096x4096 = 16777216 pixels exceeds max_frame_pixels 2097152") as caught:
        decode_frame(raw_header_payload(json.dumps(header)))
    assert caught.value.frame_id == 7
    small = hand_built(header_dict(frame_id=8), np.zeros((6, 8, 3), np.uint8), np.full((6, 8), 500, "<u2"))
    with pytest.raises(FrameError, match="exceeds max_frame_pixels 47"):
        decode_frame(small, max_frame_pixels=47)
    assert decode_frame(small, max_frame_pixels=48).frame_id == 8
