"""Hand-eye calibration from robot poses and board poses.

Two mounts, one equation.  With ``A_i`` the gripper in the base (``base_T_gripper``, from the arm)
and ``B_i`` the board in the camera (``camera_T_board``, from the image) at pose i:

* ``in-hand`` (the camera on the wrist, the board fixed in the cell): ``A_i X B_i = Y`` with
  ``X = gripper_T_camera`` and ``Y = base_T_board``;
* ``to-hand`` (the camera fixed in the cell, the board in the gripper): ``A_i⁻¹ X B_i = Y`` with
  ``X = base_T_camera`` and ``Y = gripper_T_board``.  This is the in-hand problem with the robot
  poses inverted, which is how ``cv2.calibrateHandEye`` is given it.

Every OpenCV method (Tsai, Park, Horaud, Andreff, Daniilidis) is solved; the one whose solution
the poses agree with best is refined by least squares over ``X`` and ``Y`` on the board's points
(metres, in the frame ``Y`` is in).  A pose's *residual* is how far the camera transform it
implies on its own (``X_i = C_i⁻¹ Y B_i⁻¹``) is from the solution's ``X``: the distance between
the two camera positions in mm and the angle between their orientations in degrees.  That is
the calibration's error in the units of ``gripper.pose_uncertainty``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

Mount = Literal["to-hand", "in-hand"]
MOUNTS = ("to-hand", "in-hand")
MIN_VIEWS = 3

METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


class CalibrationError(ValueError):
    """Input the calibration cannot use; the message names the view or file and the problem."""


@dataclass(frozen=True)
class PoseResidual:
    view: str
    translation_mm: float
    rotation_deg: float


@dataclass
class HandEyeSolution:
    mount: str
    camera_transform: np.ndarray  # in-hand: gripper_T_camera; to-hand: base_T_camera
    board_transform: np.ndarray  # in-hand: base_T_board; to-hand: gripper_T_board
    method: str
    residuals: list[PoseResidual]
    method_rms: dict[str, dict[str, float]] = field(default_factory=dict)

    def camera_to_base(self, base_T_gripper: np.ndarray | None = None) -> np.ndarray:
        """The camera optical frame in the base frame (in-hand: at the robot pose ``base_T_gripper``)."""
        if self.mount == "to-hand":
            return self.camera_transform.copy()
        if base_T_gripper is None:
            raise ValueError("in-hand: camera_to_base depends on the robot pose; pass base_T_gripper")
        return np.asarray(base_T_gripper) @ self.camera_transform

    @property
    def rms_translation_mm(self) -> float:
        return float(np.sqrt(np.mean([r.translation_mm ** 2 for r in self.residuals])))

    @property
    def rms_rotation_deg(self) -> float:
        return float(np.sqrt(np.mean([r.rotation_deg ** 2 for r in self.residuals])))

    @property
    def max_translation_mm(self) -> float:
        return max(r.translation_mm for r in self.residuals)

    @property
    def max_rotation_deg(self) -> float:
        return max(r.rotation_deg for r in self.residuals)

    def to_dict(self) -> dict:
        key = "gripper_T_camera" if self.mount == "in-hand" else "camera_to_base"
        board_key = "base_T_board" if self.mount == "in-hand" else "gripper_T_board"
        return {
            "mount": self.mount,
            key: self.camera_transform.tolist(),
            board_key: self.board_transform.tolist(),
            "method": self.method,
            "residuals": [vars(r) for r in self.residuals],
            "rms_translation_mm": self.rms_translation_mm,
            "rms_rotation_deg": self.rms_rotation_deg,
            "max_translation_mm": self.max_translation_mm,
            "max_rotation_deg": self.max_rotation_deg,
            "methods": self.method_rms,
        }


def invert(transform: np.ndarray) -> np.ndarray:
    inverse = np.eye(4)
    rotation = transform[:3, :3]
    inverse[:3, :3] = rotation.T
    inverse[:3, 3] = -rotation.T @ transform[:3, 3]
    return inverse


def transform_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Distance between the origins (m) and angle between the orientations (degrees) of two transforms."""
    translation = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    rotation = Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).magnitude()
    return translation, float(np.degrees(rotation))


