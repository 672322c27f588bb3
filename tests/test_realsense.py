"""input: realsense without a camera: synthetic frames recorded through the SDK's software device,
played back by the daemon (real Zenoh on loopback); a missing camera or recording is one line and
the daemon goes on, retrying."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO
from grasp_daemon.hookspecs import hookimpl
from synthetic import SMALL_BOX, TALL_BOX, WIDE_BOX, render

BOXES = (SMALL_BOX, TALL_BOX, WIDE_BOX)
EMPTY_FRAMES = 3  # the SDK's playback skips the first recorded frame; background_frames: 2 of these
OBJECT_FRAMES = 3


def scene_frames():
    return ([render(frame_id=i, background=True) for i in range(EMPTY_FRAMES)]
            + [render(list(BOXES), frame_id=EMPTY_FRAMES + i) for i in range(OBJECT_FRAMES)])


def realsense_config(camera_to_base, **settings) -> dict:
    return {"input": "realsense", "realsense": {"camera_to_base": camera_to_base, "background_frames": 2, **settings}}


def assert_poses_on_the_graspable_boxes(message) -> None:
    poses = message["poses"]
    assert len(poses) == 2, poses  # the wide box cannot be grasped by an 8 cm gripper
    for box in (SMALL_BOX, TALL_BOX):
        on_box = [p for p in poses if box.contains(np.array([p["position"]]), tolerance=0.01)[0]]
        assert len(on_box) == 1, f"expected one pose on the box at {box.center_xy}: {poses}"
        position = np.array(on_box[0]["position"])
        assert np.linalg.norm(position[:2] - box.center[:2]) < 0.03
        assert abs(position[2] - box.center[2]) < box.size[2] / 2 + 0.01


@pytest.fixture
def recording(tmp_path):
    from realsense_recording import record

    frames = scene_frames()
    return record(tmp_path / "table.db3", frames), frames


@pytest.mark.realsense
def test_recording_played_by_the_daemon_gives_poses_on_the_boxes(start_daemon, recording):
    path, frames = recording
    camera_to_base = frames[0].header.camera_to_base
    running = start_daemon(**realsense_config(camera_to_base, playback={"file": str(path), "repeat": True,
                                                                        "real_time": False}))
    # The first pass may be answered before our subscribers are matched; repeat plays it again.
    message = running.grasps.next(timeout=30, where=lambda m: m["poses"])
    assert_poses_on_the_graspable_boxes(message)
    # Stamps and intrinsics come from the recording (depth in 0.1 mm units: the scale is read, not assumed).
    recorded = {f.header.stamp_ns // 1_000_000 for f in frames}
    assert message["stamp_ns"] // 1_000_000 in recorded or (message["stamp_ns"] + 1_000_000) // 1_000_000 in recorded
    status = running.status.next(where=lambda s: s["frames_processed"] >= EMPTY_FRAMES + OBJECT_FRAMES)
    assert status["errors"] == 0


class Frames:
    """The header of every frame the daemon processed."""

    def __init__(self):
        self.headers = []

    @hookimpl
    def grasp_daemon_frame_processed(self, result):
        self.headers.append(result.frame.header)


@pytest.mark.realsense
def test_post_processing_filters_run_and_the_poses_stay_on_the_boxes(start_daemon, recording):
    """Colour aligned to the decimated depth: half-size frames in the decimated stream's intrinsics."""
    path, frames = recording
    filters = {"decimation": {"magnitude": 2}, "spatial": {}, "temporal": {}, "hole_filling": {"mode": 1}}
    seen = Frames()
    running = start_daemon((seen,), **realsense_config(frames[0].header.camera_to_base, post_processing=filters,
                                                       align_to_color=False,
                                                       playback={"file": str(path), "repeat": True, "real_time": False}))
    assert_poses_on_the_graspable_boxes(running.grasps.next(timeout=30, where=lambda m: m["poses"]))
    header, full = seen.headers[-1], frames[0].header
    assert (header.width, header.height) == (full.width // 2, full.height // 2)
    assert header.intrinsics.fx == pytest.approx(full.intrinsics.fx / 2, rel=0.01)


@pytest.mark.realsense
def test_the_sdk_filters_are_chained_in_the_sdk_order_with_their_options():
    import pyrealsense2 as rs

    from grasp_daemon.cameras.realsense import PostProcessingSettings, depth_filters

    settings = PostProcessingSettings.model_validate({
        "decimation": {"magnitude": 3}, "spatial": {"smooth_alpha": 0.3, "holes_fill": 2},
        "temporal": {"persistence": 5}, "hole_filling": {"mode": 2}})
    chain = depth_filters(rs, settings)
    assert [type(block).__name__ for block in chain] == [
        "decimation_filter", "disparity_transform", "spatial_filter", "temporal_filter", "disparity_transform",
        "hole_filling_filter"]
    assert chain[0].get_option(rs.option.filter_magnitude) == 3
    assert chain[2].get_option(rs.option.filter_smooth_alpha) == pytest.approx(0.3)
    assert chain[2].get_option(rs.option.holes_fill) == 2
    assert chain[3].get_option(rs.option.holes_fill) == 5
    assert chain[5].get_option(rs.option.holes_fill) == 2
    assert depth_filters(rs, PostProcessingSettings()) == []


class Reports:
    """Every ErrorReport the daemon makes (the same it publishes on its errors key)."""

    def __init__(self):
        self.reports = []

    @hookimpl
    def grasp_daemon_error(self, report):
        self.reports.append(report)


def _one_line_and_alive(running, caplog, reports, *names) -> str:
    """The problem is in the status while it lasts, reported once (one log line, one error) however
    often it is retried, and the daemon goes on publishing its status."""
    status = running.status.next(timeout=10, where=lambda s: s["input_problem"])
    problem = status["input_problem"]
    for name in names:
        assert name in problem, problem
    time.sleep(1.2)  # several retries (retry_period_s 0.2): none is reported again
    lines = [r.getMessage() for r in caplog.records if r.name.startswith("grasp_daemon") and r.levelname == "WARNING"]
    assert len(lines) == 1, lines
    assert "\n" not in lines[0] and lines[0].startswith("input_unavailable: ") and problem in lines[0]
    status = running.status.next(timeout=5)
    assert status["state"] == "ok" and status["errors"] == 1 and status["input_problem"] == problem
    assert [(r.kind, r.stage, r.frame_id) for r in reports.reports] == [("input_unavailable", "realsense input", None)]
    assert problem in reports.reports[0].message
    assert running.daemon._camera._thread.is_alive()
    return problem


@pytest.mark.realsense
def test_missing_recording_is_one_line_retried_and_played_once_it_appears(start_daemon, tmp_path, caplog):
    from realsense_recording import record

    path = tmp_path / "later.db3"
    frames = scene_frames()
    with caplog.at_level("WARNING", logger="grasp_daemon"):
        reports = Reports()
        running = start_daemon((reports,), **realsense_config(frames[0].header.camera_to_base, retry_period_s=0.2,
                                                  playback={"file": str(path), "repeat": True, "real_time": False}))
        problem = _one_line_and_alive(running, caplog, reports, str(path))
    assert "no such file" in problem
    record(tmp_path / "writing.db3", frames).rename(path)
    assert_poses_on_the_graspable_boxes(running.grasps.next(timeout=30, where=lambda m: m["poses"]))
    assert running.status.next(where=lambda s: s["frames_processed"] > 0)["input_problem"] is None
    assert len(reports.reports) == 1


@pytest.mark.realsense
def test_bad_recording_is_one_line_naming_the_file(start_daemon, tmp_path, caplog):
    path = tmp_path / "broken.bag"
    path.write_bytes(b"not a bag at all")
    with caplog.at_level("WARNING", logger="grasp_daemon"):
        reports = Reports()
        running = start_daemon((reports,), **realsense_config(render().header.camera_to_base, retry_period_s=0.2,
                                                  playback={"file": str(path)}))
        problem = _one_line_and_alive(running, caplog, reports, str(path))
    assert "not a readable RealSense recording" in problem


@pytest.mark.realsense
def test_missing_camera_is_one_line_naming_the_serial(start_daemon, caplog):
    import pyrealsense2 as rs

    if len(rs.context().query_devices()) > 0:
        pytest.skip("a RealSense device is connected here")
    with caplog.at_level("WARNING", logger="grasp_daemon"):
        reports = Reports()
        running = start_daemon((reports,), **realsense_config(render().header.camera_to_base, serial="123456789012",
                                                  retry_period_s=0.2))
        problem = _one_line_and_alive(running, caplog, reports, "123456789012")
    assert "no RealSense device connected" in problem


def test_config_checks_and_the_missing_extra_message(tmp_path):
    """Without pyrealsense2 the core imports, and input: realsense names the extra (one line)."""
    code = f"""
import sys
sys.modules["pyrealsense2"] = None  # importing it raises ImportError
import importlib.util
importlib.util.find_spec = lambda name, *a, _real=importlib.util.find_spec: None if name == "pyrealsense2" else _real(name, *a)
import grasp_daemon.cli, grasp_daemon.daemon, grasp_daemon.cameras.realsense
from grasp_daemon.config import DaemonConfig
try:
    DaemonConfig.model_validate({{"input": "realsense", "realsense": {{"camera_to_base": {np.eye(4).tolist()!r}}}}})
except Exception as exc:
    print(str(exc).splitlines()[1:3])
"""
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "pyrealsense2, which is not installed: pip install 'grasp-daemon[realsense]'" in run.stdout


def test_realsense_settings_are_checked():
    from pydantic import ValidationError

    from grasp_daemon.config import DaemonConfig

    with pytest.raises(ValidationError, match="needs realsense.camera_to_base"):
        DaemonConfig.model_validate({"input": "realsense"})
    with pytest.raises(ValidationError, match="serial"):
        DaemonConfig.model_validate({"realsense": {"serial": "1", "playback": {"file": "x.bag"}}})
    assert DaemonConfig.model_validate({"realsense": {"serial": 123456789012}}).realsense.serial == "123456789012"
    with pytest.raises(ValidationError, match="magnitude"):
        DaemonConfig.model_validate({"realsense": {"post_processing": {"decimation": {"magnitude": 9}}}})
    with pytest.raises(ValidationError, match="extra"):
        DaemonConfig.model_validate({"realsense": {"post_processing": {"median": {}}}})
