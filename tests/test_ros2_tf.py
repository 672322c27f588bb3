"""camera_to_base from /tf_static: TFMessages (rosbags CDR, as ROS 2 sends them) through a real daemon."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import free_port, write_config
from grasp_daemon.config import ConfigError, ZenohSettings, load_config
from grasp_daemon.protocol import FrameError
from grasp_daemon.ros2.tf import StaticTransforms, TfSettings, TransformTree, transform_matrix
from grasp_daemon.transport import open_session
from ros2_camera import FakeRos2Camera, FakeStaticBroadcaster, answer, learn_background, tf_message_cdr, transform_stamped
from synthetic import SMALL_BOX, TABLE_HEIGHT, TALL_BOX, render

SCENE = [SMALL_BOX, TALL_BOX]
TF = {"base_frame": "base_link", "camera_frame": "camera_color_optical_frame", "topic": "/tf_static"}
# camera_link -> its optical frame as realsense2_camera publishes it (REP 103: z forward, x right, y down),
# 15 mm beside the camera_link origin.
LINK_TO_OPTICAL = np.eye(4)
LINK_TO_OPTICAL[:3, :3] = Rotation.from_quat([-0.5, 0.5, -0.5, 0.5]).as_matrix()
LINK_TO_OPTICAL[:3, 3] = [0.0, 0.015, 0.0]


def stamped(parent: str, child: str, matrix: np.ndarray):
    return transform_stamped(parent, child, matrix[:3, 3].tolist(), Rotation.from_matrix(matrix[:3, :3]).as_quat().tolist())


def two_hops() -> list:
    """base_link -> camera_link -> camera_color_optical_frame, composing to the synthetic camera's camera_to_base."""
    camera_to_base = np.asarray(render().header.camera_to_base)
    base_to_link = camera_to_base @ np.linalg.inv(LINK_TO_OPTICAL)
    return [stamped("base_link", "camera_link", base_to_link),
            stamped("camera_link", "camera_color_optical_frame", LINK_TO_OPTICAL)]


def poses_of(running, camera, frame_id: int) -> list[dict]:
    frame = render(SCENE, frame_id=frame_id)
    camera.send(frame)
    return answer(running, frame)["poses"]


def assert_same_poses(got: list[dict], expected: list[dict]) -> None:
    assert len(got) == len(expected) == 2
    np.testing.assert_allclose([p["position"] for p in got], [p["position"] for p in expected], atol=1e-6)
    for a, b in zip(got, expected):  # q and -q are the same rotation
        assert abs(float(np.dot(a["orientation"], b["orientation"]))) == pytest.approx(1.0, abs=1e-6)


def assert_on_the_boxes(poses: list[dict]) -> None:
    """In the base frame, a grasp on each box: above its centre, between the table and its top."""
    for box in SCENE:
        assert any(np.linalg.norm(np.subtract(p["position"][:2], box.center_xy)) < 0.03
                   and TABLE_HEIGHT < p["position"][2] <= box.top + 0.01 for p in poses), (box, poses)


def test_a_latched_two_hop_chain_places_the_camera_like_the_literal_camera_to_base(start_daemon):
    # The broadcaster publishes once, before the daemon exists: only its cache (transient local) can deliver it.
    broadcaster_endpoint = f"tcp/127.0.0.1:{free_port()}"
    broadcaster_session = open_session(ZenohSettings(listen=[broadcaster_endpoint]))
    try:
        broadcaster = FakeStaticBroadcaster(broadcaster_session)
        broadcaster.send(two_hops())
        literal = start_daemon(input="ros2", ros2_input={"camera_to_base": render().header.camera_to_base,
                                                         "background_frames": 1})
        literal_camera = FakeRos2Camera(literal.session)
        literal_camera.wait_matched()
        learn_background(literal, literal_camera, render(frame_id=0, background=True))
        expected = poses_of(literal, literal_camera, 1)

        running = start_daemon(connect=[broadcaster_endpoint], input="ros2",
                               ros2_input={"tf": TF, "background_frames": 1})
        camera = FakeRos2Camera(running.session)
        camera.wait_matched()
        learn_background(running, camera, render(frame_id=0, background=True))
        got = poses_of(running, camera, 1)
        assert_same_poses(got, expected)
        assert_on_the_boxes(got)
        assert running.errors.drain() == []
    finally:
        broadcaster_session.close()