def check_transform(matrix, name: str) -> np.ndarray:
    """A 4x4 rigid transform as an array, or CalibrationError naming ``name``."""
    try:
        array = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{name}: not a 4x4 matrix of numbers") from None
    if array.shape != (4, 4):
        raise CalibrationError(f"{name}: expected a 4x4 matrix, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise CalibrationError(f"{name}: not finite")
    if not np.allclose(array[3], [0, 0, 0, 1], atol=1e-6):
        raise CalibrationError(f"{name}: last row must be [0, 0, 0, 1]")
    rotation = array[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
        raise CalibrationError(f"{name}: the rotation part is not a rotation (orthonormal, determinant +1)")
    if np.linalg.norm(array[:3, 3]) > 10.0:
        raise CalibrationError(f"{name}: translation more than 10 m (metres expected)")
    return array


def _mean_transform(transforms: Sequence[np.ndarray]) -> np.ndarray:
    mean = np.eye(4)
    mean[:3, :3] = Rotation.from_matrix(np.array([t[:3, :3] for t in transforms])).mean().as_matrix()
    mean[:3, 3] = np.mean([t[:3, 3] for t in transforms], axis=0)
    return mean


def _compose(base: np.ndarray, delta: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = base[:3, :3] @ Rotation.from_rotvec(delta[:3]).as_matrix()
    out[:3, 3] = base[:3, 3] + delta[3:]
    return out


class _Problem:
    """``C_i X B_i = Y`` for one mount."""

    def __init__(self, mount: str, base_T_gripper: Sequence[np.ndarray], camera_T_board: Sequence[np.ndarray]):
        self.mount = mount
        self.A = [np.asarray(a) for a in base_T_gripper]
        self.B = [np.asarray(b) for b in camera_T_board]
        self.C = self.A if mount == "in-hand" else [invert(a) for a in self.A]

    def board_for(self, X: np.ndarray) -> np.ndarray:
        return _mean_transform([c @ X @ b for c, b in zip(self.C, self.B)])

    def implied(self, X: np.ndarray, Y: np.ndarray) -> list[np.ndarray]:
        return [invert(c) @ Y @ invert(b) for c, b in zip(self.C, self.B)]

    def residuals(self, X: np.ndarray, Y: np.ndarray, names: Sequence[str]) -> list[PoseResidual]:
        out = []
        for name, implied in zip(names, self.implied(X, Y)):
            translation, rotation = transform_difference(implied, X)
            out.append(PoseResidual(name, translation * 1000.0, rotation))
        return out

    def solve_opencv(self, method: int) -> np.ndarray:
        R, t = cv2.calibrateHandEye([c[:3, :3] for c in self.C], [c[:3, 3] for c in self.C],
                                    [b[:3, :3] for b in self.B], [b[:3, 3] for b in self.B], method=method)
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, np.ravel(t)
        return X

    def refine(self, X: np.ndarray, Y: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Least squares over X and Y: the board's points through each pose's chain against Y's."""
        homogeneous = np.hstack([points, np.ones((len(points), 1))]).T

        def cost(delta):
            x, y = _compose(X, delta[:6]), _compose(Y, delta[6:])
            target = (y @ homogeneous)[:3]
            return np.concatenate([((c @ x @ b @ homogeneous)[:3] - target).ravel() for c, b in zip(self.C, self.B)])

        result = least_squares(cost, np.zeros(12), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        return _compose(X, result.x[:6]), _compose(Y, result.x[6:])


def _rms(residuals: list[PoseResidual]) -> dict[str, float]:
    return {"rms_translation_mm": float(np.sqrt(np.mean([r.translation_mm ** 2 for r in residuals]))),
            "rms_rotation_deg": float(np.sqrt(np.mean([r.rotation_deg ** 2 for r in residuals])))}


def _score(rms: dict[str, float]) -> float:
    # 1 mm of camera position weighs as much as 0.1° of orientation (0.1° at 0.6 m ≈ 1 mm)
    return rms["rms_translation_mm"] + 10.0 * rms["rms_rotation_deg"]


def solve_hand_eye(mount: str, base_T_gripper: Sequence[np.ndarray], camera_T_board: Sequence[np.ndarray],
                   names: Sequence[str] | None = None, board_points: np.ndarray | None = None,
                   method: str = "best", refine: bool = True) -> HandEyeSolution:
    """Solve for the camera's mount transform; ``names`` label the views in errors and residuals."""
    if mount not in MOUNTS:
        raise CalibrationError(f"mount {mount!r}: expected one of {', '.join(MOUNTS)}")
    if len(base_T_gripper) != len(camera_T_board):
        raise CalibrationError(f"{len(base_T_gripper)} robot poses but {len(camera_T_board)} board views: "
                               "one robot pose per image, in the same order")
    names = list(names) if names is not None else [f"view {i}" for i in range(len(base_T_gripper))]
    if len(base_T_gripper) < MIN_VIEWS:
        raise CalibrationError(f"{len(base_T_gripper)} usable views; hand-eye calibration needs at least {MIN_VIEWS} "
                               "(12 or more, with rotations about different axes, for millimetres)")
    A = [check_transform(a, f"robot pose of {n}") for a, n in zip(base_T_gripper, names)]
    B = [check_transform(b, f"board pose of {n}") for b, n in zip(camera_T_board, names)]
    _check_rotation_spread(A, names)
    problem = _Problem(mount, A, B)
    if method != "best" and method not in METHODS:
        raise CalibrationError(f"method {method!r}: expected best or one of {', '.join(METHODS)}")
    candidates = {}
    for name, flag in METHODS.items():
        if method not in ("best", name):
            continue
        X = problem.solve_opencv(flag)
        if not np.all(np.isfinite(X)) or abs(np.linalg.det(X[:3, :3]) - 1.0) > 1e-3:
            continue
        Y = problem.board_for(X)
        candidates[name] = (X, Y, _rms(problem.residuals(X, Y, names)))
    if not candidates:
        raise CalibrationError("no hand-eye method found a solution (are the robot poses and images in the same order?)")
    chosen = min(candidates, key=lambda name: _score(candidates[name][2]))
    X, Y, _ = candidates[chosen]
    label = chosen
    if refine:
        points = board_points if board_points is not None else _default_points()
        X, Y = problem.refine(X, Y, np.asarray(points, dtype=np.float64))
        label = f"{chosen}+refined"
    method_rms = {name: rms for name, (_x, _y, rms) in candidates.items()}
    return HandEyeSolution(mount, X, Y, label, problem.residuals(X, Y, names), method_rms)


def _default_points() -> np.ndarray:
    return np.array([[x, y, 0.0] for x in (-0.1, 0.0, 0.1) for y in (-0.1, 0.0, 0.1)])


def _check_rotation_spread(A: Sequence[np.ndarray], names: Sequence[str]) -> None:
    """Hand-eye needs the gripper to turn between views about at least two different axes."""
    axes = []
    for i in range(len(A)):
        for j in range(i + 1, len(A)):
            rotvec = Rotation.from_matrix(A[i][:3, :3].T @ A[j][:3, :3]).as_rotvec()
            if np.linalg.norm(rotvec) > np.radians(2.0):
                axes.append(rotvec / np.linalg.norm(rotvec))
    if len(axes) < 2 or np.linalg.matrix_rank(np.array(axes), tol=np.sin(np.radians(5.0))) < 2:
        raise CalibrationError(
            f"the robot poses of {len(A)} views do not turn the gripper about two different axes (by more than 2°): "
            "hand-eye calibration cannot solve it; vary the gripper's orientation between poses")
