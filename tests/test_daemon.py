"""The daemon over real Zenoh on loopback: poses out, bad input answered, never dies."""

from __future__ import annotations

import json
import struct
import time

import numpy as np

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.protocol import encode_frame
from grasp_daemon.stages import Detector, StageParams, StageSpec
from grasp_daemon.types import GraspPose
from synthetic import SMALL_BOX, TALL_BOX, WIDE_BOX, render


def payload_of(frame) -> bytes:
    return encode_frame(frame.header, frame.color, np.round(frame.depth * 1000).astype("<u2"))


def send_and_wait(running, frame) -> dict:
    running.send(payload_of(frame))
    return running.grasps.next(where=lambda m: m["frame_id"] == frame.frame_id)


def learn_background(running) -> None:
    message = send_and_wait(running, render(frame_id=0, background=True))
    assert message["poses"] == []


def test_frame_with_objects_gets_poses_on_each_object(start_daemon):
    running = start_daemon()
    learn_background(running)
    message = send_and_wait(running, render([SMALL_BOX, TALL_BOX, WIDE_BOX], frame_id=1))
    assert message["detector"] == "pca"
    poses = message["poses"]
    assert len(poses) == 2  # the wide box cannot be grasped by an 8 cm gripper
    scores = [pose["score"] for pose in poses]
    assert scores == sorted(scores, reverse=True)
    for box in (SMALL_BOX, TALL_BOX):
        on_box = [p for p in poses if box.contains(np.array([p["position"]]), tolerance=0.01)[0]]
        assert len(on_box) == 1, f"expected one pose on the box at {box.center_xy}"
        assert on_box[0]["width"] <= 0.08
    assert set(message["latency_ms"]) >= {"background", "segmentation", "detector", "filter", "total"}


