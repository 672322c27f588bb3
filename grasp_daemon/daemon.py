"""The long-running daemon: frames in over Zenoh, the pipeline, poses, status and errors out.

Threads: Zenoh calls :meth:`LatestFrame.offer` from its own thread for every
sample (it only swaps a reference, never blocks); a status thread publishes
counters every ``status_period_s``; a pipeline thread decodes and processes the
newest frame (and applies reloads between frames); the caller of
:meth:`Daemon.run` supervises: it notices a frame that has been in the stages
longer than ``frame_deadline_s`` (the executor: ``executor_deadline_s``) (reports ``stage_timeout``, marks the status
``stalled``, withdraws the liveliness token until the frame is done), pings the
systemd watchdog only while nothing is stalled, and stays responsive to
SIGTERM whatever a stage does.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import pluggy
import zenoh

from grasp_daemon import __version__
from grasp_daemon.cameras.realsense import RealSenseFrame, RealSenseInput
from grasp_daemon.config import ConfigError, ResolvedConfig, load_and_resolve
from grasp_daemon.pipeline import TIMED_STAGES, Pipeline, StageFailure, stage_in_progress
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.protocol import FrameError, decode_frame
from grasp_daemon.ros2.discovery import Ros2Node
from grasp_daemon.ros2.input import Ros2CameraInput, Ros2FramePair
from grasp_daemon.ros2.messages import StampError
from grasp_daemon.ros2.publisher import Ros2GraspPublisher
from grasp_daemon.service.registry import announcement_key
from grasp_daemon.service.sdnotify import SystemdNotifier, watchdog_interval
from grasp_daemon.transport import open_session
from grasp_daemon.types import DaemonStatus, ErrorReport, PipelineResult, StageLatency

log = logging.getLogger("grasp_daemon")

LATENCY_WINDOW = 500  # frames kept for the status percentiles
RESTART_ONLY_SETTINGS = ("name", "zenoh", "keys", "status_period_s", "ros2", "input", "ros2_input", "realsense",
                         "foxglove")  # bound to the session
SUPERVISE_PERIOD_S = 0.1
# On stop, how long the pipeline thread may take to finish its frame before the session is
# closed under it: SIGTERM must end the process within 2 s (the unit's TimeoutStopSec is 5 s).
STOP_GRACE_S = 0.3
# A last resort after SIGTERM: whatever still blocks the orderly stop (a Zenoh session closing under
# a stage that never returns, interpreter teardown), the process ends this long after the signal.
EXIT_DEADLINE_S = 1.5
InputFrame = bytes | Ros2FramePair | RealSenseFrame  # what the frame sources put in the mailbox


def _exit_now() -> None:
    log.error("the orderly stop took longer than %.1f s after SIGTERM; exiting now", EXIT_DEADLINE_S)
    logging.shutdown()
    os._exit(0)


class LatestFrame:
    """A one-slot mailbox: keeps only the newest frame (a native payload, a ROS 2 image pair or a
    RealSense frame) and counts the ones it replaced.

    Zenoh's ``RingChannel(1)`` keeps the latest too, but cannot say how many it
    dropped; the status needs that number.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._payload: InputFrame | None = None
        self._arrived = threading.Event()
        self._empty = threading.Event()
        self._empty.set()
        self.received = 0
        self.dropped = 0

    def offer(self, sample: zenoh.Sample) -> None:
        self.offer_payload(sample.payload.to_bytes())

    def offer_payload(self, payload: InputFrame) -> None:
        with self._lock:
            self.received += 1
            if self._payload is not None:
                self.dropped += 1
            self._payload = payload
            self._empty.clear()
        self._arrived.set()

    def take(self, timeout: float) -> InputFrame | None:
        if not self._arrived.wait(timeout):
            return None
        with self._lock:
            payload, self._payload = self._payload, None
            self._arrived.clear()
            self._empty.set()
        return payload

    def wait_taken(self, timeout: float) -> bool:
        """True once the slot is empty (the pipeline took the last frame), False after ``timeout``."""
        return self._empty.wait(timeout)


