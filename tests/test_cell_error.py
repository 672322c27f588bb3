"""An imperfect cell: the daemon is told a camera calibration off the one the simulator renders and executes in.

Real PyBullet scenes, small cameras; the benchmark runs are two ``isolated`` scenes each.
"""

from __future__ import annotations

import json
import math
import shlex

import numpy as np
import pytest
from click.testing import CliRunner

from grasp_daemon.cli import main
from grasp_daemon.sim.benchmark import BenchmarkReport, comparison_markdown, format_table, with_ceiling
from grasp_daemon.sim.cell_error import CellError, as_told
from grasp_daemon.sim.dataset import GRASPS_FOLDER, DatasetSpec, generate, read_dataset_record
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene
from test_sensor_option import sim_camera_frames

SMALL_CAMERA = CameraSpec(width=160, height=120)


def cli(*args: str):
    return CliRunner().invoke(main, ["--log-level", "warning", *args])


@pytest.fixture(scope="module")
def rendering():
    with TabletopScene(SceneSpec.from_object_spec("random:0-399", 1, 11, camera=SMALL_CAMERA)) as scene:
        return scene.render()


def rotation_angle_deg(rotation: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))


def test_the_told_camera_is_exactly_t_mm_and_r_degrees_from_the_true_one(rendering):
    told = CellError(translation_mm=3, rotation_deg=0.5, focal_percent=2).told(rendering, 11)
    true, wrong = rendering.camera_to_base, told.camera_to_base
    # The camera moved by T mm (to PyBullet's float32 view matrix, a micrometre's thousandth) and turned by R degrees.
    assert np.linalg.norm(wrong[:3, 3] - true[:3, 3]) * 1000 == pytest.approx(3.0, abs=1e-5)
    assert rotation_angle_deg((np.linalg.inv(true) @ wrong)[:3, :3]) == pytest.approx(0.5, abs=1e-9)
    scale = told.intrinsics.fx / rendering.intrinsics.fx
    assert scale == pytest.approx(1.02) or scale == pytest.approx(0.98)
    assert told.intrinsics.fy / rendering.intrinsics.fy == pytest.approx(scale)
    assert (told.intrinsics.cx, told.intrinsics.cy) == (rendering.intrinsics.cx, rendering.intrinsics.cy)
    # The images are the true camera's: only what the daemon is told changes.
    assert told.depth is rendering.depth and told.labels is rendering.labels and told.color is rendering.color


def test_a_scene_seed_draws_one_error_and_another_seed_another_direction(rendering):
    error = CellError(translation_mm=5, rotation_deg=1)
    shift = lambda seed: error.told(rendering, seed).camera_to_base[:3, 3] - rendering.camera_to_base[:3, 3]
    np.testing.assert_array_equal(error.told(rendering, 11).camera_to_base, error.told(rendering, 11).camera_to_base)
    assert not np.allclose(shift(11), shift(12), atol=1e-4)
    # Another magnitude on the same scene is the same mistake, larger.
    smaller = CellError(translation_mm=2.5, rotation_deg=1).told(rendering, 11).camera_to_base[:3, 3] - rendering.camera_to_base[:3, 3]
    np.testing.assert_allclose(smaller, shift(11) / 2, atol=1e-12)
    assert as_told(rendering, None, 11) is rendering


@pytest.mark.parametrize(("args", "problem"), [
    (["--calibration-error", "3,x"], "R_DEG 'x' is not a number"),
    (["--calibration-error", "3"], "expected T_MM,R_DEG"),
    (["--calibration-error", "-1,0.5"], "T_MM must be a finite number >= 0"),
    (["--intrinsics-error", "-2"], "PERCENT must be at least 0"),
    (["--pose-uncertainty", "3"], "expected T_MM,R_DEG"),
    (["--pose-uncertainty", "80,0.5"], "translation_m"),
])
def test_a_bad_cell_error_is_refused_naming_the_option(args, problem):
    run = cli("benchmark", "--detector", "pca", "--scenes", "1", *args)
    assert run.exit_code == 2, run.output
    assert args[0] in run.output and problem in run.output


