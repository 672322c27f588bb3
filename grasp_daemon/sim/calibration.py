"""The hand-eye calibration checked in the simulator: a ChArUco board rendered by PyBullet.

The board is a textured quad (its OpenCV image on two triangles whose texture coordinates map
the printed board onto the board frame exactly), rendered through PyBullet's TinyRenderer with
the table.  The gripper is a floating frame whose pose is known exactly:

* ``to-hand``: the camera is fixed above the table (the scene's camera, looking down at the
  workspace); the board rides on the gripper at a fixed ``gripper_T_board`` and is shown to the
  camera at ``views`` poses turned about different axes.
* ``in-hand``: the camera rides on the gripper at a fixed ``gripper_T_camera``; the board lies
  on the table and the gripper looks at it from ``views`` poses around it.

Each view's image goes through the same detection and solver as a real cell's, and the
solution is compared with the simulator's true transform.  Every draw comes from ``seed``.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet
from scipy.spatial.transform import Rotation

from grasp_daemon.calibration.board import BoardSpec, camera_matrix, detect_board
from grasp_daemon.calibration.hand_eye import HandEyeSolution, invert, solve_hand_eye, transform_difference
from grasp_daemon.sim.client import PybulletClient
from grasp_daemon.sim.scene import TABLE_CENTER_XY, TABLE_HEIGHT, CameraSpec, load_table

DEFAULT_BOARD = BoardSpec(7, 5, 0.04, 0.03, "DICT_5X5_100")
PIXELS_PER_SQUARE = 160
MARGIN_SQUARES = 0.5


def _transform(rotation: Rotation, translation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation.as_matrix()
    out[:3, 3] = translation
    return out


def _look_at(eye: np.ndarray, target: np.ndarray, up_hint: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """An OpenCV camera (z forward, y down) at ``eye`` looking at ``target``, turned by ``roll_rad`` about z."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up_hint)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rotation = np.column_stack([x, y, z]) @ Rotation.from_rotvec([0, 0, roll_rad]).as_matrix()
    return _transform(Rotation.from_matrix(rotation), eye)


class BoardRenderer(PybulletClient):
    """The table and a textured ChArUco board in a PyBullet client of their own."""

    def __init__(self, board: BoardSpec, width: int, height: int, fov_deg: float, workdir: Path):
        super().__init__()
        self.board, self.width, self.height, self.fov_deg = board, width, height, fov_deg
        load_table(self._client)
        image = board.image(PIXELS_PER_SQUARE, MARGIN_SQUARES)
        texture = workdir / "board.png"
        cv2.imwrite(str(texture), cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))
        mesh = workdir / "board.obj"
        mesh.write_text(self._quad_obj(image.shape[1], image.shape[0]))
        visual = self._call(pybullet.createVisualShape, pybullet.GEOM_MESH, fileName=str(mesh), rgbaColor=[1, 1, 1, 1])
        self._board_id = self._call(pybullet.createMultiBody, baseMass=0, baseVisualShapeIndex=visual)
        self._call(pybullet.changeVisualShape, self._board_id, -1,
                   textureUniqueId=self._call(pybullet.loadTexture, str(texture)))

    def _quad_obj(self, image_width: int, image_height: int) -> str:
        """Two triangles covering the printed board (margin included) in the board frame, facing -z."""
        margin = MARGIN_SQUARES * self.board.square_m
        ppm = PIXELS_PER_SQUARE / self.board.square_m
        x0, y0 = -margin, -margin
        x1, y1 = x0 + image_width / ppm, y0 + image_height / ppm
        lines = [f"v {x0} {y0} 0", f"v {x1} {y0} 0", f"v {x1} {y1} 0", f"v {x0} {y1} 0",
                 "vt 0 1", "vt 1 1", "vt 1 0", "vt 0 0", "vn 0 0 -1",
                 # counter-clockwise seen from -z (the printed side); the back face the same, wound the other way
                 "f 1/1/1 3/3/1 2/2/1", "f 1/1/1 4/4/1 3/3/1", "f 1/1/1 2/2/1 3/3/1", "f 1/1/1 3/3/1 4/4/1"]
        return "\n".join(lines) + "\n"

    def place_board(self, base_T_board: np.ndarray) -> None:
        quaternion = Rotation.from_matrix(base_T_board[:3, :3]).as_quat()
        self._call(pybullet.resetBasePositionAndOrientation, self._board_id, base_T_board[:3, 3].tolist(), quaternion.tolist())

    def camera(self, base_T_camera: np.ndarray) -> CameraSpec:
        eye = base_T_camera[:3, 3]
        return CameraSpec(width=self.width, height=self.height, fov_deg=self.fov_deg, eye=tuple(eye),
                          target=tuple(eye + base_T_camera[:3, 2]), up=tuple(-base_T_camera[:3, 1]), near=0.05, far=3.0)

    def render(self, base_T_camera: np.ndarray) -> np.ndarray:
        """The BGR image of a camera at ``base_T_camera`` (OpenCV optical frame)."""
        camera = self.camera(base_T_camera)
        view = self._call(pybullet.computeViewMatrix, camera.eye, camera.target, camera.up)
        projection = self._call(pybullet.computeProjectionMatrixFOV, camera.fov_deg, camera.width / camera.height,
                                camera.near, camera.far)
        _, _, rgba, _, _ = self._call(pybullet.getCameraImage, camera.width, camera.height, view, projection,
                                      renderer=pybullet.ER_TINY_RENDERER)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)[:, :, :3]
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)

    def intrinsics_matrix(self) -> np.ndarray:
        i = self.camera(np.eye(4)).intrinsics
        return camera_matrix(i.fx, i.fy, i.cx, i.cy)


