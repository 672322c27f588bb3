"""A real cell's calibration input: robot poses, images, intrinsics; and writing the result into a config."""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from grasp_daemon.calibration.board import BoardError, BoardPose, BoardSpec, camera_matrix, detect_board
from grasp_daemon.calibration.hand_eye import CalibrationError, HandEyeSolution, check_transform, solve_hand_eye

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _load_structured(path: Path, what: str) -> Any:
    try:
        text = path.read_text()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    try:
        return json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise CalibrationError(f"{path}: the {what} is not valid {'JSON' if path.suffix.lower() == '.json' else 'YAML'}: "
                               f"{str(exc).splitlines()[0]}") from None


def load_robot_poses(path: Path) -> tuple[list[np.ndarray], list[str | None]]:
    """``base_T_gripper`` per view: a list of 4x4 matrices, or of ``{image: NAME, base_T_gripper: 4x4}``
    (optionally under a top-level ``poses`` key).  Returns the poses and the image names (None: by order)."""
    data = _load_structured(path, "robot poses")
    if isinstance(data, dict) and "poses" in data:
        data = data["poses"]
    if not isinstance(data, list) or not data:
        raise CalibrationError(f"{path}: expected a list of base_T_gripper 4x4 matrices (one per image, in order)")
    poses, names = [], []
    for index, entry in enumerate(data):
        label = f"{path}: pose {index}"
        if isinstance(entry, dict):
            if "base_T_gripper" not in entry:
                raise CalibrationError(f"{label}: a mapping needs base_T_gripper (and optionally image)")
            names.append(None if entry.get("image") is None else str(entry["image"]))
            entry = entry["base_T_gripper"]
        else:
            names.append(None)
        poses.append(check_transform(entry, label))
    if any(names) and not all(names):
        raise CalibrationError(f"{path}: name the image of every pose or of none")
    return poses, names


