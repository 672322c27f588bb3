"""``camera_to_base`` from ``/tf_static``: the chain of TransformStamped from the base frame to the camera.

With ``ros2_input.tf`` set (instead of a literal ``camera_to_base``) the daemon subscribes to
``tf2_msgs/msg/TFMessage`` on ``tf.topic`` over rmw_zenoh, keeps the latest transform of every
``child_frame_id``, and composes the chain between ``tf.base_frame`` and ``tf.camera_frame``
(through any intermediate frames, e.g. ``camera_link``; neither needs to be the tree's root).

``/tf_static`` is TRANSIENT_LOCAL: a broadcaster publishes once and late joiners still get it.
rmw_zenoh (rmw_subscription_data.cpp, rmw_publisher_data.cpp) does that with zenoh-ext's
advanced pub/sub: a TRANSIENT_LOCAL publisher is an AdvancedPublisher with a cache of ``depth``
samples and publisher detection; a TRANSIENT_LOCAL subscription is an AdvancedSubscriber with
history (``detect_late_publishers``, ``max_samples = depth``), subscriber detection and, when
reliable, heartbeat recovery.  :class:`StaticTransformListener` declares the same, so it gets
the cached transforms of broadcasters that published before the daemon started (and of those
that start after it).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import numpy as np
import zenoh
import zenoh.ext
from pydantic import BaseModel, ConfigDict, Field, field_validator

from grasp_daemon.protocol import FrameError
from grasp_daemon.ros2.discovery import RELIABLE, TRANSIENT_LOCAL, QosProfile, Ros2Node, check_topic_name
from grasp_daemon.ros2.messages import dds_type_name, message_type, typestore
from grasp_daemon.types import check_camera_to_base

log = logging.getLogger(__name__)

TF_MESSAGE_TYPE = "tf2_msgs/msg/TFMessage"
TF_HISTORY_DEPTH = 100  # per broadcaster; a static broadcaster re-sends all its transforms in one message
TF_STATIC_QOS = QosProfile(reliability=RELIABLE, durability=TRANSIENT_LOCAL, depth=TF_HISTORY_DEPTH)
MAX_KNOWN_LISTED = 12


class TfSettings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    base_frame: str = Field(default="base_link", description="the robot base frame the poses are given in")
    camera_frame: str = Field(default="camera_color_optical_frame",
                              description="the colour image's optical frame (its header.frame_id)")
    topic: str = Field(default="/tf_static", description="tf2_msgs/msg/TFMessage, transient local")

    @field_validator("base_frame", "camera_frame")
    @classmethod
    def _frame(cls, value: str) -> str:
        frame = value.lstrip("/")  # tf2 drops a leading slash too
        if not frame or any(c.isspace() for c in frame):
            raise ValueError(f"{value!r} is not a tf frame name")
        return frame

    @field_validator("topic")
    @classmethod
    def _topic(cls, value: str) -> str:
        return check_topic_name(value)


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of a quaternion (normalised first, as tf2 does); ValueError for a zero quaternion."""
    q = np.array([x, y, z, w], dtype=np.float64)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"rotation ({x}, {y}, {z}, {w}) is not a valid quaternion")
    x, y, z, w = q / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def transform_matrix(transform) -> np.ndarray:
    """4x4 of a geometry_msgs/msg/Transform: the child frame's pose in its parent (p_parent = T p_child)."""
    t, r = transform.translation, transform.rotation
    matrix = np.eye(4)
    matrix[:3, :3] = quaternion_matrix(r.x, r.y, r.z, r.w)
    matrix[:3, 3] = (t.x, t.y, t.z)
    if not np.isfinite(matrix).all():
        raise ValueError("translation is not finite")
    return matrix


@dataclass(frozen=True)
class Edge:
    parent: str
    matrix: np.ndarray  # child in parent


