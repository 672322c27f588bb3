"""The built-in stages register under their config names; executor publish moves nothing."""

from __future__ import annotations

import time

import numpy as np
from synthetic import SMALL_BOX, TALL_BOX, render, segment_scene

from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.protocol import encode_frame
from grasp_daemon.stages import ExecutionInput
from grasp_daemon.types import DetectionInput, GripperLimits
from grasp_daemon_plugins.detector_pca import PcaDetector, PcaParams


def test_the_built_in_stages_are_registered():
    stages = registered_stages(make_plugin_manager())

    for key in [("background", "mog2"), ("segmentation", "tabletop"), ("detector", "pca"), ("executor", "publish")]:
        assert key in stages


def test_publish_executes_nothing_even_when_given_poses():
    frame, foreground, segmentation = segment_scene([SMALL_BOX, TALL_BOX])
    poses = tuple(PcaDetector(PcaParams()).detect(DetectionInput(frame, foreground, segmentation, GripperLimits())))
    assert len(poses) == 2
    spec = registered_stages(make_plugin_manager())[("executor", "publish")].spec
    executor = spec.factory(spec.params())

    inputs = ExecutionInput(frame=frame, segments=segmentation.segments, poses=poses, table=segmentation.table)
    assert executor.execute(inputs) == []
    executor.close()


def payload_of(frame) -> bytes:
    return encode_frame(frame.header, frame.color, np.round(frame.depth * 1000).astype("<u2"))


def test_with_publish_the_daemon_sends_the_poses_and_no_execution(start_daemon):
    running = start_daemon(executor="publish")
    running.send(payload_of(render(frame_id=0, background=True)))
    running.grasps.next(where=lambda m: m["frame_id"] == 0)

    running.send(payload_of(render([SMALL_BOX, TALL_BOX], frame_id=1)))
    message = running.grasps.next(where=lambda m: m["frame_id"] == 1)
    time.sleep(0.5)  # an execution result would follow its grasp message at once

    assert len(message["poses"]) == 2
    assert running.executions.drain() == []
