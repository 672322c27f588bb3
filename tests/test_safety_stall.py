"""A hung stage is noticed without systemd: stage_timeout, status stalled, liveliness withdrawn; SIGTERM still ends it."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time

from conftest import Collector, free_port, write_config
from grasp_daemon.config import ZenohSettings
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import Detector, StageParams, StageSpec
from grasp_daemon.transport import declare_frame_publisher, open_session
from synthetic import SMALL_BOX, render
from test_daemon import learn_background, payload_of, send_and_wait

RELEASE = threading.Event()


class HangingDetector(Detector):
    """Hangs on frame 1 until the test releases it, like a detector stuck on a lock or a device."""

    def __init__(self, params):
        pass

    def detect(self, inputs):
        if inputs.frame.frame_id == 1:
            RELEASE.wait(30)
        return []


class HangingPlugin:
    @hookimpl
    def grasp_daemon_register_stages(self):
        return [StageSpec("detector", "hanging", StageParams, HangingDetector, "hangs on frame 1")]


class Liveliness:
    def __init__(self, session, key):
        self.events: queue.Queue = queue.Queue()
        self._subscriber = session.liveliness().declare_subscriber(key, lambda s: self.events.put(str(s.kind)), history=True)

    def next(self, timeout=10.0) -> str:
        return self.events.get(timeout=timeout)


def test_hung_stage_is_reported_marked_stalled_and_withdrawn_until_it_returns(start_daemon):
    RELEASE.clear()
    running = start_daemon((HangingPlugin(),), detector="hanging", frame_deadline_s=1.0)
    learn_background(running)  # the first frame may be slow on a loaded machine (imports): settle first
    running.status.next(where=lambda s: s["state"] == "ok" and s["frames_processed"] >= 1)
    alive = Liveliness(running.session, running.daemon.keys.alive)
    assert alive.next() == "SampleKind.PUT"
    try:
        running.send(payload_of(render([SMALL_BOX], frame_id=1)))
        timeout = running.errors.next(where=lambda e: e["kind"] == "stage_timeout" and e["frame_id"] == 1)
        assert timeout["stage"] == "detector"
        assert alive.next() == "SampleKind.DELETE"
        stalled = running.status.next(where=lambda s: s["state"] == "stalled")
        assert stalled["last_frame_age_s"] >= 1.0
    finally:
        RELEASE.set()
    assert alive.next() == "SampleKind.PUT"
    assert running.grasps.next(where=lambda m: m["frame_id"] == 1)["poses"] == []
    assert running.status.next(where=lambda s: s["state"] == "ok")["frames_processed"] >= 2
    assert send_and_wait(running, render([SMALL_BOX], frame_id=2))["frame_id"] == 2


FOREVER_PLUGIN = '''
import time
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import Detector, StageParams, StageSpec


class Forever(Detector):
    def __init__(self, params):
        pass

    def detect(self, inputs):
        while True:  # pure Python, never returns
            time.sleep(0.01)


@hookimpl
def grasp_daemon_register_stages():
    return [StageSpec("detector", "forever", StageParams, Forever, "never returns")]
'''


def test_sigterm_ends_the_daemon_within_2_s_while_a_stage_hangs(tmp_path):
    site = tmp_path / "site"
    (site / "forever_plugin-0.1.dist-info").mkdir(parents=True)
    (site / "forever_plugin.py").write_text(FOREVER_PLUGIN)
    (site / "forever_plugin-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: forever-plugin\nVersion: 0.1\n")
    (site / "forever_plugin-0.1.dist-info" / "entry_points.txt").write_text("[grasp_daemon]\nforever = forever_plugin\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = write_config(tmp_path / "daemon.yaml", endpoint, detector="forever", frame_deadline_s=1.0)
    process = subprocess.Popen([sys.executable, "-m", "grasp_daemon.cli", "run", "--config", str(config)],
                               env={**os.environ, "PYTHONPATH": str(site)}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    session = open_session(ZenohSettings(connect=[endpoint]))
    try:
        errors = Collector(session, "grasp_daemon/errors")
        publisher = declare_frame_publisher(session, "camera/rgbd")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not publisher.matching_status.matching:
            time.sleep(0.05)
        publisher.put(payload_of(render(frame_id=0, background=True)))
        errors.next(timeout=30, where=lambda e: e["kind"] == "stage_timeout")
        sent = time.monotonic()
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=5)
        assert time.monotonic() - sent < 2.0
        assert process.returncode == 0, process.stdout.read()
    finally:
        session.close()
        if process.poll() is None:
            process.kill()


class SlowExecutor:
    """Takes 2.5 s per frame with poses, like the simulated arm lifting an object."""

    def __init__(self, params):
        pass

    def execute(self, inputs):
        if inputs.poses:
            time.sleep(2.5)
        return []

    def close(self):
        pass


class SlowExecutorPlugin:
    @hookimpl
    def grasp_daemon_register_stages(self):
        return [StageSpec("executor", "slow", StageParams, SlowExecutor, "2.5 s per frame")]


def test_the_executor_has_its_own_deadline(start_daemon):
    running = start_daemon((SlowExecutorPlugin(),), executor="slow", frame_deadline_s=1.5, executor_deadline_s=2.0)
    learn_background(running)
    assert len(send_and_wait(running, render([SMALL_BOX], frame_id=1))["poses"]) == 1
    timeout = running.errors.next(where=lambda e: e["kind"] == "stage_timeout")
    assert (timeout["frame_id"], timeout["stage"]) == (1, "executor")
    assert "after 2 s" in timeout["message"]  # executor_deadline_s, not frame_deadline_s