def test_frames_are_refused_naming_the_missing_frames_until_the_chain_is_complete(start_daemon):
    running = start_daemon(input="ros2", ros2_input={"tf": TF, "background_frames": 1})
    camera = FakeRos2Camera(running.session)
    camera.wait_matched()
    for _ in range(10):  # the first samples after matching can be lost
        camera.send(render(frame_id=0, background=True))
        try:
            error = running.errors.next(timeout=1, where=lambda m: m["message"].startswith("ros2_input.tf"))
            break
        except AssertionError:
            continue
    assert error["kind"] == "bad_frame"
    assert error["message"] == ("ros2_input.tf: no transform base_link -> camera_color_optical_frame on /tf_static yet: "
                                "no tf2_msgs/msg/TFMessage received")
    assert running.grasps.drain() == []  # refused, not answered

    broadcaster = FakeStaticBroadcaster(running.session)  # starts after the daemon: detected, then queried
    base_to_link, link_to_optical = two_hops()
    broadcaster.send([link_to_optical])  # the camera driver's half only
    message = ""
    for _ in range(20):
        camera.send(render(frame_id=0, background=True))
        message = running.errors.next()["message"]
        if "nothing links" in message:
            break
    assert message == ("ros2_input.tf: no transform base_link -> camera_color_optical_frame on /tf_static yet: "
                       "nothing links base_link and camera_link (known: camera_link -> camera_color_optical_frame)")

    # A static broadcaster re-sends all its transforms; the cache (depth 1) keeps the complete message.
    broadcaster.send([link_to_optical, base_to_link])
    running.errors.drain()
    learn_background(running, camera, render(frame_id=0, background=True))  # the first converted pair is the background frame
    got = poses_of(running, camera, 1)
    assert_on_the_boxes(got)
    broadcaster.close()


# --- the transform chain alone ------------------------------------------------------------------------

def test_the_chain_composes_through_intermediate_frames_and_common_ancestors():
    rng = np.random.default_rng(4)

    def random_pose():
        matrix = np.eye(4)
        matrix[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        matrix[:3, 3] = rng.uniform(-1, 1, 3)
        return matrix

    world_base, world_mount, mount_link, link_optical = (random_pose() for _ in range(4))
    tree = TransformTree()
    for parent, child, matrix in (("world", "base_link", world_base), ("world", "mount", world_mount),
                                  ("mount", "camera_link", mount_link), ("camera_link", "optical", link_optical)):
        tree.set(parent, child, transform_matrix(stamped(parent, child, matrix).transform))
    matrix, path = tree.lookup("base_link", "optical")
    expected = np.linalg.inv(world_base) @ world_mount @ mount_link @ link_optical
    np.testing.assert_allclose(matrix, expected, atol=1e-9)
    assert path == ["base_link", "world", "mount", "camera_link", "optical"]
    np.testing.assert_allclose(tree.lookup("optical", "base_link")[0], np.linalg.inv(expected), atol=1e-9)
    assert tree.lookup("base_link", "somewhere") is None


def test_a_garbled_sample_and_a_zero_quaternion_are_named_and_the_chain_still_completes():
    tf = StaticTransforms(TfSettings())
    tf.add_message(b"\x00\x01\x00\x00\x07")
    with pytest.raises(FrameError, match=r"no tf2_msgs/msg/TFMessage received; a sample is not a valid tf2_msgs/msg/TFMessage"):
        tf.camera_to_base(3)
    base_to_link, link_to_optical = two_hops()
    broken = transform_stamped("base_link", "camera_link", [0, 0, 0], [0, 0, 0, 0])
    tf.add_message(tf_message_cdr([broken, link_to_optical]))
    with pytest.raises(FrameError, match=r"base_link -> camera_link: rotation \(0.0, 0.0, 0.0, 0.0\) is not a valid quaternion"):
        tf.camera_to_base(4)
    tf.add_message(tf_message_cdr([base_to_link]))
    np.testing.assert_allclose(tf.camera_to_base(5), render().header.camera_to_base, atol=1e-9)


def test_tf_and_camera_to_base_are_one_or_the_other(tmp_path):
    endpoint = "tcp/127.0.0.1:7447"
    both = write_config(tmp_path / "both.yaml", endpoint, input="ros2",
                        ros2_input={"tf": TF, "camera_to_base": render().header.camera_to_base})
    with pytest.raises(ConfigError, match=r"ros2_input: Value error, set either camera_to_base or tf, not both"):
        load_config(both)
    neither = write_config(tmp_path / "neither.yaml", endpoint, input="ros2")
    with pytest.raises(ConfigError, match=r"input: ros2 needs ros2_input.camera_to_base .* or ros2_input.tf"):
        load_config(neither)
    config = load_config(write_config(tmp_path / "tf.yaml", endpoint, input="ros2",
                                      ros2_input={"tf": {"camera_frame": "/camera_color_optical_frame"}}))
    assert config.ros2_input.tf.camera_frame == "camera_color_optical_frame"  # a leading slash dropped, as tf2 does
    assert (config.ros2_input.tf.base_frame, config.ros2_input.tf.topic) == ("base_link", "/tf_static")
    named = load_config(write_config(tmp_path / "named.yaml", endpoint, name="cam_left", input="ros2",
                                     ros2_input={"tf": {"camera_frame": "{name}_color_optical_frame"}}))
    assert named.ros2_input.tf.camera_frame == "cam_left_color_optical_frame"  # {name} as in the other topics
