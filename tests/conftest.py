"""Shared fixtures: real Zenoh sessions on loopback (multicast scouting off, explicit endpoints)."""

from __future__ import annotations

import importlib.util
import json
import queue
import socket
import threading
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from grasp_daemon.config import ZenohSettings, load_and_resolve
from grasp_daemon.daemon import Daemon
from grasp_daemon.install.extras import simulator_available
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.transport import declare_frame_publisher, open_session, wait_for_subscriber

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO / "config" / "default.yaml"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def write_config(path: Path, endpoint: str, connect=(), **overrides) -> Path:
    config = yaml.safe_load(DEFAULT_CONFIG.read_text())
    config["zenoh"] = {"mode": "peer", "listen": [endpoint], "connect": list(connect), "multicast_scouting": False}
    config.update(overrides)
    path.write_text(yaml.safe_dump(config))
    return path


class Collector:
    """Subscribes to a key and queues every JSON payload."""

    def __init__(self, session: zenoh.Session, key: str):
        self.key = key
        self.messages: queue.Queue = queue.Queue()
        self._subscriber = session.declare_subscriber(key, lambda s: self.messages.put(json.loads(s.payload.to_bytes())))

    def next(self, timeout: float = 10.0, where=lambda message: True) -> dict:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                message = self.messages.get(timeout=left)
            except queue.Empty:
                break
            if where(message):
                return message
        raise AssertionError(f"nothing matching arrived on {self.key} within {timeout} s")

    def drain(self) -> list[dict]:
        items = []
        while not self.messages.empty():
            items.append(self.messages.get_nowait())
        return items


class RunningDaemon:
    def __init__(self, daemon: Daemon, endpoint: str, config_path: Path):
        self.daemon = daemon
        self.endpoint = endpoint
        self.config_path = config_path
        self.session = open_session(ZenohSettings(connect=[endpoint]))
        keys = daemon.keys
        self.grasps = Collector(self.session, keys.grasps)
        self.errors = Collector(self.session, keys.errors)
        self.status = Collector(self.session, keys.status)
        self.executions = Collector(self.session, keys.executions)
        self.publisher = declare_frame_publisher(self.session, keys.frames)
        # Frames put before the daemon's subscriber is matched would be lost (a ROS 2 input daemon has none).
        if daemon.resolved.config.input == "native":
            assert wait_for_subscriber(self.publisher, 10, threading.Event()), "daemon never became reachable"
        self._wait_for_our_subscribers()

    def _wait_for_our_subscribers(self) -> None:
        """Our collectors must be known to the daemon before it publishes the first answer."""
        publishers = self.daemon._publishers
        deadline = time.monotonic() + 10
        while not all(p.matching_status.matching for p in publishers.values()):
            assert time.monotonic() < deadline, "the daemon never saw our subscribers"
            time.sleep(0.02)

    def send(self, payload: bytes) -> None:
        self.publisher.put(payload)

    def close(self) -> None:
        self.publisher.undeclare()
        self.session.close()


@pytest.fixture
def start_daemon(tmp_path):
    """Start a daemon (in a thread) on a fresh loopback port; returns a RunningDaemon."""
    started: list[tuple[RunningDaemon, threading.Thread]] = []

    def start(plugins: tuple = (), connect=(), **overrides) -> RunningDaemon:
        """``connect``: endpoints the daemon connects to besides listening on its own."""
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        config_path = write_config(tmp_path / f"daemon{len(started)}.yaml", endpoint, connect, **overrides)
        manager = make_plugin_manager(plugins)
        daemon = Daemon(load_and_resolve(config_path, registered_stages(manager)), config_path, manager)
        thread = threading.Thread(target=daemon.run, kwargs={"install_signal_handlers": False}, daemon=True)
        thread.start()
        assert daemon.wait_ready(30), "daemon not ready"
        running = RunningDaemon(daemon, endpoint, config_path)
        started.append((running, thread))
        return running

    yield start
    for running, thread in started:
        running.close()
        running.daemon.stop()
        thread.join(timeout=10)


# Where pybullet is not installed (the core install, e.g. Python 3.12+), simulator tests are
# skipped with this reason: modules that import the simulator, and tests marked `sim`.
SIM_SKIP_REASON = "simulator test: pybullet is not installed here (grasp-daemon[sim]; it has no wheel for Python 3.12+)"


REALSENSE_SKIP_REASON = "RealSense test: pyrealsense2 is not installed here (grasp-daemon[realsense])"


def pytest_collection_modifyitems(config, items):
    realsense = importlib.util.find_spec("pyrealsense2") is not None
    for item in items:
        if item.get_closest_marker("sim") and not simulator_available():
            item.add_marker(pytest.mark.skip(reason=SIM_SKIP_REASON))
        if item.get_closest_marker("realsense") and not realsense:
            item.add_marker(pytest.mark.skip(reason=REALSENSE_SKIP_REASON))


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector):
    report = yield
    if (report.failed and isinstance(collector, pytest.Module) and not simulator_available()
            and "No module named 'pybullet'" in str(report.longrepr)):
        report.outcome = "skipped"
        report.longrepr = (str(collector.path), 0, f"Skipped: {SIM_SKIP_REASON}")
    return report
