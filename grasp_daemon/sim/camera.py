"""``sim-camera``: publish RGB-D frames of a simulated tabletop over Zenoh.

First a few frames of the empty table (``background=True``) so the daemon's
background model can learn it, then frames of the scene with its ground-truth
``SceneDescription`` in the header.  With a ``clear_key`` the camera listens to
execution results and makes the world as each grasp left it (``world_after``:
a lifted object carried away, pushed or toppled objects where they came to
rest, knocked-off ones gone) the next frame's scene, which turns the loop into a
table-clearing demo where grasps have consequences.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh
from pydantic import ValidationError
from tqdm import tqdm

from grasp_daemon.config import ZenohSettings
from grasp_daemon.protocol import encode_frame
from grasp_daemon.sim.cell_error import CellError, as_told
from grasp_daemon.sim.scene import Rendering, SceneSpec, TabletopScene
from grasp_daemon.sim.sensors import DEFAULT_SENSOR, command_sensor, frame_rng
from grasp_daemon.transport import close_after_sending, declare_frame_publisher, open_session, wait_for_subscriber
from grasp_daemon.types import DEPTH_DTYPES, DepthEncoding, ExecutionResult, FrameHeader, GraspMessage, SceneDescription

log = logging.getLogger(__name__)

_MORE_ATTEMPTS_S = 0.3  # quiet time after a failed attempt before the frame counts as answered

_MAX_DEPTH_MM = np.iinfo(np.uint16).max


@dataclass(frozen=True)
class SimCameraSummary:
    frames_published: int  # background frames included
    background_frames: int
    removed_objects: tuple[str, ...]
    objects_left: tuple[str, ...]
    elapsed_s: float
    placed: tuple[tuple[str, str], ...] = ()  # (object, bin) of every lifted object the executor put in a bin

    def __str__(self) -> str:
        rate = self.frames_published / self.elapsed_s if self.elapsed_s > 0 else 0.0
        text = (
            f"sim-camera: published {self.frames_published} frames ({self.background_frames} background) "
            f"in {self.elapsed_s:.1f} s ({rate:.1f} Hz)"
        )
        if self.removed_objects:
            text += f"; removed {', '.join(self.removed_objects)}"
        if self.placed:
            text += f"; into bins: {', '.join(f'{name} -> {bin_name}' for name, bin_name in self.placed)}"
        return text + f"; on the table: {', '.join(self.objects_left) or 'nothing'}"


def depth_for_wire(depth: np.ndarray, encoding: DepthEncoding) -> np.ndarray:
    """Metric float depth as the wire wants it: uint16 millimetres (16UC1) or float32 metres (32FC1); 0 stays 0."""
    if encoding == "16UC1":
        return np.clip(np.rint(depth * 1000.0), 0, _MAX_DEPTH_MM).astype(DEPTH_DTYPES["16UC1"])
    return depth.astype(DEPTH_DTYPES["32FC1"])


def frame_payload(
    rendering: Rendering,
    frame_id: int,
    stamp_ns: int,
    depth_encoding: DepthEncoding,
    background: bool,
    scene: SceneDescription | None,
) -> bytes:
    header = FrameHeader(
        frame_id=frame_id,
        stamp_ns=stamp_ns,
        color_encoding="rgb8",
        depth_encoding=depth_encoding,
        background=background,
        scene=scene,
        **rendering.header_fields,
    )
    return encode_frame(header, rendering.color, depth_for_wire(rendering.depth, depth_encoding))


class _ClearingListener:
    """Follows the daemon's answers while clearing: which frames got poses, what was lifted.

    The camera waits for the answer to each frame before rendering the next, so the
    executor never acts on a frame showing an object it already lifted.
    """

    def __init__(self) -> None:
        self.removals: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.worlds: queue.SimpleQueue[SceneDescription] = queue.SimpleQueue()
        self.placed: list[tuple[str, str]] = []  # (object, bin) in the order they went in
        self._answered = threading.Condition()
        self._poses: dict[int, int] = {}  # frame id -> poses published
        self._executed: dict[int, bool] = {}  # frame id -> whether one of its attempts lifted

    def on_grasps(self, sample: zenoh.Sample) -> None:
        try:
            message = GraspMessage.model_validate_json(sample.payload.to_bytes())
        except ValidationError as exc:
            log.warning("ignoring malformed grasp message on %s: %s", sample.key_expr, exc)
            return
        with self._answered:
            self._poses[message.frame_id] = len(message.poses)
            self._answered.notify_all()

    def on_execution(self, sample: zenoh.Sample) -> None:
        try:
            result = ExecutionResult.model_validate_json(sample.payload.to_bytes())
        except ValidationError as exc:
            log.warning("ignoring malformed execution result on %s: %s", sample.key_expr, exc)
            return
        if result.success and result.object_name and result.placed_in:
            self.placed.append((result.object_name, result.placed_in))
            log.info("sim-camera: %s (%s) went into bin %s", result.object_name, result.pose.object_class, result.placed_in)
        if result.world_after is not None:
            self.worlds.put(result.world_after)  # pushed, toppled, lifted, knocked off: the next scene
        elif result.success and result.object_name:
            self.removals.put(result.object_name)
        with self._answered:
            frame_id = result.pose.frame_id
            self._executed[frame_id] = self._executed.get(frame_id, False) or result.success
            self._answered.notify_all()

    def wait_for_answer(self, frame_id: int, grasps_timeout_s: float, execution_timeout_s: float) -> bool:
        """Wait for the frame's poses and, if there were any, their execution.  False when poses
        came but nothing was executed: the executor has no untried grasp left."""
        with self._answered:
            if not self._answered.wait_for(lambda: frame_id in self._poses, grasps_timeout_s):
                log.warning("no grasp message for frame %d within %.0f s; going on", frame_id, grasps_timeout_s)
                return True
            if self._poses[frame_id] == 0:
                return True
            if not self._answered.wait_for(lambda: frame_id in self._executed, execution_timeout_s):
                return False
            # An executor may try several poses per frame: the lift may follow a failure.
            # Go on at a lift, or once no further attempt has come for a moment.
            while not self._executed[frame_id] and self._answered.wait(_MORE_ATTEMPTS_S):
                pass
            return True


def run_sim_camera(
    zenoh_settings: ZenohSettings,
    key: str,
    spec: SceneSpec,
    frames: int | None = None,
    rate_hz: float = 2.0,
    background_frames: int = 2,
    depth_encoding: DepthEncoding = "16UC1",
    clear_key: str | None = None,
    grasps_key: str = "grasp_daemon/grasps",
    answer_timeout_s: float = 15.0,
    execution_timeout_s: float = 3.0,
    progress: bool = False,
    stop_event: threading.Event | None = None,
    wait_for_subscriber_s: float = 5.0,
    cell_error: CellError | None = None,
    sensor: str = DEFAULT_SENSOR,
) -> SimCameraSummary:
    """Publish ``background_frames`` empty-table frames, then ``frames`` scene frames (None: until
    ``stop_event`` is set or Ctrl-C), at ``rate_hz``.  Frame ids count from 0 across both.

    Publishing starts once a subscriber matches ``key`` or after ``wait_for_subscriber_s``, so
    a daemon started just before does not miss the background frames.

    With ``clear_key`` (the executions key) the camera clears the table: it waits for the
    daemon's answer to each frame (on ``grasps_key``, then ``clear_key``), removes what was
    lifted, and stops once the table is empty or the executor has no untried grasp left
    (poses published, nothing executed within ``execution_timeout_s``).

    With ``cell_error`` the headers carry a camera calibration that far off the one the scene is
    rendered with (drawn from the scene seed; :mod:`grasp_daemon.sim.cell_error`).

    ``sensor`` names the depth sensor model every frame goes through (:mod:`grasp_daemon.sim.sensors`),
    its noise drawn from the scene seed and the frame id; it sees the true scene, the header then
    carries the cell error's calibration.
    """
    sensed_through = command_sensor(sensor, spec.camera.width, spec.camera.height)
    if rate_hz <= 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    stop_event = stop_event or threading.Event()
    clearing = _ClearingListener() if clear_key is not None else None
    removed: list[str] = []
    published = 0
    period_s = 1.0 / rate_hz
    total = None if frames is None else background_frames + frames
    with TabletopScene(spec) as scene:
        log.info("sim-camera: %d objects on the table: %s", len(scene.object_names), ", ".join(scene.object_names))
        session = open_session(zenoh_settings)
        bar = tqdm(total=total, unit="frame", desc=f"sim-camera {key}", disable=not progress)
        started = time.monotonic()
        try:
            publisher = declare_frame_publisher(session, key)
            if clearing is not None:
                session.declare_subscriber(grasps_key, clearing.on_grasps)
                session.declare_subscriber(clear_key, clearing.on_execution)
            wait_for_subscriber(publisher, wait_for_subscriber_s, stop_event)
            started = next_frame_at = time.monotonic()
            while (total is None or published < total) and not stop_event.is_set():
                while clearing is not None and not clearing.worlds.empty():
                    # Attempts start from the frame's world; with several per frame the last one's world stands.
                    world = clearing.worlds.get()
                    for name in scene.apply_world(world):
                        removed.append(name)
                        log.info("sim-camera: %s left the table", name)
                while clearing is not None and not clearing.removals.empty():
                    name = clearing.removals.get()
                    try:
                        scene.remove_object(name)
                    except KeyError as exc:
                        log.warning("cannot clear %s: %s", name, exc.args[0])
                        continue
                    removed.append(name)
                    log.info("sim-camera: %s was lifted, removed it", name)
                background = published < background_frames
                if clearing is not None and not background and not scene.object_names:
                    log.info("sim-camera: the table is clear")
                    break
                stamp_ns = time.time_ns()
                noise = frame_rng(spec.seed, published)
                sensed = scene.render_background(sensed_through, noise) if background else scene.render(sensed_through, noise)
                rendering = as_told(sensed, cell_error, spec.seed)
                description = None if background else scene.scene_description()
                payload = frame_payload(rendering, published, stamp_ns, depth_encoding, background, description)
                publisher.put(payload)
                published += 1
                bar.update()
                if clearing is not None and not background:
                    if not clearing.wait_for_answer(published - 1, answer_timeout_s, execution_timeout_s):
                        log.info("sim-camera: poses but no execution: the executor has no untried grasp left")
                        break
                # Keep the rate without bursting to catch up after a slow frame.
                next_frame_at = max(next_frame_at + period_s, time.monotonic())
                stop_event.wait(next_frame_at - time.monotonic())
        except KeyboardInterrupt:
            log.info("sim-camera: interrupted")
        finally:
            bar.close()
            close_after_sending(session)  # an open session keeps Zenoh's threads alive and hangs interpreter exit
        return SimCameraSummary(
            frames_published=published,
            background_frames=min(published, background_frames),
            removed_objects=tuple(removed),
            objects_left=scene.object_names,
            elapsed_s=time.monotonic() - started,
            placed=tuple(clearing.placed) if clearing is not None else (),
        )