class LatencyStats:
    def __init__(self) -> None:
        self._samples = {name: deque(maxlen=LATENCY_WINDOW) for name in (*TIMED_STAGES, "total")}
        self._lock = threading.Lock()

    def add(self, latency_ms: dict[str, float]) -> None:
        with self._lock:
            for name, value in latency_ms.items():
                self._samples.setdefault(name, deque(maxlen=LATENCY_WINDOW)).append(value)

    def summary(self) -> dict[str, StageLatency]:
        with self._lock:
            snapshot = {name: list(values) for name, values in self._samples.items() if values}
        return {name: StageLatency.of(values) for name, values in snapshot.items()}


class Daemon:
    """Runs one pipeline over the frames of one Zenoh session until :meth:`stop`."""

    def __init__(
        self,
        resolved: ResolvedConfig,
        config_path: str | Path | None = None,
        plugin_manager: pluggy.PluginManager | None = None,
    ):
        self.plugin_manager = plugin_manager or make_plugin_manager()
        self.resolved = resolved
        self.config_path = Path(config_path) if config_path else None
        self.pipeline = Pipeline.build(resolved)
        self.notifier = SystemdNotifier()
        self.inbox = LatestFrame()
        self.latency = LatencyStats()
        self.frames_processed = 0
        self.errors = 0
        self.started = time.monotonic()
        self._stop = threading.Event()
        self._reload_requested = threading.Event()
        self._ready = threading.Event()
        self._session: zenoh.Session | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._counter_lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._frame_started: float | None = None  # monotonic time the frame now in the stages arrived there
        self._frame_in_progress: int | None = None
        self._last_answered: float | None = None
        self._observers: list[object] = []
        self._input_frames = 0  # frame ids of ROS 2 and RealSense input, which have none of their own
        self._ros2_converted = 0  # ROS 2 pairs that became frames (the first background_frames are background)
        self._camera: Ros2CameraInput | RealSenseInput | None = None
        self.stalled = False

    @classmethod
    def from_config_file(cls, path: str | Path) -> "Daemon":
        manager = make_plugin_manager()
        return cls(load_and_resolve(path, registered_stages(manager)), path, manager)

    # --- lifecycle -------------------------------------------------------------------------

    def run(self, install_signal_handlers: bool = True) -> None:
        """Process frames until :meth:`stop` (or SIGTERM/SIGINT).  SIGHUP reloads the config."""
        if install_signal_handlers:
            signal.signal(signal.SIGTERM, lambda *_: self._stop_within_deadline())
            signal.signal(signal.SIGINT, lambda *_: self._stop_within_deadline())
            signal.signal(signal.SIGHUP, lambda *_: self.request_reload())
        status_thread = threading.Thread(target=self._status_loop, name="status", daemon=True)
        # A daemon thread: a stage that never returns must not keep the process alive after SIGTERM.
        self._worker = threading.Thread(target=self._process_loop, name="pipeline", daemon=True)
        ping_every = watchdog_interval()
        last_ping = 0.0
        try:
            self._open()
            status_thread.start()
            self._worker.start()
            self.notifier.ready(f"grasp-daemon {__version__}: detector {self.pipeline.detector_name}")
            self._ready.set()
            log.info("ready: %s, detector %s", self._input_description(), self.pipeline.detector_name)
            while True:
                try:
                    self._supervise()
                except Exception as exc:  # the supervisor must outlive anything
                    log.error("supervising the pipeline failed: %s: %s", type(exc).__name__, exc)
                # A stalled pipeline gets no pings: systemd restarts it if it never recovers.
                if ping_every and not self.stalled and time.monotonic() - last_ping >= ping_every:
                    self.notifier.watchdog()
                    last_ping = time.monotonic()
                if self._stop.wait(min(SUPERVISE_PERIOD_S, ping_every) if ping_every else SUPERVISE_PERIOD_S):
                    break
        finally:
            self.notifier.stopping()
            self._stop.set()
            if status_thread.is_alive():
                status_thread.join(timeout=1)
            if self._worker.is_alive():
                self._worker.join(timeout=STOP_GRACE_S)
            self._close(pipeline_idle=not self._worker.is_alive())
            log.info("stopped after %d frames", self.frames_processed)

    @property
    def stage_abandoned(self) -> bool:
        """True after :meth:`run` when a stage was still running at stop (its thread is left behind)."""
        return self._worker is not None and self._worker.is_alive()

    def _process_loop(self) -> None:
        while not self._stop.is_set():
            try:  # last line of defence: the loop must outlive any frame and any reload
                if self._reload_requested.is_set():
                    self._reload()
                payload = self.inbox.take(0.2)
                if payload is None:
                    continue
                self._frame_started, self._frame_in_progress = time.monotonic(), None
                try:
                    self._handle(payload)
                finally:
                    self._frame_started = None
                    self._last_answered = time.monotonic()
            except Exception as exc:
                log.error("unexpected failure in the processing loop: %s: %s", type(exc).__name__, exc)
                self._report("stage_failed", None, "daemon", f"{type(exc).__name__}: {exc}")

    def _supervise(self) -> None:
        """Mark the pipeline stalled while a frame overruns its deadline, and ok once it is done.

        Perception (background to filter) has ``frame_deadline_s`` from the frame's start; the
        executor, which may move a (simulated) arm for seconds, has ``executor_deadline_s``."""
        config, now = self.resolved.config, time.monotonic()
        started, current = self._frame_started, stage_in_progress(self._worker)
        if started is None:
            stage, deadline, overrun = "daemon", 0.0, False  # no frame in hand
        elif current is None:
            return  # between two stages (or publishing): no change either way
        elif current[0] == "executor":
            stage, deadline = "executor", config.executor_deadline_s
            overrun = now - current[1] > deadline
        else:
            stage, deadline = current[0], config.frame_deadline_s
            overrun = now - started > deadline
        if overrun and not self.stalled:
            self.stalled = True
            self._withdraw_token()
            self._report("stage_timeout", self._frame_in_progress, stage,
                         f"still in stage {stage} after {deadline:g} s; liveliness withdrawn until the frame is done")
        elif not overrun and self.stalled:
            self.stalled = False
            self._declare_token()
            log.info("the stalled frame is done: processing again, liveliness declared")

    def stop(self) -> None:
        self._stop.set()

    def _stop_within_deadline(self) -> None:
        """SIGTERM: stop in order, and end the process after EXIT_DEADLINE_S if that blocks."""
        self.stop()
        timer = threading.Timer(EXIT_DEADLINE_S, _exit_now)
        timer.daemon = True
        timer.start()

    def request_reload(self) -> None:
        self._reload_requested.set()

    def wait_ready(self, timeout: float) -> bool:
        return self._ready.wait(timeout)

    @property
    def keys(self):
        return self.resolved.config.keys

    def _open(self) -> None:
        config = self.resolved.config
        self._session = open_session(config.zenoh)
        json_encoding = zenoh.Encoding.APPLICATION_JSON
        self._publishers = {
            name: self._session.declare_publisher(getattr(config.keys, name), encoding=json_encoding)
            for name in ("grasps", "executions", "status", "errors")
        }
        # For the life of the session: lists this daemon in `grasp-daemon status` (withdrawn only on stop).
        self._announcement = self._session.liveliness().declare_token(announcement_key(config.name, config.keys.status))
        # Kept: dropping the node would undeclare its liveliness tokens.
        self._ros2_node = ros2_node = (Ros2Node(self._session, config.ros2.domain_id, config.name)
                                       if config.ros2.enabled or config.input == "ros2" else None)
        self._ros2 = Ros2GraspPublisher(self._session, config.ros2, ros2_node) if config.ros2.enabled else None
        self._start_observers()
        self._declare_token()
        if config.input == "ros2":
            self._camera = Ros2CameraInput(self._session, ros2_node, config.ros2.domain_id, config.ros2_input,
                                           self.inbox.offer_payload)
        elif config.input == "realsense":
            self._camera = RealSenseInput(
                config.realsense, self.inbox.offer_payload, wait_taken=self.inbox.wait_taken,
                report=lambda message: self._report("input_unavailable", None, "realsense input", message))
            self._camera.start()
        else:
            self._subscriber = self._session.declare_subscriber(config.keys.frames, self.inbox.offer)

    def _input_description(self) -> str:
        config = self.resolved.config
        if config.input == "ros2":
            return f"ROS 2 camera topics {config.ros2_input.color_topic}, {config.ros2_input.depth_topic}"
        if config.input == "realsense":
            return f"reading {config.realsense.source}"
        return f"listening on {self.keys.frames}"

    def _start_observers(self) -> None:
        for observers in self.plugin_manager.hook.grasp_daemon_observers(config=self.resolved.config):
            for observer in observers or []:
                self.plugin_manager.register(observer)
                self._observers.append(observer)

    def _stop_observers(self) -> None:
        for observer in self._observers:
            self.plugin_manager.unregister(observer)
            try:
                if callable(close := getattr(observer, "close", None)):
                    close()
            except Exception:
                log.exception("closing observer %r failed", observer)
        self._observers = []

    def _declare_token(self) -> None:
        if self._session is not None and self._token is None:
            self._token = self._session.liveliness().declare_token(self.keys.alive)

    def _withdraw_token(self) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._token = None

    def _close(self, pipeline_idle: bool = True) -> None:
        if pipeline_idle:
            try:
                self.pipeline.close()
            except Exception:
                log.exception("closing the pipeline failed")
        else:  # closing an executor under a running stage could crash it; the process ends anyway
            current = stage_in_progress(self._worker)
            log.warning("a stage (%s) was still running at stop; pipeline not closed", current[0] if current else "daemon")
        if isinstance(self._camera, RealSenseInput):
            self._camera.close()
        self._stop_observers()
        if self._session is not None:
            # Closing the session undeclares everything declared on it.
            self._session.close()
            self._session = None

    # --- processing ------------------------------------------------------------------------

    def _handle(self, payload: InputFrame) -> None:
        try:
            config = self.resolved.config
            if isinstance(payload, Ros2FramePair):
                self._input_frames += 1
                background = self._ros2_converted < config.ros2_input.background_frames
                frame = payload.to_frame(self._input_frames - 1, config.min_valid_depth, config.max_frame_pixels, background)
                self._ros2_converted += 1
            elif isinstance(payload, RealSenseFrame):
                self._input_frames += 1
                frame = payload.to_frame(self._input_frames - 1, config.min_valid_depth, config.max_frame_pixels)
            else:
                frame = decode_frame(payload, config.min_valid_depth, config.max_frame_pixels)
        except FrameError as exc:
            self._report("bad_frame", exc.frame_id, None, exc.problem)
            return
        self._frame_in_progress = frame.frame_id
        try:
            perceived = self.pipeline.perceive(frame)
        except StageFailure as exc:
            self._report_stage_failure("stage_failed", exc)
            return
        self._publishers["grasps"].put(perceived.message.model_dump_json())
        if self._ros2 is not None:
            try:
                self._ros2.publish(perceived.message)
            except StampError as exc:  # the JSON message is out; ROS 2 cannot carry this stamp
                self._report("stage_failed", frame.frame_id, "ros2 output", str(exc))
        try:
            result = self.pipeline.execute(perceived)
        except StageFailure as exc:
            # The poses are out already: the frame counts as processed, its execution failed.
            self._report_stage_failure("executor_failed", exc)
            result = perceived
        for execution in result.executions:
            self._publishers["executions"].put(execution.model_dump_json())
        self.frames_processed += 1
        executor_ms = {"executor": result.executor_ms} if result.executor_ms is not None else {}
        self.latency.add({**result.message.latency_ms, **executor_ms})
        self._notify_plugins(result)

    def _report_stage_failure(self, kind: str, failure: StageFailure) -> None:
        log.debug("%s stage failed", failure.stage, exc_info=failure.error)
        self._report(kind, failure.frame_id, failure.stage, f"{type(failure.error).__name__}: {failure.error}")

    def _notify_plugins(self, result: PipelineResult) -> None:
        try:
            self.plugin_manager.hook.grasp_daemon_frame_processed(result=result)
        except Exception as exc:
            self._report("stage_failed", result.frame.frame_id, "frame_processed hook", f"{type(exc).__name__}: {exc}")

    def _report(self, kind: str, frame_id: int | None, stage: str | None, message: str) -> None:
        with self._counter_lock:  # reported from the pipeline and the supervising thread
            self.errors += 1
        report = ErrorReport(kind=kind, frame_id=frame_id, stage=stage, message=message, stamp_ns=time.time_ns())
        log.warning("%s: frame %s%s: %s", kind, frame_id, f", stage {stage}" if stage else "", message)
        if self._session is not None:
            self._publishers["errors"].put(report.model_dump_json())
        try:
            self.plugin_manager.hook.grasp_daemon_error(report=report)
        except Exception:
            log.exception("grasp_daemon_error hook failed")

    # --- status and reload -----------------------------------------------------------------

    def status(self) -> DaemonStatus:
        answered = self._last_answered
        return DaemonStatus(
            state="stalled" if self.stalled else "ok",
            last_frame_age_s=None if answered is None else round(time.monotonic() - answered, 3),
            uptime_s=round(time.monotonic() - self.started, 3),
            frames_received=self.inbox.received,
            frames_processed=self.frames_processed,
            frames_dropped=self.inbox.dropped,
            errors=self.errors,
            detector=self.pipeline.detector_name,
            latency=self.latency.summary(),
            input_problem=self._camera.problem if isinstance(self._camera, RealSenseInput) else None,
        )

    def _status_loop(self) -> None:
        period = self.resolved.config.status_period_s
        while not self._stop.wait(period):
            self._publishers["status"].put(self.status().model_dump_json())

    def _reload(self) -> None:
        """Swap in the config file's current contents; a bad one is refused and the running one kept."""
        self._reload_requested.clear()
        if self.config_path is None:
            return
        self.notifier.reloading()
        try:
            resolved = self._keep_session_settings(load_and_resolve(self.config_path, registered_stages(self.plugin_manager)))
            pipeline = Pipeline.build(resolved)
        except ConfigError as exc:
            self._report("config_rejected", None, None, f"reload refused, running config kept: {exc}")
        except Exception as exc:  # a plugin's factory may raise anything
            self._report("config_rejected", None, None, f"reload refused, running config kept: {type(exc).__name__}: {exc}")
        else:
            self.pipeline.close()
            self.pipeline = pipeline
            self.resolved = resolved
            log.info("reloaded %s: detector %s", self.config_path, pipeline.detector_name)
        self.notifier.ready(f"detector {self.pipeline.detector_name}")

    def _keep_session_settings(self, resolved: ResolvedConfig) -> ResolvedConfig:
        """Settings bound to the session stay as started; changing them needs a restart."""
        old, new = self.resolved.config, resolved.config
        kept = {name: getattr(old, name) for name in RESTART_ONLY_SETTINGS}
        if changed := [name for name, value in kept.items() if getattr(new, name) != value]:
            log.warning("reload: changes to %s take effect on restart", ", ".join(changed))
        return replace(resolved, config=new.model_copy(update=kept))
