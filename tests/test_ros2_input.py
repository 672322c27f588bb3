"""Frames from a ROS 2 camera (sensor_msgs Image + CameraInfo over rmw_zenoh) through a real daemon."""

from __future__ import annotations

import queue

import numpy as np
import pytest

from grasp_daemon.protocol import FrameError
from grasp_daemon.ros2.discovery import SUBSCRIPTION, parse_token
from grasp_daemon.ros2.input import Ros2FramePair, Ros2InputSettings, image_pixels
from ros2_camera import JAZZY, TOPICS, FakeRos2Camera, answer, camera_info_cdr, image_cdr, learn_background
from synthetic import SMALL_BOX, TALL_BOX, render

SCENE = [SMALL_BOX, TALL_BOX]


def ros2_input_daemon(start_daemon, **ros2_input):
    camera_to_base = render().header.camera_to_base
    running = start_daemon(input="ros2", ros2_input={"camera_to_base": camera_to_base, "background_frames": 1,
                                                     **ros2_input})
    camera = FakeRos2Camera(running.session)
    camera.wait_matched()
    learn_background(running, camera, render(frame_id=0, background=True))
    return running, camera


def positions(message: dict) -> list[list[float]]:
    return [pose["position"] for pose in message["poses"]]


def test_ros2_camera_frames_give_the_same_poses_as_native_frames(start_daemon):
    running, camera = ros2_input_daemon(start_daemon)
    plain = render(SCENE, frame_id=1)
    camera.send(plain)  # bgr8 colour, 16UC1 depth, no padding
    first = answer(running, plain)
    assert len(first["poses"]) == 2
    # The same scene with padded rows, big-endian depth and rgb8 colour: the same poses.
    camera.send(render(SCENE, frame_id=2), color_encoding="rgb8", pad_bytes=6, bigendian=True)
    second = answer(running, render(frame_id=2))
    np.testing.assert_allclose(positions(second), positions(first), atol=1e-9)
    # 32FC1 metres, depth stamped 3 ms after colour (within the 10 ms tolerance).
    camera.send(render(SCENE, frame_id=3), depth_encoding="32FC1", depth_stamp_offset_ns=3_000_000)
    third = answer(running, render(frame_id=3))
    assert third["frame_id"] == first["frame_id"] + 2  # the daemon numbers the ROS 2 frames it answers
    np.testing.assert_allclose(positions(third), positions(first), atol=1e-6)
    assert running.errors.drain() == []


def test_a_wrong_encoding_is_a_bad_frame_naming_the_topic_and_field_and_the_daemon_goes_on(start_daemon):
    running, camera = ros2_input_daemon(start_daemon)
    frame = render(SCENE, frame_id=1)
    camera.put("info", camera_info_cdr(frame.header.stamp_ns, frame))
    camera.put("depth", image_cdr(frame.header.stamp_ns, np.round(frame.depth * 1000).astype(np.uint16), "16UC1"))
    camera.put("color", image_cdr(frame.header.stamp_ns, frame.color[:, :, 0].copy(), "mono8"))
    error = running.errors.next()
    assert error["kind"] == "bad_frame"
    assert error["message"] == f"{TOPICS['color']}: encoding 'mono8' is not supported (expected rgb8 or bgr8)"
    camera.send(render(SCENE, frame_id=2))
    answered = answer(running, render(frame_id=2))
    assert len(answered["poses"]) == 2 and answered["frame_id"] == error["frame_id"] + 1


def test_images_further_apart_than_the_tolerance_are_not_paired(start_daemon):
    running, camera = ros2_input_daemon(start_daemon, stamp_tolerance_s=0.002)
    camera.send(render(SCENE, frame_id=1), depth_stamp_offset_ns=5_000_000)
    camera.send(render(SCENE, frame_id=2), depth_stamp_offset_ns=1_000_000)
    message = running.grasps.next(where=lambda m: m["stamp_ns"] != render(frame_id=0).header.stamp_ns)
    # Only the second pair was within 2 ms: the first colour image found no depth partner.
    assert message["stamp_ns"] == render(frame_id=2).header.stamp_ns
    assert running.errors.drain() == [] and running.grasps.drain() == []


