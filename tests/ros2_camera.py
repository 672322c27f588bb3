"""A stand-in ROS 2 camera driver: sensor_msgs Image/CameraInfo built and serialised by rosbags,
published on rmw_zenoh's keys with the 33-byte attachment and rmw_zenoh's publisher tokens; and a
stand-in static transform broadcaster (tf2_msgs/msg/TFMessage on /tf_static, transient local)."""

from __future__ import annotations

import time

import numpy as np
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

from grasp_daemon.ros2.discovery import RELIABLE, SENSOR_QOS, TRANSIENT_LOCAL, QosProfile, Ros2Node
from grasp_daemon.ros2.publisher import rmw_attachment, topic_key
from grasp_daemon.types import Frame

JAZZY = get_typestore(Stores.ROS2_JAZZY)
IMAGE, CAMERA_INFO = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
IMAGE_TYPE = ("sensor_msgs::msg::dds_::Image_", JAZZY.hash_rihs01(IMAGE))
CAMERA_INFO_TYPE = ("sensor_msgs::msg::dds_::CameraInfo_", JAZZY.hash_rihs01(CAMERA_INFO))
TOPICS = {"color": "/camera/camera/color/image_raw", "depth": "/camera/camera/aligned_depth_to_color/image_raw",
          "info": "/camera/camera/color/camera_info"}


def header(stamp_ns: int, frame_id: str = "camera_color_optical_frame"):
    types = JAZZY.types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                        frame_id=frame_id)


def image_cdr(stamp_ns: int, pixels: np.ndarray, encoding: str, pad_bytes: int = 0, bigendian: bool = False) -> bytes:
    """An Image of ``pixels`` ((H, W, 3) uint8 or (H, W) uint16/float32) with ``pad_bytes`` of padding per row."""
    height, width = pixels.shape[:2]
    if bigendian:
        pixels = pixels.astype(pixels.dtype.newbyteorder(">"))
    rows = np.ascontiguousarray(pixels).view(np.uint8).reshape(height, -1)
    step = rows.shape[1] + pad_bytes
    padded = np.full((height, step), 0xAB, np.uint8)  # visible garbage in the padding
    padded[:, : rows.shape[1]] = rows
    message = JAZZY.types[IMAGE](header=header(stamp_ns), height=height, width=width, encoding=encoding,
                                 is_bigendian=int(bigendian), step=step, data=padded.ravel())
    return bytes(JAZZY.serialize_cdr(message, IMAGE))


def camera_info_cdr(stamp_ns: int, frame: Frame) -> bytes:
    types, intrinsics = JAZZY.types, frame.header.intrinsics
    k = np.array([intrinsics.fx, 0, intrinsics.cx, 0, intrinsics.fy, intrinsics.cy, 0, 0, 1], np.float64)
    p = np.array([intrinsics.fx, 0, intrinsics.cx, 0, 0, intrinsics.fy, intrinsics.cy, 0, 0, 0, 1, 0], np.float64)
    roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    message = types[CAMERA_INFO](header=header(stamp_ns), height=frame.header.height, width=frame.header.width,
                                 distortion_model="plumb_bob", d=np.zeros(5), k=k, r=np.eye(3).ravel(), p=p,
                                 binning_x=0, binning_y=0, roi=roi)
    return bytes(JAZZY.serialize_cdr(message, CAMERA_INFO))


