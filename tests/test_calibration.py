"""Hand-eye calibration: the solver on exact transforms, the command on images, bad input, the simulator check."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from conftest import DEFAULT_CONFIG
from grasp_daemon.calibration.board import BoardError, BoardSpec, camera_matrix
from grasp_daemon.calibration.hand_eye import CalibrationError, invert, solve_hand_eye, transform_difference
from grasp_daemon.calibration.inputs import write_camera_to_base
from grasp_daemon.cli import main
from grasp_daemon.config import load_config

BOARD = BoardSpec(7, 5, 0.04, 0.03, "DICT_5X5_100")


def transform(rotvec, translation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:3, 3] = translation
    return out


def robot_poses(count: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [transform(rng.normal(0, 0.4, 3), [0.5, 0.0, 0.9] + rng.normal(0, 0.1, 3)) for _ in range(count)]


CAMERA_IN_GRIPPER = transform([0.1, -0.2, 1.5], [0.05, -0.02, 0.08])
BOARD_IN_BASE = transform([3.0, 0.1, 0.2], [0.6, 0.05, 0.63])
CAMERA_IN_BASE = transform([2.6, 0.2, -0.1], [0.35, 0.0, 1.3])
BOARD_IN_GRIPPER = transform([0.2, 0.1, 0.3], [0.0, 0.02, 0.12])


def exact_views(mount: str, poses: list[np.ndarray]) -> list[np.ndarray]:
    """camera_T_board of every pose, exactly: in-hand A X B = Y, to-hand A⁻¹ X B = Y."""
    if mount == "in-hand":
        return [invert(CAMERA_IN_GRIPPER) @ invert(a) @ BOARD_IN_BASE for a in poses]
    return [invert(CAMERA_IN_BASE) @ a @ BOARD_IN_GRIPPER for a in poses]


@pytest.mark.parametrize("mount, truth", [("in-hand", CAMERA_IN_GRIPPER), ("to-hand", CAMERA_IN_BASE)])
def test_exact_transforms_are_recovered_and_a_corrupted_pose_stands_out(mount, truth):
    poses = robot_poses(10)
    solution = solve_hand_eye(mount, poses, exact_views(mount, poses))
    translation, rotation = transform_difference(solution.camera_transform, truth)
    assert translation < 1e-6 and np.radians(rotation) < 1e-6
    assert solution.rms_translation_mm < 1e-6 and solution.rms_rotation_deg < 1e-6
    if mount == "to-hand":
        assert np.allclose(solution.camera_to_base(), truth, atol=1e-6)
    else:
        assert np.allclose(solution.camera_to_base(poses[3]), poses[3] @ truth, atol=1e-6)

    corrupted = list(poses)
    corrupted[4] = poses[4] @ transform(np.radians([1.0, 0.0, 0.0]), [0.005, 0.0, 0.0])  # 5 mm, 1° off
    views = exact_views(mount, poses)
    bad = solve_hand_eye(mount, corrupted, views)
    assert bad.rms_translation_mm > 1.0 and bad.rms_rotation_deg > 0.1
    worst = max(bad.residuals, key=lambda r: r.rotation_deg)
    assert worst.view == "view 4"


def test_solver_refuses_bad_input():
    poses = robot_poses(6)
    views = exact_views("in-hand", poses)
    with pytest.raises(CalibrationError, match="6 robot poses but 5 board views"):
        solve_hand_eye("in-hand", poses, views[:5])
    with pytest.raises(CalibrationError, match="2 usable views.*at least 3"):
        solve_hand_eye("in-hand", poses[:2], views[:2])
    turning_about_z = [transform([0, 0, angle], [0.5, 0.1 * angle, 0.9]) for angle in np.linspace(0, 1.2, 6)]
    with pytest.raises(CalibrationError, match="two different axes"):
        solve_hand_eye("in-hand", turning_about_z, exact_views("in-hand", turning_about_z))
    reflected = [p.copy() for p in poses]
    reflected[2][:3, 0] *= -1
    with pytest.raises(CalibrationError, match="robot pose of view 2: the rotation part is not a rotation"):
        solve_hand_eye("in-hand", reflected, views)
    with pytest.raises(BoardError, match="marker"):
        BoardSpec.parse("7x5,0.03,0.04")
    with pytest.raises(BoardError, match="expected SQUARES_X"):
        BoardSpec.parse("7,5,0.03")


# -- the command on image files (board images warped by OpenCV: no simulator) --------------

K = camera_matrix(900.0, 900.0, 640.0, 360.0)
PIXELS_PER_SQUARE = 120
MARGIN = 0.5


def board_photo(camera_T_board: np.ndarray) -> np.ndarray:
    """The printed board as a pinhole camera sees it (a homography of its image), on grey."""
    printed = BOARD.image(PIXELS_PER_SQUARE, MARGIN)
    metres_per_pixel = BOARD.square_m / PIXELS_PER_SQUARE
    margin = MARGIN * BOARD.square_m
    # board-image pixel (centre of pixel) -> board metres
    pixel_to_board = np.array([[metres_per_pixel, 0, -margin + metres_per_pixel / 2],
                               [0, metres_per_pixel, -margin + metres_per_pixel / 2], [0, 0, 1]])
    rotation, translation = camera_T_board[:3, :3], camera_T_board[:3, 3]
    homography = K @ np.column_stack([rotation[:, 0], rotation[:, 1], translation]) @ pixel_to_board
    photo = cv2.warpPerspective(printed, homography, (1280, 720), flags=cv2.INTER_LINEAR, borderValue=90)
    return cv2.cvtColor(photo, cv2.COLOR_GRAY2BGR)


def to_hand_cell(tmp_path: Path, views: int = 10, blank: int | None = None) -> tuple[Path, Path, Path]:
    """Robot poses (board in the gripper), images of a fixed camera and intrinsics, written as a real cell's."""
    rng = np.random.default_rng(3)
    centre = transform([0, 0, 0], [BOARD.size_m[0] / 2, BOARD.size_m[1] / 2, 0])
    poses, images = [], tmp_path / "images"
    images.mkdir()
    for index in range(views):
        axis = np.append(rng.normal(size=2), 0.0)
        tilt = axis / np.linalg.norm(axis) * np.radians(rng.uniform(15, 35)) + [0, 0, rng.uniform(-0.6, 0.6)]
        camera_T_board = transform(tilt, [rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03), rng.uniform(0.5, 0.65)]) \
            @ invert(centre)
        poses.append((CAMERA_IN_BASE @ camera_T_board @ invert(BOARD_IN_GRIPPER)).tolist())
        photo = np.full((720, 1280, 3), 90, np.uint8) if index == blank else board_photo(camera_T_board)
        cv2.imwrite(str(images / f"pose_{index:02d}.png"), photo)
    poses_path = tmp_path / "poses.yaml"
    poses_path.write_text(yaml.safe_dump(poses))
    intrinsics = tmp_path / "intrinsics.json"
    intrinsics.write_text(json.dumps({"intrinsics": {"fx": 900.0, "fy": 900.0, "cx": 640.0, "cy": 360.0}}))
    return poses_path, images, intrinsics


