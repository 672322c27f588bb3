"""Frames from a ROS 2 camera driver over rmw_zenoh: Image + registered depth Image + CameraInfo.

With ``input: ros2`` the daemon subscribes, instead of the native frame key, to the color and
depth ``sensor_msgs/msg/Image`` and the ``sensor_msgs/msg/CameraInfo`` topics of
``ros2_input`` on rmw_zenoh's keys (any type hash), announces its subscriptions with rmw_zenoh's
liveliness tokens, and pairs color and depth whose ``header.stamp`` differ by at most
``stamp_tolerance_s``.  Zenoh's thread only reads the stamps and pairs; the pipeline thread
converts a pair (:meth:`Ros2FramePair.to_frame`) and a bad message becomes a ``bad_frame``
error naming the topic and field, exactly like a bad native frame.  The camera's placement is
either the literal ``camera_to_base`` or, with ``tf``, the transform chain from ``/tf_static``
(tf.py); until that chain is known every pair is refused with a ``bad_frame`` naming the missing
frames.
"""

from __future__ import annotations

import struct
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from grasp_daemon.protocol import FrameError, describe_validation, frame_from_images
from grasp_daemon.ros2.discovery import Ros2Node, check_topic_name
from grasp_daemon.ros2.messages import dds_type_name, message_type, typestore
from grasp_daemon.ros2.tf import StaticTransformListener, TfSettings
from grasp_daemon.types import Frame, FrameHeader, Intrinsics, check_camera_to_base

IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
COLOR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = {"16UC1": np.uint16, "32FC1": np.float32}
BYTES_PER_PIXEL = {"rgb8": 3, "bgr8": 3, "16UC1": 2, "32FC1": 4}
STAMP = struct.Struct("<iI")  # builtin_interfaces/Time right after the 4-byte CDR encapsulation header
PENDING_PER_TOPIC = 4  # unpaired images kept per topic while waiting for their partner


class Ros2InputSettings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    # realsense2_camera's defaults (camera namespace and name "camera", align_depth.enable: true)
    color_topic: str = "/camera/camera/color/image_raw"
    depth_topic: str = Field(default="/camera/camera/aligned_depth_to_color/image_raw",
                             description="depth registered to the color image (16UC1 mm or 32FC1 m)")
    info_topic: str = Field(default="/camera/camera/color/camera_info", description="the color camera's CameraInfo")
    stamp_tolerance_s: float = Field(default=0.01, ge=0, le=1, description="color and depth stamps may differ by this much")
    camera_to_base: list[list[float]] | None = Field(
        default=None, description="4x4 row-major transform of the camera optical frame into the base frame "
        "(input: ros2 needs this or tf)"
    )
    tf: TfSettings | None = Field(
        default=None, description="take camera_to_base from the transforms base_frame -> camera_frame on topic (/tf_static)"
    )
    background_frames: int = Field(default=0, ge=0, le=10000,
                                   description="the first N frames show the empty workspace (teach the background model)")

    @field_validator("color_topic", "depth_topic", "info_topic")
    @classmethod
    def _topic(cls, value: str) -> str:
        return check_topic_name(value)

    @field_validator("camera_to_base")
    @classmethod
    def _transform(cls, value: list[list[float]] | None) -> list[list[float]] | None:
        return None if value is None else check_camera_to_base(value)

    @model_validator(mode="after")
    def _one_placement(self) -> "Ros2InputSettings":
        if self.camera_to_base is not None and self.tf is not None:
            raise ValueError("set either camera_to_base or tf, not both (tf reads camera_to_base from /tf_static)")
        return self