def test_bad_frames_get_errors_naming_frame_and_problem_and_daemon_goes_on(start_daemon):
    running = start_daemon()
    learn_background(running)
    good = payload_of(render([SMALL_BOX], frame_id=10))
    head_len = struct.unpack_from("<I", good, 4)[0]
    header = json.loads(good[8 : 8 + head_len])

    def with_header(**change) -> bytes:
        head = json.dumps({**header, **change}).encode()
        return b"GDF1" + struct.pack("<I", len(head)) + head + good[8 + head_len :]

    nan_depth = render([SMALL_BOX], frame_id=15)
    nan_header = nan_depth.header.model_copy(update={"depth_encoding": "32FC1"})
    bad = {
        11: (good[: len(good) // 2].replace(b'"frame_id":10', b'"frame_id":11'), "truncated payload"),
        12: (with_header(frame_id=12, width=header["width"] + 1), "header implies"),
        13: (with_header(frame_id=13, depth_encoding="mono16"), "unknown encoding"),
        14: (with_header(frame_id=14, intrinsics={"fx": 0}), "malformed header"),
        15: (encode_frame(nan_header, nan_depth.color, np.full(nan_depth.depth.shape, np.nan, "<f4")), "NaN/inf"),
        16: (encode_frame(nan_header.model_copy(update={"frame_id": 16}), nan_depth.color,
                          np.zeros(nan_depth.depth.shape, "<f4")), "zero"),
    }
    for frame_id, (payload, problem) in bad.items():
        running.send(payload)
        error = running.errors.next(where=lambda m: m["frame_id"] == frame_id)
        assert error["kind"] == "bad_frame"
        assert problem in error["message"], error
    running.send(b"not a frame at all")
    error = running.errors.next()
    assert error["frame_id"] is None and "not a grasp-daemon frame" in error["message"]
    message = send_and_wait(running, render([SMALL_BOX], frame_id=20))
    assert len(message["poses"]) == 1
    status = running.status.next(where=lambda s: s["frames_processed"] >= 2)
    assert status["errors"] == 7


class ExplodingDetector(Detector):
    name = "exploding"

    def __init__(self, params):
        self.calls = 0

    def detect(self, inputs):
        self.calls += 1
        if self.calls == 1:
            raise RuntimeError("kaboom on purpose")
        return []


class ExplodingPlugin:
    @hookimpl
    def grasp_daemon_register_stages(self):
        return [StageSpec("detector", "exploding", StageParams, ExplodingDetector, "raises once")]


def test_stage_that_raises_is_reported_and_the_next_frame_is_processed(start_daemon):
    running = start_daemon(plugins=(ExplodingPlugin(),), detector="exploding")
    learn_background_error = running.send(payload_of(render(frame_id=0, background=True)))
    error = running.errors.next(where=lambda m: m["frame_id"] == 0)
    assert error["kind"] == "stage_failed" and error["stage"] == "detector"
    assert "kaboom on purpose" in error["message"]
    message = send_and_wait(running, render([SMALL_BOX], frame_id=1))
    assert message["detector"] == "exploding" and message["poses"] == []


def test_burst_keeps_the_newest_frame_and_counts_the_dropped(start_daemon):
    running = start_daemon()
    learn_background(running)
    frames = [payload_of(render([SMALL_BOX, TALL_BOX], frame_id=i)) for i in range(1, 31)]
    for payload in frames:
        running.send(payload)
    answered = [running.grasps.next()]
    while answered[-1]["frame_id"] != 30:  # the newest is always processed
        answered.append(running.grasps.next())
    assert len(answered[-1]["poses"]) == 2
    seen = [m["frame_id"] for m in answered]
    status = running.status.next(where=lambda s: s["frames_received"] >= 31 and s["frames_processed"] + s["frames_dropped"] == s["frames_received"])
    assert status["frames_dropped"] > 0
    assert seen == sorted(set(seen)) and len(seen) == 30 - status["frames_dropped"]  # each answered once, in order
    assert status["latency"]["total"]["p50_ms"] > 0


def test_status_is_published_every_second(start_daemon):
    running = start_daemon()
    first = running.status.next(timeout=5)
    second = running.status.next(timeout=5)
    assert 0.5 < second["uptime_s"] - first["uptime_s"] < 2.0
    assert first["detector"] == "pca"


def test_minimal_publisher_from_protocol_doc_is_answered(start_daemon, tmp_path):
    import re
    import subprocess
    import sys

    from conftest import REPO

    doc = (REPO / "docs" / "protocol.md").read_text()
    code = re.search(r"### Minimal publisher.*?```python\n(.*?)```", doc, re.S).group(1)
    running = start_daemon()
    script = tmp_path / "publisher.py"
    script.write_text(code.replace("tcp/127.0.0.1:7447", running.endpoint))
    subprocess.run([sys.executable, str(script)], check=True, timeout=60)
    message = running.grasps.next(where=lambda m: m["frame_id"] == 0)
    assert message["poses"] == []  # a flat, empty view: answered, nothing to grasp


def test_camera_link_lost_and_back_daemon_goes_on(start_daemon):
    from grasp_daemon.config import ZenohSettings
    from grasp_daemon.transport import declare_frame_publisher, open_session, wait_for_subscriber
    import threading

    running = start_daemon()
    learn_background(running)
    for frame_id in (1, 2):  # each camera session connects, sends one frame and vanishes
        camera = open_session(ZenohSettings(connect=[running.endpoint]))
        publisher = declare_frame_publisher(camera, running.daemon.keys.frames)
        assert wait_for_subscriber(publisher, 10, threading.Event())
        publisher.put(payload_of(render([SMALL_BOX], frame_id=frame_id)))
        assert len(running.grasps.next(where=lambda m: m["frame_id"] == frame_id)["poses"]) == 1
        camera.close()
    status = running.status.next(where=lambda s: s["frames_processed"] >= 3)
    assert status["errors"] == 0


class WideDetector(Detector):
    """Ignores the gripper limits it is given: the filter must still stop its poses."""

    name = "wide"

    def __init__(self, params):
        pass

    def detect(self, inputs):
        return [
            GraspPose.from_axes(segment.centroid, np.array([0, 0, -1.0]), np.array([1.0, 0, 0]), width=0.07,
                                score=1.0, detector=self.name, frame_id=inputs.frame.frame_id,
                                stamp_ns=inputs.frame.header.stamp_ns, segment_id=segment.segment_id)
            for segment in inputs.segments
        ]


class WidePlugin:
    @hookimpl
    def grasp_daemon_register_stages(self):
        return [StageSpec("detector", "wide", StageParams, WideDetector, "too wide on purpose")]


def test_nothing_wider_than_the_configured_gripper_is_published(start_daemon):
    running = start_daemon(plugins=(WidePlugin(),), detector="wide", gripper={"max_opening": 0.05, "finger_depth": 0.04})
    learn_background(running)
    message = send_and_wait(running, render([SMALL_BOX, TALL_BOX], frame_id=1))
    assert message["poses"] == []
    assert message["filtered_out"]["too_wide"] == 2


class FailingExecutor:
    """An executor that raises: the poses are out already, so the frame still counts."""

    def __init__(self, params):
        pass

    def execute(self, inputs):
        if inputs.poses:
            raise RuntimeError("gripper unplugged")
        return []

    def close(self):
        raise RuntimeError("and it cannot be closed either")


class FailingExecutorPlugin:
    @hookimpl
    def grasp_daemon_register_stages(self):
        return [StageSpec("executor", "failing", StageParams, FailingExecutor, "raises")]


def test_failing_executor_is_reported_and_poses_still_published(start_daemon):
    running = start_daemon(plugins=(FailingExecutorPlugin(),), executor="failing")
    learn_background(running)
    message = send_and_wait(running, render([SMALL_BOX], frame_id=1))
    assert len(message["poses"]) == 1
    error = running.errors.next(where=lambda m: m["frame_id"] == 1)
    assert error["kind"] == "executor_failed" and error["stage"] == "executor"
    assert "gripper unplugged" in error["message"]
    status = running.status.next(where=lambda s: s["frames_processed"] >= 2)
    assert status["errors"] == 1


def test_reload_of_an_emptied_config_is_refused_and_the_running_one_kept(start_daemon):
    running = start_daemon()
    learn_background(running)
    running.config_path.write_text("")  # `: > config.yaml; systemctl reload`
    running.daemon.request_reload()
    report = running.errors.next(where=lambda e: e["kind"] == "config_rejected")
    assert "grasp_filter: missing section" in report["message"] and "running config kept" in report["message"]
    message = send_and_wait(running, render([SMALL_BOX], frame_id=1))
    assert len(message["poses"]) == 1
    assert running.daemon.resolved.config.grasp_filter.workspace_max == [1.0, 0.5, 1.2]


def test_hostile_headers_are_bad_frames_with_one_log_line_each(start_daemon, caplog):
    running = start_daemon()
    hostile = ['{"frame_id": ' + "[" * 20_000 + "]" * 20_000 + "}", '{"frame_id": ' + "9" * 20_000 + "}"]
    with caplog.at_level("WARNING", logger="grasp_daemon"):
        for text in hostile:
            head = text.encode()
            running.send(b"GDF1" + struct.pack("<I", len(head)) + head)
            error = running.errors.next()
            assert (error["kind"], error["stage"]) == ("bad_frame", None), error
            assert "malformed header" in error["message"]
    records = [r for r in caplog.records if r.name == "grasp_daemon"]
    assert len(records) == 2 and not any(r.exc_info for r in records)