def run(*args: str):
    return CliRunner().invoke(main, ["calibrate", *args])


def test_command_calibrates_from_files_and_writes_the_config(tmp_path):
    poses, images, intrinsics = to_hand_cell(tmp_path)
    config = tmp_path / "daemon.yaml"
    config.write_text(DEFAULT_CONFIG.read_text())
    result = run("--mount", "to-hand", "--robot-poses", str(poses), "--images", str(images), "--intrinsics",
                 str(intrinsics), "--board", str(BOARD), "--write-config", str(config), "--json", str(tmp_path / "out.json"))
    assert result.exit_code == 0, result.output
    assert "pose_09.png" in result.output and "residual RMS" in result.output
    report = json.loads((tmp_path / "out.json").read_text())
    assert len(report["solution"]["residuals"]) == 10
    told = np.asarray(load_config(config).ros2_input.camera_to_base)
    translation, rotation = transform_difference(told, CAMERA_IN_BASE)
    assert translation < 0.002 and rotation < 0.3
    # one line of the config changed, its comment kept
    old, new = DEFAULT_CONFIG.read_text().splitlines(), config.read_text().splitlines()
    changed = [(a, b) for a, b in zip(old, new) if a != b]
    assert len(old) == len(new) and len(changed) == 1
    assert changed[0][1].lstrip().startswith("camera_to_base: [[") and "# 4x4 row-major" in changed[0][1]