def benchmark_report(tmp_path, *options: str) -> BenchmarkReport:
    out = tmp_path / f"report{len(list(tmp_path.iterdir()))}.json"
    run = cli("benchmark", "--detector", "pca", "--scenario", "isolated", "--scenes", "2", "--seed", "5", "--workers", "1",
              "--json", str(out), *options)
    assert run.exit_code == 0, run.output
    return BenchmarkReport.model_validate_json(out.read_text())


def test_a_large_calibration_error_costs_lifts_and_the_report_records_it(tmp_path):
    told_truth = benchmark_report(tmp_path)
    miscalibrated = benchmark_report(tmp_path, "--calibration-error", "20,5")
    assert (told_truth.successes, told_truth.failures.get("collision_on_approach", 0)) == (2, 0)
    assert (miscalibrated.successes, miscalibrated.failures.get("collision_on_approach", 0)) == (0, 2)
    assert told_truth.calibration_error is None
    assert json.loads(miscalibrated.model_dump_json())["calibration_error"] == {
        "translation_mm": 20.0, "rotation_deg": 5.0, "focal_percent": 0.0}
    row = next(line for line in format_table(miscalibrated).splitlines() if line.startswith("calibration error"))
    assert row.endswith("20 mm, 5° (told vs true, direction drawn per scene)")
    table = comparison_markdown([told_truth, miscalibrated])
    assert "| isolated | `pca` |" in table and "| isolated | `pca` (20 mm, 5°) |" in table

    # Same scenes, another cell error: one ceiling.  The miscalibrated run's search found nothing;
    # the perfect cell's first-attempt lifts as placed prove both objects graspable for it too.
    search = {obj.scene_seed: {obj.name: False} for obj in miscalibrated.placed}
    joined = with_ceiling([told_truth, miscalibrated.model_copy(update={"ceiling_search": search})])
    assert joined[1].graspable_rate == 1.0 and joined[1].ceiling_misses == 2


def test_the_report_names_the_pose_uncertainty_the_daemon_was_configured_for(tmp_path):
    tolerant = benchmark_report(tmp_path, "--calibration-error", "3,0.5", "--pose-uncertainty", "3,0.5")
    assert tolerant.pose_uncertainty == (0.003, 0.5)
    assert benchmark_report(tmp_path).pose_uncertainty == (0.0, 0.0)
    assert "| isolated | `pca` (3 mm, 0.5°; pose_uncertainty 3 mm, 0.5°) |" in comparison_markdown([tolerant])


def test_sim_camera_headers_carry_the_told_calibration():
    spec = SceneSpec.from_object_spec("random:0-399", 1, 4, camera=SMALL_CAMERA)
    error = CellError(translation_mm=3, rotation_deg=0.5, focal_percent=1)
    with TabletopScene(spec) as scene:
        expected = error.told(scene.render(), spec.seed)
    frames = sim_camera_frames(spec, cell_error=error)
    for frame in frames:  # the background frame too: it is the same miscalibrated camera
        np.testing.assert_allclose(frame.camera_to_base, expected.camera_to_base, atol=1e-12)
        assert frame.header.intrinsics == expected.intrinsics


def test_a_dataset_records_the_told_calibration_and_its_command_asks_for_it(tmp_path):
    spec = DatasetSpec(objects="random:0-399", scenes=1, seed=3, grasps_per_object=2, width=160, height=120,
                       cell_error=CellError(translation_mm=3, rotation_deg=0.5))
    generate(spec, tmp_path / "ds")
    metadata = json.loads(next((tmp_path / "ds" / GRASPS_FOLDER).glob("*.json")).read_text())
    with TabletopScene(SceneSpec.from_object_spec("random:0-399", 1, metadata["scene_seed"], camera=SMALL_CAMERA)) as scene:
        rendering = scene.render()
    np.testing.assert_allclose(metadata["camera"]["camera_to_base"],
                               spec.cell_error.told(rendering, metadata["scene_seed"]).camera_to_base, atol=1e-12)
    command = shlex.split(read_dataset_record(tmp_path / "ds").command)
    assert command[command.index("--calibration-error") + 1] == "3.0,0.5"
