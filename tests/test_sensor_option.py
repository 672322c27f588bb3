"""``--sensor NAME`` on the commands that render frames: benchmark, sim-camera, dataset generate, demo.

Real PyBullet scenes, small cameras; the benchmark runs are one ``isolated`` scene each.
"""

from __future__ import annotations

import json
import queue
import shlex
import threading

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

import frame_plugins
from conftest import free_port
from grasp_daemon.cli import SENSOR_NAMES, main
from grasp_daemon.config import ZenohSettings
from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.benchmark import BenchmarkReport, comparison_markdown, format_table, with_ceiling
from grasp_daemon.sim.camera import run_sim_camera
from grasp_daemon.sim.cell_error import CellError
from grasp_daemon.sim.dataset import INDEX_FILE, read_dataset_record
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene
from grasp_daemon.sim.sensors import SENSORS, KinectSpec, frame_rng
from grasp_daemon.transport import open_session

pytestmark = pytest.mark.sim
SMALL_CAMERA = CameraSpec(width=160, height=120)


def cli(*args: str):
    return CliRunner().invoke(main, ["--log-level", "warning", *args])


@pytest.mark.parametrize("command", [["benchmark"], ["sim-camera"], ["dataset", "generate"], ["demo"],
                                     ["evaluate", "segmentation"]])
def test_every_rendering_command_takes_the_sensor_option(command):
    run = cli(*command, "--help")
    assert run.exit_code == 0 and "--sensor [ideal|kinect|stereo]" in run.output and "[default: ideal]" in run.output
    assert SENSOR_NAMES == tuple(SENSORS)
    refused = cli(*command, "--sensor", "lidar")
    assert refused.exit_code == 2 and "'lidar' is not one of 'ideal', 'kinect', 'stereo'" in refused.output


def benchmark_frames(tmp_path, *options: str) -> tuple[BenchmarkReport, dict, list[np.ndarray]]:
    """The report, its JSON and the depth of every frame the daemon saw of one isolated scene."""
    out = tmp_path / f"report{len(list(tmp_path.iterdir()))}.json"
    frame_plugins.DEPTHS.clear()
    run = cli("benchmark", "--detector", "depth_keeper", "--plugin", "frame_plugins", "--scenario", "isolated",
              "--scenes", "1", "--seed", "5", "--workers", "1", "--json", str(out), *options)
    assert run.exit_code == 0, run.output
    return BenchmarkReport.model_validate_json(out.read_text()), json.loads(out.read_text()), list(frame_plugins.DEPTHS)


def test_benchmark_frames_go_through_the_sensor_and_the_report_names_it(tmp_path):
    ideal, ideal_json, ideal_depths = benchmark_frames(tmp_path)
    stereo, stereo_json, stereo_depths = benchmark_frames(tmp_path, "--sensor", "stereo")
    assert (ideal_json["sensor"], stereo_json["sensor"]) == ("ideal", "stereo")
    assert ideal_depths and stereo_depths
    # Ideal depth is measured everywhere (the table fills the view); stereo leaves its left band and the
    # shadows beside the object unmatched, at the command's 320 x 240.
    assert all(depth.shape == (240, 320) and (depth == 0).sum() == 0 for depth in ideal_depths)
    for depth in stereo_depths:
        assert depth.shape == (240, 320) and 0.02 < np.mean(depth == 0) < 0.25
        assert (depth[:, :10] == 0).all()  # the columns the right imager cannot see (f·B/z ≈ 16 px here)
    assert next(line for line in format_table(stereo).splitlines() if line.startswith("sensor")).split() == ["sensor", "stereo"]
    table = comparison_markdown([ideal, stereo])
    assert "| isolated | `depth_keeper` |" in table and "| isolated | `depth_keeper` (stereo sensor) |" in table

    # The same seeds give the same frames; with a cell error too, which changes only what the frames tell.
    again, _, again_depths = benchmark_frames(tmp_path, "--sensor", "stereo", "--calibration-error", "0.5,0.1")
    assert np.array_equal(again_depths[0], stereo_depths[0])
    assert again.sensor == "stereo" and again.calibration_error == CellError(translation_mm=0.5, rotation_deg=0.1)
    assert "(stereo sensor; 0.5 mm, 0.1°)" in comparison_markdown([again])

    # One ceiling whatever the sensor: the placed objects are the same physics.
    assert [obj.name for obj in stereo.placed] == [obj.name for obj in ideal.placed]
    search = {obj.scene_seed: {obj.name: True} for obj in ideal.placed}
    joined = with_ceiling([ideal.model_copy(update={"ceiling_search": search}), stereo])
    assert joined[0].graspable_rate == joined[1].graspable_rate == 1.0