def test_command_names_the_image_without_the_board_and_the_count_mismatch(tmp_path):
    poses, images, intrinsics = to_hand_cell(tmp_path, views=5, blank=2)
    common = ["--mount", "to-hand", "--robot-poses", str(poses), "--intrinsics", str(intrinsics), "--board", str(BOARD)]
    result = run(*common, "--images", str(images))
    assert result.exit_code != 0 and "pose_02.png: board 7x5,0.04,0.03,DICT_5X5_100 not found" in result.output
    skipped = run(*common, "--images", str(images), "--skip-missing")
    assert skipped.exit_code == 0, skipped.output
    assert "skipped" in skipped.output and "pose_02.png" not in skipped.output.split("skipped")[1].split("\n", 1)[1]
    (images / "pose_04.png").unlink()
    mismatch = run(*common, "--images", str(images))
    assert mismatch.exit_code != 0 and f"5 robot poses in {poses} but 4 images in {images}" in mismatch.output
    for name in ("pose_01.png", "pose_03.png"):
        (images / name).unlink()
    poses.write_text(yaml.safe_dump(yaml.safe_load(poses.read_text())[:2]))
    too_few = run(*common, "--images", str(images), "--skip-missing")
    assert too_few.exit_code != 0 and "1 usable views of 2" in too_few.output
    assert "missing --images" in run("--mount", "to-hand", "--robot-poses", str(poses)).output
    assert "in-hand, camera_to_base changes" in run(*common, "--images", str(images), "--mount", "in-hand",
                                                     "--write-config", str(poses)).output


def test_write_config_adds_or_replaces_camera_to_base(tmp_path):
    matrix = CAMERA_IN_BASE
    plain = tmp_path / "plain.yaml"
    plain.write_text("# mine\ndetector: pca\n")
    write_camera_to_base(plain, matrix)
    assert plain.read_text().startswith("# mine\ndetector: pca\n")
    assert np.allclose(yaml.safe_load(plain.read_text())["ros2_input"]["camera_to_base"], matrix)
    block = tmp_path / "block.yaml"
    block.write_text("ros2_input:\n  color_topic: /c\n  camera_to_base:\n  - [1, 0, 0, 0]\n  - [0, 1, 0, 0]\n"
                     "  - [0, 0, 1, 0]\n  - [0, 0, 0, 1]\n  background_frames: 3\nmax_poses: 4\n")
    write_camera_to_base(block, matrix)
    data = yaml.safe_load(block.read_text())
    assert np.allclose(data["ros2_input"]["camera_to_base"], matrix)
    assert data["ros2_input"]["background_frames"] == 3 and data["max_poses"] == 4 and data["ros2_input"]["color_topic"] == "/c"


# -- the simulator check -------------------------------------------------------------------


@pytest.mark.sim
@pytest.mark.parametrize("mount", ["to-hand", "in-hand"])
def test_simulator_calibration_recovers_the_true_camera(tmp_path, mount):
    out = tmp_path / "sim.json"
    result = run("--sim", "--views", "12", "--mount", mount, "--json", str(out))
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert report["translation_error_m"] < 0.002 and report["rotation_error_deg"] < 0.3
    assert len(report["solution"]["residuals"]) == 12 and report["resolution"] == [1280, 720]
    again = tmp_path / "again.json"
    assert run("--sim", "--views", "12", "--mount", mount, "--json", str(again)).exit_code == 0
    assert json.loads(again.read_text()) == report  # seeded: the same views, the same answer