def load_intrinsics(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The colour camera's matrix and distortion: ``fx, fy, cx, cy`` (optionally ``dist``), a frame header
    (its ``intrinsics``), or ``K``/``k`` (3x3 or 9 numbers, as CameraInfo) with ``D``/``d``."""
    data = _load_structured(path, "intrinsics")
    if isinstance(data, dict) and isinstance(data.get("intrinsics"), dict):
        data = {**data, **data["intrinsics"]}
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: expected a mapping with fx, fy, cx, cy (or K) and optionally dist")
    try:
        if all(key in data for key in ("fx", "fy", "cx", "cy")):
            K = camera_matrix(float(data["fx"]), float(data["fy"]), float(data["cx"]), float(data["cy"]))
        elif (matrix := data.get("K", data.get("k", data.get("camera_matrix")))) is not None:
            K = np.asarray(matrix, dtype=np.float64).reshape(3, 3)
        else:
            raise CalibrationError(f"{path}: no intrinsics: expected fx, fy, cx, cy or K (3x3)")
        dist = np.asarray(data.get("dist", data.get("D", data.get("d", data.get("distortion", [])))) or [0.0] * 5,
                          dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: intrinsics must be numbers (fx, fy, cx, cy or a 3x3 K)") from None
    if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.all(np.isfinite(K)):
        raise CalibrationError(f"{path}: focal lengths must be positive and finite")
    if dist.size not in (4, 5, 8, 12, 14):
        raise CalibrationError(f"{path}: {dist.size} distortion coefficients; OpenCV takes 4, 5, 8, 12 or 14")
    return K, dist


def list_images(directory: Path) -> list[Path]:
    if not directory.is_dir():
        raise CalibrationError(f"{directory}: not a directory of images")
    images = sorted(p for p in directory.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise CalibrationError(f"{directory}: no images ({', '.join(IMAGE_SUFFIXES)})")
    return images


def calibrate_from_files(mount: str, poses_path: Path, images_dir: Path, intrinsics_path: Path, board: BoardSpec,
                         skip_missing: bool = False, method: str = "best",
                         warn=lambda message: None) -> tuple[HandEyeSolution, dict[str, BoardPose]]:
    poses, names = load_robot_poses(poses_path)
    K, dist = load_intrinsics(intrinsics_path)
    images = list_images(images_dir)
    if names[0] is not None:
        by_name = {p.name: p for p in images}
        missing = [name for name in names if name not in by_name]
        if missing:
            raise CalibrationError(f"{poses_path}: names image {missing[0]!r}, which is not in {images_dir}")
        images = [by_name[name] for name in names]
    elif len(images) != len(poses):
        raise CalibrationError(f"{len(poses)} robot poses in {poses_path} but {len(images)} images in {images_dir}: "
                               "one robot pose per image, in the images' name order")
    used_poses, detections = [], {}
    for pose, image_path in zip(poses, images):
        image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
        if image is None:
            raise CalibrationError(f"{image_path}: not a readable image")
        try:
            detection = detect_board(image, board, K, dist, name=str(image_path))
        except BoardError as exc:
            if not skip_missing:
                raise CalibrationError(str(exc)) from None
            warn(f"skipped: {exc}")
            continue
        used_poses.append(pose)
        detections[image_path.name] = detection
    if len(detections) < 3:
        raise CalibrationError(f"{len(detections)} usable views of {len(images)} in {images_dir}; "
                               "hand-eye calibration needs at least 3 (12 or more for millimetres)")
    solution = solve_hand_eye(mount, used_poses, [d.camera_T_board for d in detections.values()], list(detections),
                              board_points=board.reference_points(), method=method)
    return solution, detections


# -- writing camera_to_base into a config --------------------------------------------------


def format_matrix(matrix: np.ndarray) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{value:.9g}" for value in row) + "]" for row in np.asarray(matrix)) + "]"


def _with_camera_to_base(text: str, matrix: np.ndarray) -> str:
    """``text`` with ``ros2_input.camera_to_base`` set, every other line (comments too) as it was."""
    value = format_matrix(matrix)
    lines = text.splitlines(keepends=True)
    header = next((i for i, line in enumerate(lines) if re.match(r"ros2_input:\s*(#.*)?$", line.rstrip("\n"))), None)
    if header is None:
        if any(re.match(r"ros2_input\s*:", line) for line in lines):
            raise CalibrationError("ros2_input is written in flow style ({...}); write it as a block to update it")
        tail = "" if not text or text.endswith("\n") else "\n"
        return f"{text}{tail}ros2_input:\n  camera_to_base: {value}\n"
    end = header + 1
    while end < len(lines) and (not lines[end].strip() or lines[end][0] in " \t" or lines[end].lstrip().startswith("#")):
        end += 1
    block = lines[header + 1:end]
    indents = [len(line) - len(line.lstrip()) for line in block if line.strip() and not line.lstrip().startswith("#")]
    indent = " " * (min(indents) if indents else 2)
    for offset, line in enumerate(block):
        match = re.match(rf"{indent}camera_to_base:(.*)$", line.rstrip("\n"))
        if match is None or (len(line) - len(line.lstrip())) != len(indent):
            continue
        comment = re.search(r"\s+(#.*)$", match.group(1))
        rest = match.group(1)
        start = header + 1 + offset
        stop = start + 1
        if not rest.split("#")[0].strip():  # a block value on the following lines
            while stop < end and (not lines[stop].strip() or len(lines[stop]) - len(lines[stop].lstrip()) > len(indent)
                                  or lines[stop].startswith(indent + "- ")):
                stop += 1
            while stop > start + 1 and not lines[stop - 1].strip():
                stop -= 1
        suffix = f"  {comment.group(1)}" if comment and "[" not in comment.group(1) else ""
        return "".join(lines[:start] + [f"{indent}camera_to_base: {value}{suffix}\n"] + lines[stop:])
    return "".join(lines[:header + 1] + [f"{indent}camera_to_base: {value}\n"] + lines[header + 1:])


def write_camera_to_base(path: Path, matrix: np.ndarray) -> None:
    """Set ``ros2_input.camera_to_base`` in the YAML config at ``path``, keeping everything else."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the config ({exc.strerror})") from None
    try:
        before = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(before, dict):
        raise CalibrationError(f"{path}: a config is a mapping at the top level")
    updated = _with_camera_to_base(text, matrix)
    after = yaml.safe_load(updated)
    expected = {**before, "ros2_input": {**(before.get("ros2_input") or {}),
                                         "camera_to_base": yaml.safe_load(format_matrix(matrix))}}
    if after != expected:  # the edit must change that one value and nothing else
        raise CalibrationError(f"{path}: could not update ros2_input.camera_to_base in place; set it by hand to "
                               f"{format_matrix(matrix)}")
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", delete=False) as handle:
        handle.write(updated)
    os.chmod(handle.name, path.stat().st_mode & 0o777)
    os.replace(handle.name, path)