def subscription_key(domain_id: int, topic: str, ros_type: str) -> str:
    """rmw_zenoh's data key of a topic, any type hash (Jazzy's and later releases' alike)."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/*"


def _stamp_ns(payload: bytes) -> int | None:
    if len(payload) < 4 + STAMP.size:
        return None
    sec, nanosec = STAMP.unpack_from(payload, 4)
    return sec * 1_000_000_000 + nanosec


def _deserialize(payload: bytes, ros_type: str, topic: str, frame_id: int):
    try:
        return typestore().deserialize_cdr(payload, ros_type)
    except Exception as exc:  # rosbags raises assorted errors on short or garbled CDR
        raise FrameError(f"{topic}: not a valid {ros_type} ({type(exc).__name__}: {exc})", frame_id) from None


def image_pixels(image, topic: str, encodings: tuple[str, ...], frame_id: int) -> np.ndarray:
    """(H, W, channels) array of a sensor_msgs/Image: row padding (``step``) cut off, native byte order."""
    if image.encoding not in encodings:
        raise FrameError(f"{topic}: encoding {image.encoding!r} is not supported (expected {' or '.join(encodings)})", frame_id)
    height, width, step = image.height, image.width, image.step
    pixel_bytes = BYTES_PER_PIXEL[image.encoding]
    if height == 0 or width == 0:
        raise FrameError(f"{topic}: empty image ({width}x{height})", frame_id)
    if step < width * pixel_bytes:
        raise FrameError(f"{topic}: step {step} is less than width {width} x {pixel_bytes} bytes ({image.encoding})", frame_id)
    data = np.asarray(image.data, dtype=np.uint8)
    if data.size < step * height:
        raise FrameError(f"{topic}: data has {data.size} bytes, height {height} x step {step} needs {step * height}", frame_id)
    rows = data[: step * height].reshape(height, step)[:, : width * pixel_bytes]
    if image.encoding in COLOR_ENCODINGS:
        pixels = rows.reshape(height, width, 3)
        return pixels[:, :, ::-1] if image.encoding == "bgr8" else pixels
    dtype = np.dtype(DEPTH_ENCODINGS[image.encoding]).newbyteorder(">" if image.is_bigendian else "<")
    depth = np.ascontiguousarray(rows).view(dtype).reshape(height, width)
    return depth.astype(dtype.newbyteorder("="), copy=False)


@dataclass(frozen=True)
class Ros2FramePair:
    """A color and a depth image of one moment, with the latest CameraInfo, still as CDR.

    ``tf`` places the camera when the settings have no literal ``camera_to_base``."""

    settings: Ros2InputSettings
    color: bytes
    depth: bytes
    info: bytes | None
    tf: StaticTransformListener | None = None

    def to_frame(self, frame_id: int, min_valid_depth: float, max_frame_pixels: int, background: bool = False) -> Frame:
        s = self.settings
        if self.info is None:
            raise FrameError(f"{s.info_topic}: no sensor_msgs/msg/CameraInfo received yet", frame_id)
        if s.camera_to_base is not None:
            camera_to_base = s.camera_to_base
        elif self.tf is not None:
            camera_to_base = self.tf.camera_to_base(frame_id)
        else:
            raise FrameError("ros2_input: neither camera_to_base nor tf is set", frame_id)
        color_msg = _deserialize(self.color, IMAGE_TYPE, s.color_topic, frame_id)
        depth_msg = _deserialize(self.depth, IMAGE_TYPE, s.depth_topic, frame_id)
        info = _deserialize(self.info, CAMERA_INFO_TYPE, s.info_topic, frame_id)
        if color_msg.width * color_msg.height > max_frame_pixels:
            raise FrameError(f"{s.color_topic}: {color_msg.width}x{color_msg.height} pixels exceed max_frame_pixels "
                             f"{max_frame_pixels}", frame_id)
        if (depth_msg.width, depth_msg.height) != (color_msg.width, color_msg.height):
            raise FrameError(f"{s.depth_topic}: depth is {depth_msg.width}x{depth_msg.height}, color "
                             f"{color_msg.width}x{color_msg.height}: depth must be registered to color (align_depth)", frame_id)
        color = image_pixels(color_msg, s.color_topic, COLOR_ENCODINGS, frame_id)
        depth = image_pixels(depth_msg, s.depth_topic, tuple(DEPTH_ENCODINGS), frame_id)
        k = np.asarray(info.k, dtype=np.float64)
        if (info.width, info.height) not in ((0, 0), (color_msg.width, color_msg.height)):
            raise FrameError(f"{s.info_topic}: CameraInfo is for {info.width}x{info.height}, the color image is "
                             f"{color_msg.width}x{color_msg.height}", frame_id)
        sec, nanosec = color_msg.header.stamp.sec, color_msg.header.stamp.nanosec
        try:
            intrinsics = Intrinsics(fx=k[0], fy=k[4], cx=k[2], cy=k[5])
            header = FrameHeader(frame_id=frame_id, stamp_ns=max(0, sec * 1_000_000_000 + nanosec),
                                 width=color_msg.width, height=color_msg.height, color_encoding="rgb8",
                                 depth_encoding=depth_msg.encoding, intrinsics=intrinsics,
                                 camera_to_base=camera_to_base, background=background)
        except ValidationError as exc:
            raise FrameError(f"{s.info_topic} / ros2_input: {describe_validation(exc)} (k = {k.tolist()})", frame_id) from None
        return frame_from_images(header, color, depth, min_valid_depth)


class FramePairer:
    """Pairs color and depth images by stamp (the latest CameraInfo goes with each pair).

    Called from Zenoh's thread: it only reads stamps and swaps references."""

    def __init__(self, settings: Ros2InputSettings, deliver: Callable[[Ros2FramePair], None],
                 tf: StaticTransformListener | None = None):
        self.settings = settings
        self._deliver = deliver
        self._tf = tf
        self._lock = threading.Lock()
        self._pending = {"color": deque(maxlen=PENDING_PER_TOPIC), "depth": deque(maxlen=PENDING_PER_TOPIC)}
        self._info: bytes | None = None
        self._tolerance_ns = int(settings.stamp_tolerance_s * 1e9)

    def on_info(self, payload: bytes) -> None:
        self._info = payload

    def on_image(self, role: str, payload: bytes) -> None:
        stamp = _stamp_ns(payload)
        other = "depth" if role == "color" else "color"
        with self._lock:
            if stamp is None:  # not even a header: let the pipeline report it as a bad frame
                pair = {role: payload, other: b""}
            else:
                partner = self._take_partner(other, stamp)
                if partner is None:
                    self._pending[role].append((stamp, payload))
                    return
                pair = {role: payload, other: partner}
        self._deliver(Ros2FramePair(self.settings, pair["color"], pair["depth"], self._info, self._tf))

    def _take_partner(self, role: str, stamp: int) -> bytes | None:
        """The pending image of ``role`` closest in time within tolerance; it and older ones leave the queue."""
        pending = self._pending[role]
        best = min(range(len(pending)), key=lambda i: abs(pending[i][0] - stamp), default=None)
        if best is None or abs(pending[best][0] - stamp) > self._tolerance_ns:
            return None
        payload = pending[best][1]
        for _ in range(best + 1):
            pending.popleft()
        return payload