class FakeRos2Camera:
    """Publishes frames as a RealSense driver on rmw_zenoh would (color bgr8 or rgb8, depth 16UC1 mm)."""

    def __init__(self, session: zenoh.Session, domain_id: int = 0, node_name: str = "camera"):
        self.node = Ros2Node(session, domain_id, node_name)
        self._topics = {}
        for role, topic in TOPICS.items():
            message_type = CAMERA_INFO_TYPE if role == "info" else IMAGE_TYPE
            publisher = session.declare_publisher(topic_key(domain_id, topic, message_type))
            self._topics[role] = [publisher, self.node.announce_publisher(topic, message_type, SENSOR_QOS), 0]

    def put(self, role: str, payload: bytes) -> None:
        entry = self._topics[role]
        entry[2] += 1
        entry[0].put(payload, attachment=rmw_attachment(entry[2], time.time_ns(), entry[1]))

    def wait_matched(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while not all(entry[0].matching_status.matching for entry in self._topics.values()):
            assert time.monotonic() < deadline, "the daemon never subscribed to the camera topics"
            time.sleep(0.02)

    def send(self, frame: Frame, color_encoding: str = "bgr8", depth_encoding: str = "16UC1", pad_bytes: int = 0,
             bigendian: bool = False, depth_stamp_offset_ns: int = 0) -> None:
        stamp = frame.header.stamp_ns
        color = frame.color[:, :, ::-1] if color_encoding == "bgr8" else frame.color
        depth = (np.round(frame.depth * 1000).astype(np.uint16) if depth_encoding == "16UC1"
                 else frame.depth.astype(np.float32))
        self.put("info", camera_info_cdr(stamp, frame))
        self.put("depth", image_cdr(stamp + depth_stamp_offset_ns, depth, depth_encoding, pad_bytes, bigendian))
        self.put("color", image_cdr(stamp, np.ascontiguousarray(color), color_encoding, pad_bytes))


# --- a static transform broadcaster (tf2_ros StaticTransformBroadcaster on rmw_zenoh) -----------------

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_MESSAGE_TYPE = ("tf2_msgs::msg::dds_::TFMessage_", JAZZY.hash_rihs01(TF_MESSAGE))
# StaticBroadcasterQoS: reliable, transient local, keep last 1.
STATIC_BROADCASTER_QOS = QosProfile(reliability=RELIABLE, durability=TRANSIENT_LOCAL, depth=1)


def transform_stamped(parent: str, child: str, translation, quaternion_xyzw, stamp_ns: int = 0):
    types = JAZZY.types
    x, y, z = translation
    qx, qy, qz, qw = quaternion_xyzw
    transform = types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
        rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    return types["geometry_msgs/msg/TransformStamped"](header=header(stamp_ns, parent), child_frame_id=child,
                                                       transform=transform)


def tf_message_cdr(transforms) -> bytes:
    return bytes(JAZZY.serialize_cdr(JAZZY.types[TF_MESSAGE](transforms=list(transforms)), TF_MESSAGE))


class FakeStaticBroadcaster:
    """Publishes TFMessages on /tf_static as rmw_zenoh does for a TRANSIENT_LOCAL publisher: an
    AdvancedPublisher with a cache of depth 1, publisher detection and sporadic heartbeats, the
    33-byte attachment and an MP token with the static broadcaster's QoS."""

    def __init__(self, session: zenoh.Session, domain_id: int = 0, node_name: str = "static_tf",
                 topic: str = "/tf_static"):
        self.node = Ros2Node(session, domain_id, node_name)
        self.gid = self.node.announce_publisher(topic, TF_MESSAGE_TYPE, STATIC_BROADCASTER_QOS)
        self.publisher = zenoh.ext.declare_advanced_publisher(
            session, topic_key(domain_id, topic, TF_MESSAGE_TYPE), reliability=zenoh.Reliability.RELIABLE,
            cache=zenoh.ext.CacheConfig(1), publisher_detection=True,
            sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=1.0))
        self._sequence = 0

    def send(self, transforms) -> None:
        self._sequence += 1
        self.publisher.put(tf_message_cdr(transforms), attachment=rmw_attachment(self._sequence, time.time_ns(), self.gid))

    def close(self) -> None:
        self.publisher.undeclare()
        self.node.close()


def answer(running, frame: Frame, timeout: float = 10) -> dict:
    """The grasp message of the frame (ROS 2 frames are known by their stamp, the daemon numbers them)."""
    return running.grasps.next(timeout, where=lambda m: m["stamp_ns"] == frame.header.stamp_ns)


def learn_background(running, camera, background: Frame) -> None:
    """Send the empty table until it is answered, like a driver's stream: the first samples after the
    subscriptions match can be lost, or the CameraInfo can come after the images."""
    for _ in range(10):
        camera.send(background)
        try:
            assert answer(running, background, timeout=1)["poses"] == []
            break
        except AssertionError:
            continue
    else:
        raise AssertionError("the background frame was never answered")
    running.errors.drain()