def test_the_daemon_announces_its_camera_subscriptions(start_daemon):
    running, _ = ros2_input_daemon(start_daemon)
    tokens = queue.Queue()
    subscriber = running.session.liveliness().declare_subscriber("@ros2_lv/0/**", tokens.put, history=True)
    endpoints = set()
    while len(endpoints) < 3:
        key = str(tokens.get(timeout=10).key_expr)
        endpoint = parse_token(key)
        if endpoint is not None and endpoint.kind == SUBSCRIPTION and endpoint.node_name == "grasp_daemon":
            endpoints.add((endpoint.topic, endpoint.ros_type, endpoint.type_hash))
    subscriber.undeclare()
    assert endpoints == {(TOPICS["color"], "sensor_msgs/msg/Image", JAZZY.hash_rihs01("sensor_msgs/msg/Image")),
                         (TOPICS["depth"], "sensor_msgs/msg/Image", JAZZY.hash_rihs01("sensor_msgs/msg/Image")),
                         (TOPICS["info"], "sensor_msgs/msg/CameraInfo", JAZZY.hash_rihs01("sensor_msgs/msg/CameraInfo"))}


# --- the conversion alone --------------------------------------------------------------------------

def deserialized(payload: bytes):
    return JAZZY.deserialize_cdr(payload, "sensor_msgs/msg/Image")


@pytest.mark.parametrize("pad_bytes", [0, 1, 7])
def test_padded_bgr8_rows_come_out_as_the_rgb_image(pad_bytes):
    rgb = np.random.default_rng(pad_bytes).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    message = deserialized(image_cdr(0, np.ascontiguousarray(rgb[:, :, ::-1]), "bgr8", pad_bytes))
    assert message.step == 21 + pad_bytes
    np.testing.assert_array_equal(image_pixels(message, "/c", ("rgb8", "bgr8"), 0), rgb)


@pytest.mark.parametrize("dtype, encoding", [(np.uint16, "16UC1"), (np.float32, "32FC1")])
@pytest.mark.parametrize("bigendian", [False, True])
def test_depth_in_either_byte_order_reads_as_the_same_values(dtype, encoding, bigendian):
    depth = (np.arange(12).reshape(3, 4) * 257 + 3).astype(dtype)
    message = deserialized(image_cdr(0, depth, encoding, pad_bytes=2, bigendian=bigendian))
    np.testing.assert_array_equal(image_pixels(message, "/d", ("16UC1", "32FC1"), 0), depth)


def test_a_step_shorter_than_a_row_and_short_data_are_refused_by_name():
    message = deserialized(image_cdr(0, np.zeros((4, 5), np.uint16), "16UC1"))
    short_step = type(message)(**{**message.__dict__, "step": 9})
    with pytest.raises(FrameError, match=r"^frame 3: /d: step 9 is less than width 5 x 2 bytes \(16UC1\)$"):
        image_pixels(short_step, "/d", ("16UC1",), 3)
    short_data = type(message)(**{**message.__dict__, "data": message.data[:-1]})
    with pytest.raises(FrameError, match=r"^frame 3: /d: data has 39 bytes, height 4 x step 10 needs 40$"):
        image_pixels(short_data, "/d", ("16UC1",), 3)


def test_a_pair_without_camera_info_or_with_garbage_is_a_frame_error():
    frame = render(SCENE)
    settings = Ros2InputSettings(camera_to_base=frame.header.camera_to_base)
    color = image_cdr(0, frame.color, "rgb8")
    depth = image_cdr(0, np.round(frame.depth * 1000).astype(np.uint16), "16UC1")
    with pytest.raises(FrameError, match="camera_info: no sensor_msgs/msg/CameraInfo received yet"):
        Ros2FramePair(settings, color, depth, None).to_frame(0, 0.05, 1 << 21)
    with pytest.raises(FrameError, match=r"aligned_depth_to_color/image_raw: not a valid sensor_msgs/msg/Image"):
        Ros2FramePair(settings, color, depth[:40], camera_info_cdr(0, frame)).to_frame(0, 0.05, 1 << 21)
    converted = Ros2FramePair(settings, color, depth, camera_info_cdr(0, frame)).to_frame(5, 0.05, 1 << 21)
    assert converted.header.intrinsics == frame.header.intrinsics and converted.frame_id == 5
    np.testing.assert_allclose(converted.depth, frame.depth, atol=1e-6)


def test_ros2_input_without_camera_to_base_is_refused_by_name(tmp_path):
    from conftest import write_config
    from grasp_daemon.config import ConfigError, load_config

    path = write_config(tmp_path / "c.yaml", "tcp/127.0.0.1:7447", input="ros2")
    with pytest.raises(ConfigError, match=r"input: ros2 needs ros2_input.camera_to_base"):
        load_config(path)
    mirrored = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 1], [0, 0, 0, 1]]
    path = write_config(tmp_path / "m.yaml", "tcp/127.0.0.1:7447", input="ros2", ros2_input={"camera_to_base": mirrored})
    with pytest.raises(ConfigError, match=r"ros2_input.camera_to_base: Value error, camera_to_base rotation is a reflection"):
        load_config(path)
