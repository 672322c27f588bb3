"""The daemon as systemd runs it: a real process, sd_notify, SIGHUP reload, SIGTERM, third-party plugins."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

from conftest import Collector, free_port, write_config
from grasp_daemon.config import ZenohSettings
from grasp_daemon.transport import declare_frame_publisher, open_session
from synthetic import SMALL_BOX, TALL_BOX, render
from test_daemon import payload_of

GRASP_DAEMON = [sys.executable, "-m", "grasp_daemon.cli"]

THIRD_PARTY_PLUGIN = '''
import numpy as np
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import Detector, StageParams, StageSpec
from grasp_daemon.types import GraspPose


class Params(StageParams):
    height: float = 0.02


class TopOfSegment(Detector):
    """One top-down grasp at each segment's highest point."""
    name = "top_of_segment"

    def __init__(self, params):
        self.params = params

    def detect(self, inputs):
        poses = []
        for segment in inputs.segments:
            top = segment.points[np.argmax(segment.points[:, 2])]
            poses.append(GraspPose.from_axes(
                top - [0, 0, self.params.height], np.array([0, 0, -1.0]), np.array([1.0, 0, 0]),
                width=0.05, score=1.0, detector=self.name, frame_id=inputs.frame.frame_id,
                stamp_ns=inputs.frame.header.stamp_ns, segment_id=segment.segment_id))
        return poses


@hookimpl
def grasp_daemon_register_stages():
    return [StageSpec("detector", "top_of_segment", Params, TopOfSegment, "a third-party test detector")]
'''


@pytest.fixture
def third_party_site(tmp_path) -> Path:
    """An installed third-party plugin: a module plus dist-info with a grasp_daemon entry point."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "top_plugin.py").write_text(THIRD_PARTY_PLUGIN)
    dist = site / "top_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: top-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[grasp_daemon]\ntop = top_plugin\n")
    return site


def test_plugins_command_lists_builtin_and_entry_point_plugins(third_party_site):
    env = {**os.environ, "PYTHONPATH": str(third_party_site)}
    listing = subprocess.run([*GRASP_DAEMON, "plugins"], capture_output=True, text=True, env=env, timeout=120)
    assert listing.returncode == 0, listing.stderr
    rows = [line.split()[:2] for line in listing.stdout.splitlines()]
    for row in (["background", "mog2"], ["segmentation", "tabletop"], ["detector", "pca"],
                ["executor", "publish"], ["detector", "top_of_segment"]):
        assert row in rows


class NotifySocket:
    def __init__(self, path: Path):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.path = path
        self.seen: list[str] = []

    def wait_for(self, assignment: str, timeout: float = 60) -> list[str]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                lines = self.sock.recv(4096).decode().split("\n")
            except socket.timeout:
                break
            self.seen.extend(lines)
            if assignment in lines:
                return lines
        raise AssertionError(f"{assignment} never arrived; got {self.seen}")


def test_service_lifecycle_notify_reload_swap_and_sigterm(tmp_path, third_party_site):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = write_config(tmp_path / "daemon.yaml", endpoint)
    notify = NotifySocket(tmp_path / "notify.sock")
    env = {**os.environ, "PYTHONPATH": str(third_party_site), "NOTIFY_SOCKET": str(notify.path),
           "WATCHDOG_USEC": "2000000"}
    process = subprocess.Popen([*GRASP_DAEMON, "run", "--config", str(config)], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    session = open_session(ZenohSettings(connect=[endpoint]))
    try:
        notify.wait_for("READY=1")
        notify.wait_for("WATCHDOG=1", timeout=5)  # pinged from the processing loop
        grasps = Collector(session, "grasp_daemon/grasps")
        errors = Collector(session, "grasp_daemon/errors")
        publisher = declare_frame_publisher(session, "camera/rgbd")

        def poses_for(frame) -> dict:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:  # the first puts may precede the link
                publisher.put(payload_of(frame))
                try:
                    return grasps.next(timeout=2, where=lambda m: m["frame_id"] == frame.frame_id)
                except AssertionError:
                    continue
            raise AssertionError(f"no poses for frame {frame.frame_id}")

        poses_for(render(frame_id=0, background=True))
        assert poses_for(render([SMALL_BOX, TALL_BOX], frame_id=1))["detector"] == "pca"

        # Swap the detector by one line, then SIGHUP: no restart.
        data = yaml.safe_load(config.read_text())
        config.write_text(yaml.safe_dump({**data, "detector": "top_of_segment"}))
        process.send_signal(signal.SIGHUP)
        notify.wait_for("RELOADING=1", timeout=10)
        notify.wait_for("READY=1", timeout=20)
        swapped = poses_for(render([SMALL_BOX, TALL_BOX], frame_id=2))
        assert swapped["detector"] == "top_of_segment" and len(swapped["poses"]) == 2

        # A bad config is refused; the running one stays.
        config.write_text(yaml.safe_dump({**data, "detector": "no_such_detector"}))
        process.send_signal(signal.SIGHUP)
        error = errors.next(timeout=20, where=lambda m: m["kind"] == "config_rejected")
        assert "no_such_detector" in error["message"] and "running config kept" in error["message"]
        assert poses_for(render([SMALL_BOX], frame_id=3))["detector"] == "top_of_segment"
        assert process.poll() is None

        sent = time.monotonic()
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=2)  # the unit's contract: SIGTERM exits cleanly within 2 s
        assert process.returncode == 0, process.stdout.read()
        notify.wait_for("STOPPING=1", timeout=1)
        assert time.monotonic() - sent < 2
    finally:
        session.close()
        if process.poll() is None:
            process.kill()


def test_endpoint_in_use_is_a_clear_error_not_a_traceback(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        config = write_config(tmp_path / "daemon.yaml", endpoint)
        run = subprocess.run([*GRASP_DAEMON, "run", "--config", str(config)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    assert f"cannot open the Zenoh session (mode peer, listen ['{endpoint}']" in run.stderr
    assert "Address already in use" in run.stderr and "Traceback" not in run.stderr