class TransformTree:
    """The latest transform of each child frame; looks up the transform between any two frames."""

    def __init__(self) -> None:
        self._edges: dict[str, Edge] = {}

    def set(self, parent: str, child: str, matrix: np.ndarray) -> None:
        self._edges[child.lstrip("/")] = Edge(parent.lstrip("/"), matrix)

    def _to_root(self, frame: str) -> tuple[list[str], np.ndarray]:
        """The frames from ``frame`` up to its tree's root, and ``frame``'s pose in that root."""
        chain, pose, seen = [frame], np.eye(4), {frame}
        while (edge := self._edges.get(chain[-1])) is not None and edge.parent not in seen:
            pose = edge.matrix @ pose
            chain.append(edge.parent)
            seen.add(edge.parent)
        return chain, pose

    def lookup(self, target: str, source: str) -> tuple[np.ndarray, list[str]] | None:
        """``source``'s pose in ``target`` (maps source coordinates into target) and the frames between, or None."""
        source_chain, source_in_root = self._to_root(source)
        target_chain, target_in_root = self._to_root(target)
        common = next((frame for frame in source_chain if frame in target_chain), None)
        if common is None:
            return None
        # Both poses re-expressed in the common ancestor instead of the root.
        _, common_in_root = self._to_root(common)
        to_common = np.linalg.inv(common_in_root)
        source_in_common, target_in_common = to_common @ source_in_root, to_common @ target_in_root
        path = target_chain[: target_chain.index(common) + 1] + source_chain[: source_chain.index(common)][::-1]
        return np.linalg.inv(target_in_common) @ source_in_common, path

    def missing(self, target: str, source: str) -> str:
        """Why ``lookup(target, source)`` finds nothing, naming the frames that are not linked."""
        target_root, source_root = self._to_root(target)[0][-1], self._to_root(source)[0][-1]
        known = sorted(f"{edge.parent} -> {child}" for child, edge in self._edges.items())
        listed = ", ".join(known[:MAX_KNOWN_LISTED]) + (", ..." if len(known) > MAX_KNOWN_LISTED else "")
        return f"nothing links {target_root} and {source_root} (known: {listed})"


class StaticTransforms:
    """The transforms received so far and ``base_frame -> camera_frame`` composed from them;
    :meth:`camera_to_base` is what the frames use."""

    def __init__(self, settings: TfSettings):
        self.settings = settings
        self._lock = threading.Lock()
        self._tree = TransformTree()
        self._messages = 0
        self._problem: str | None = None  # the last TFMessage or transform that could not be used
        self._camera_to_base: list[list[float]] | None = None
        self._path: list[str] = []

    def add_message(self, payload: bytes) -> None:
        """Take the transforms of one TFMessage (CDR); a bad one is remembered for the error message."""
        s = self.settings
        try:
            message = typestore().deserialize_cdr(payload, TF_MESSAGE_TYPE)
        except Exception as exc:  # rosbags raises assorted errors on short or garbled CDR
            with self._lock:
                self._problem = f"a sample is not a valid {TF_MESSAGE_TYPE} ({type(exc).__name__}: {exc})"
            return
        with self._lock:
            self._messages += 1
            for stamped in message.transforms:
                try:
                    self._tree.set(stamped.header.frame_id, stamped.child_frame_id, transform_matrix(stamped.transform))
                except ValueError as exc:
                    self._problem = f"{stamped.header.frame_id} -> {stamped.child_frame_id}: {exc}"
            found = self._tree.lookup(s.base_frame, s.camera_frame)
            if found is None:
                return
            matrix, path = found
            try:
                camera_to_base = check_camera_to_base(matrix.tolist())
            except ValueError as exc:
                self._problem = f"{' -> '.join(path)}: {exc}"
                return
            changed = path != self._path or self._camera_to_base is None or not np.allclose(matrix, self._camera_to_base)
            self._camera_to_base, self._path = camera_to_base, path
        if changed:
            log.info("camera_to_base from %s: %s", s.topic, " -> ".join(path))

    def camera_to_base(self, frame_id: int) -> list[list[float]]:
        """The camera optical frame in the base frame, or FrameError naming what is missing."""
        s = self.settings
        with self._lock:
            if self._camera_to_base is not None:
                return self._camera_to_base
            wanted = f"no transform {s.base_frame} -> {s.camera_frame} on {s.topic} yet"
            if self._messages == 0:
                reason = f"no {TF_MESSAGE_TYPE} received"
            else:
                reason = self._tree.missing(s.base_frame, s.camera_frame)
            if self._problem is not None:
                reason += f"; {self._problem}"
        raise FrameError(f"ros2_input.tf: {wanted}: {reason}", frame_id)


class StaticTransformListener(StaticTransforms):
    """:class:`StaticTransforms` fed by a subscription to the TFMessage topic, declared as rmw_zenoh
    declares a reliable TRANSIENT_LOCAL one (history from the publishers' caches, late publishers
    detected, heartbeat recovery) and announced with its liveliness token."""

    def __init__(self, session: zenoh.Session, node: Ros2Node, domain_id: int, settings: TfSettings):
        super().__init__(settings)
        node.announce_subscription(settings.topic, message_type(TF_MESSAGE_TYPE), TF_STATIC_QOS)
        key = f"{domain_id}/{settings.topic.strip('/')}/{dds_type_name(TF_MESSAGE_TYPE)}/*"
        self._subscriber = zenoh.ext.declare_advanced_subscriber(
            session, key, self._on_sample,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=TF_HISTORY_DEPTH),
            recovery=zenoh.ext.RecoveryConfig(heartbeat=True),
            subscriber_detection=True,
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.add_message(sample.payload.to_bytes())

    def close(self) -> None:
        self._subscriber.undeclare()