@dataclass
class SimCalibration:
    mount: str
    views: int
    seed: int
    width: int
    height: int
    board: BoardSpec
    true_transform: np.ndarray
    solution: HandEyeSolution
    reprojection_px: list[float]

    @property
    def errors(self) -> tuple[float, float]:
        return transform_difference(self.solution.camera_transform, self.true_transform)

    def to_dict(self) -> dict:
        translation, rotation = self.errors
        return {
            "mount": self.mount, "views": self.views, "seed": self.seed, "resolution": [self.width, self.height],
            "board": str(self.board), "translation_error_m": translation, "rotation_error_deg": rotation,
            "true_" + ("gripper_T_camera" if self.mount == "in-hand" else "camera_to_base"): self.true_transform.tolist(),
            "reprojection_error_px": self.reprojection_px,
            "solution": self.solution.to_dict(),
        }


def _to_hand_views(rng: np.random.Generator, views: int, base_T_camera: np.ndarray):
    """Board poses in front of the fixed camera, turned by 15-40° about random axes."""
    poses = []
    for _ in range(views):
        distance = rng.uniform(0.45, 0.65)
        offset = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05), distance])
        # board facing the camera: board z along the camera's z, then tilted and spun
        axis = rng.normal(size=3)
        axis[2] = 0.0
        tilt = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(15, 40)))
        spin = Rotation.from_rotvec([0, 0, rng.uniform(-math.pi / 4, math.pi / 4)])
        camera_T_board_centre = _transform(tilt * spin, offset)
        poses.append(base_T_camera @ camera_T_board_centre)
    return poses


def run_sim_calibration(mount: str, views: int = 12, seed: int = 0, width: int = 1280, height: int = 720,
                        fov_deg: float = 45.0, board: BoardSpec = DEFAULT_BOARD) -> SimCalibration:
    rng = np.random.default_rng([seed, 11])
    centre = np.eye(4)
    width_m, height_m = board.size_m
    centre[:3, 3] = [width_m / 2, height_m / 2, 0.0]  # the board's centre in the board frame
    robot_poses, images = [], []
    with tempfile.TemporaryDirectory() as tmp:
        renderer = BoardRenderer(board, width, height, fov_deg, Path(tmp))
        try:
            if mount == "to-hand":
                # the scene's camera: above the table, looking down at the workspace
                truth = _look_at(np.array([0.35, 0.0, TABLE_HEIGHT + 0.75]), np.array([0.6, 0.0, TABLE_HEIGHT]),
                                 np.array([1.0, 0.0, 0.0]))
                gripper_T_board = _transform(Rotation.from_euler("xyz", [180, 0, 90], degrees=True), [0.0, 0.0, 0.12]) \
                    @ invert(centre)
                for base_T_centre in _to_hand_views(rng, views, truth):
                    base_T_board = base_T_centre @ invert(centre)
                    renderer.place_board(base_T_board)
                    robot_poses.append(base_T_board @ invert(gripper_T_board))
                    images.append(renderer.render(truth))
            elif mount == "in-hand":
                truth = _transform(Rotation.from_euler("xyz", [0, 0, 90], degrees=True) *
                                   Rotation.from_euler("xyz", [-8, 4, 0], degrees=True), [0.06, -0.03, 0.05])
                base_T_board = _transform(Rotation.from_euler("xyz", [180, 0, 15], degrees=True),
                                          [TABLE_CENTER_XY[0], 0.0, TABLE_HEIGHT + 0.002]) @ invert(centre)
                renderer.place_board(base_T_board)
                target_centre = (base_T_board @ centre)[:3, 3]
                for _ in range(views):
                    polar = np.radians(rng.uniform(10, 40))
                    azimuth = rng.uniform(0, 2 * math.pi)
                    distance = rng.uniform(0.4, 0.6)
                    direction = np.array([math.sin(polar) * math.cos(azimuth), math.sin(polar) * math.sin(azimuth),
                                          math.cos(polar)])
                    eye = target_centre + distance * direction
                    aim = target_centre + np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), 0.0])
                    base_T_camera = _look_at(eye, aim, np.array([1.0, 0.0, 0.0]), rng.uniform(-math.pi / 4, math.pi / 4))
                    robot_poses.append(base_T_camera @ invert(truth))
                    images.append(renderer.render(base_T_camera))
            else:
                raise ValueError(f"mount {mount!r}: expected to-hand or in-hand")
            K = renderer.intrinsics_matrix()
        finally:
            renderer.close()
    names = [f"view {i}" for i in range(views)]
    detections = [detect_board(image, board, K, name=name) for image, name in zip(images, names)]
    solution = solve_hand_eye(mount, robot_poses, [d.camera_T_board for d in detections], names,
                              board_points=board.reference_points())
    return SimCalibration(mount, views, seed, width, height, board, truth, solution,
                          [d.reprojection_error_px for d in detections])