class Ros2CameraInput:
    """Subscribes to the camera topics (and, with ``tf``, the TFMessage topic) on a session and
    hands each stamp-matched pair to ``deliver``."""

    def __init__(self, session: zenoh.Session, node: Ros2Node, domain_id: int, settings: Ros2InputSettings,
                 deliver: Callable[[Ros2FramePair], None]):
        self.tf = None if settings.tf is None else StaticTransformListener(session, node, domain_id, settings.tf)
        self.pairer = FramePairer(settings, deliver, self.tf)
        topics = {"color": (settings.color_topic, IMAGE_TYPE), "depth": (settings.depth_topic, IMAGE_TYPE),
                  "info": (settings.info_topic, CAMERA_INFO_TYPE)}
        self._subscribers = []
        for role, (topic, ros_type) in topics.items():
            node.announce_subscription(topic, message_type(ros_type))
            if role == "info":
                handler = lambda sample: self.pairer.on_info(sample.payload.to_bytes())  # noqa: E731
            else:
                handler = lambda sample, role=role: self.pairer.on_image(role, sample.payload.to_bytes())  # noqa: E731
            self._subscribers.append(session.declare_subscriber(subscription_key(domain_id, topic, ros_type), handler))

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers.clear()
        if self.tf is not None:
            self.tf.close()