def sim_camera_frames(spec: SceneSpec, **camera_options) -> list:
    """The background frame and one scene frame the simulated camera publishes (float depth, unquantised),
    ``camera_options`` passed on to ``run_sim_camera`` (``sensor``, ``cell_error``)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    received: queue.SimpleQueue = queue.SimpleQueue()
    listener = open_session(ZenohSettings(mode="peer", listen=[endpoint]))
    try:
        listener.declare_subscriber("test/rgbd", received.put)
        camera = threading.Thread(target=run_sim_camera, kwargs=dict(
            zenoh_settings=ZenohSettings(mode="peer", connect=[endpoint]), key="test/rgbd", spec=spec, frames=1,
            rate_hz=20.0, background_frames=1, wait_for_subscriber_s=10.0, depth_encoding="32FC1", **camera_options))
        camera.start()
        frames = [decode_frame(received.get(timeout=20).payload.to_bytes()) for _ in range(2)]
        camera.join(timeout=10)
    finally:
        listener.close()
    return frames


def test_sim_camera_frames_through_kinect_are_its_seeded_renders_and_ideal_ones_the_exact_render():
    spec = SceneSpec.from_object_spec("random:0-399", 2, 4, camera=SMALL_CAMERA)
    with TabletopScene(spec) as scene:
        exact, exact_background = scene.render(), scene.render_background()
        kinect = scene.render(KinectSpec(), frame_rng(spec.seed, 1))
        kinect_background = scene.render_background(KinectSpec(), frame_rng(spec.seed, 0))
    background, frame = sim_camera_frames(spec, sensor="kinect")
    np.testing.assert_array_equal(frame.depth, kinect.depth)
    np.testing.assert_array_equal(background.depth, kinect_background.depth)
    missing = frame.depth == 0
    assert 0 < missing.sum() < 0.1 * missing.size and not np.array_equal(frame.depth, exact.depth)
    assert np.median(np.abs(frame.depth - exact.depth)[~missing]) < 0.005  # noise of millimetres, not another scene
    ideal_background, ideal_frame = sim_camera_frames(spec, sensor="ideal")
    np.testing.assert_array_equal(ideal_frame.depth, exact.depth)
    np.testing.assert_array_equal(ideal_frame.color, exact.color)
    np.testing.assert_array_equal(ideal_background.depth, exact_background.depth)


def test_a_dataset_through_kinect_differs_from_ideal_and_records_the_sensor(tmp_path):
    def generate(sensor: str):
        out = tmp_path / sensor
        run = cli("dataset", "generate", "--objects", "random:0-399", "--scenes", "1", "--seed", "3", "--grasps-per-object",
                  "2", "--width", "160", "--height", "120", "--out", str(out), "--sensor", sensor)
        assert run.exit_code == 0, run.output
        index = json.loads((out / INDEX_FILE).read_text())
        depth = cv2.imread(str(out / "00" / "pcd0000d.tiff"), cv2.IMREAD_UNCHANGED)
        return out, index, depth

    ideal_out, ideal_index, ideal_depth = generate("ideal")
    kinect_out, kinect_index, kinect_depth = generate("kinect")
    assert (ideal_index["spec"]["sensor"], kinect_index["spec"]["sensor"]) == ("ideal", "kinect")
    assert (ideal_depth == 0).sum() == 0 and 0 < (kinect_depth == 0).sum() < 0.1 * kinect_depth.size
    valid = kinect_depth > 0
    assert 0 < np.median(np.abs(kinect_depth - ideal_depth)[valid]) < 0.005
    command = shlex.split(read_dataset_record(kinect_out).command)
    assert command[command.index("--sensor") + 1] == "kinect"
    assert "--sensor" not in shlex.split(read_dataset_record(ideal_out).command)


def test_the_segmentation_judge_sees_the_sensors_frames_and_says_so(tmp_path):
    reports = {}
    for sensor in ("ideal", "stereo"):
        out = tmp_path / f"{sensor}.json"
        run = cli("evaluate", "segmentation", "--segmenter", "convexity", "--scenario", "clutter", "--scenes", "1",
                  "--width", "320", "--height", "240", "--sensor", sensor, "--json", str(out))
        assert run.exit_code == 0, run.output
        assert f"{sensor} sensor" in run.output
        reports[sensor] = json.loads(out.read_text())
    assert (reports["ideal"]["sensor"], reports["stereo"]["sensor"]) == ("ideal", "stereo")
    # The same scene, its objects judged against the same true masks, seen through another sensor.
    ideal, stereo = (reports[name]["segmenters"][0] for name in ("ideal", "stereo"))
    assert ideal["objects"] == stereo["objects"] > 0
