"""Synthetic RGB-D frames for the stage tests: a table, some boxes, a tilted pinhole camera.

Every pixel's ray is intersected with the table top, the floor around it and
each box (slab test in the box's own frame), so depth, colour and the true
geometry agree exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasp_daemon.types import ForegroundMask, Frame, FrameHeader, Intrinsics, Segment, Segmentation
from grasp_daemon_plugins.background_mog2 import Mog2Background, Mog2Params
from grasp_daemon_plugins.segmentation_tabletop import TabletopParams, TabletopSegmenter

TABLE_HEIGHT = 0.625
TABLE_XY_MIN = (0.3, -0.4)
TABLE_XY_MAX = (1.1, 0.4)
CAMERA_POSITION = (0.3, 0.0, TABLE_HEIGHT + 0.7)
CAMERA_TARGET = (0.55, 0.0, TABLE_HEIGHT)
TABLE_COLOR = (150, 140, 120)
FLOOR_COLOR = (60, 60, 60)
WALL_COLOR = (220, 220, 210)


@dataclass(frozen=True)
class Box:
    """A box standing on the table, rotated by ``yaw_deg`` about base z."""

    center_xy: tuple[float, float]
    size: tuple[float, float, float]  # along its own x, its own y, height; m
    yaw_deg: float = 0.0
    color: tuple[int, int, int] = (200, 40, 40)

    @property
    def center(self) -> np.ndarray:
        return np.array([*self.center_xy, TABLE_HEIGHT + self.size[2] / 2])

    @property
    def rotation(self) -> np.ndarray:
        """Columns: the box's own x, y, z axes in the base frame."""
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def short_side(self) -> float:
        return min(self.size[:2])

    @property
    def short_axis(self) -> np.ndarray:
        """Unit base-frame xy direction across the box's short side."""
        return self.rotation[:, int(np.argmin(self.size[:2]))]

    @property
    def top(self) -> float:
        return TABLE_HEIGHT + self.size[2]

    def contains(self, points: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
        local = (points - self.center) @ self.rotation
        return np.all(np.abs(local) <= np.array(self.size) / 2 + tolerance, axis=1)

    def ray_hits(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit of each ray with the box, inf on a miss."""
        local_origin = (origin - self.center) @ self.rotation
        local_dirs = directions @ self.rotation
        half = np.array(self.size) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - local_origin) / local_dirs
            t2 = (half - local_origin) / local_dirs
        t_near = np.nanmax(np.minimum(t1, t2), axis=1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (t_near <= t_far) & (t_near > 0)
        return np.where(hit, t_near, np.inf)


def box_of(segment: Segment, boxes) -> Box:
    """The one box the segment's centroid lies in (fails if none or several)."""
    (box,) = [box for box in boxes if box.contains(segment.centroid[None], tolerance=0.01)[0]]
    return box


def look_at(position: tuple[float, float, float], target: tuple[float, float, float]) -> np.ndarray:
    """camera_to_base of an OpenCV camera (x right, y down, z forward) looking at ``target``."""
    forward = np.subtract(target, position, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    transform = np.eye(4)
    transform[:3, :3] = np.column_stack([right, down, forward])
    transform[:3, 3] = position
    return transform


def intrinsics_for(width: int, height: int, hfov_deg: float = 60.0) -> Intrinsics:
    focal = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return Intrinsics(fx=focal, fy=focal, cx=width / 2 - 0.5, cy=height / 2 - 0.5)


def render(
    boxes: tuple[Box, ...] | list[Box] = (),
    width: int = 320,
    height: int = 240,
    frame_id: int = 0,
    background: bool = False,
    depth_noise_m: float = 0.0,
    color_noise: float = 2.0,
    seed: int = 0,
    camera_target: tuple[float, float, float] = CAMERA_TARGET,
    wall_x: float | None = None,
) -> Frame:
    """One frame of the scene; depth quantised to millimetres like a 16UC1 stream.

    ``wall_x`` adds a wall (the plane x = wall_x) behind the table."""
    rng = np.random.default_rng(seed)
    intrinsics = intrinsics_for(width, height)
    camera_to_base = look_at(CAMERA_POSITION, camera_target)
    v, u = np.mgrid[0:height, 0:width]
    rays_camera = np.column_stack(
        [((u - intrinsics.cx) / intrinsics.fx).ravel(), ((v - intrinsics.cy) / intrinsics.fy).ravel(), np.ones(u.size)]
    )
    # Camera z of each ray is 1, so the ray parameter of a hit is its depth.
    rays_base = rays_camera @ camera_to_base[:3, :3].T
    origin = camera_to_base[:3, 3]

    t_table = (TABLE_HEIGHT - origin[2]) / rays_base[:, 2]
    table_xy = origin[:2] + t_table[:, None] * rays_base[:, :2]
    on_table = np.all((table_xy >= TABLE_XY_MIN) & (table_xy <= TABLE_XY_MAX), axis=1) & (t_table > 0)
    t_floor = -origin[2] / rays_base[:, 2]
    depth = np.where(on_table, t_table, t_floor)
    color = np.where(on_table[:, None], np.array(TABLE_COLOR), np.array(FLOOR_COLOR)).astype(np.float64)
    if wall_x is not None:
        with np.errstate(divide="ignore"):
            t_wall = (wall_x - origin[0]) / rays_base[:, 0]
        on_wall = (t_wall > 0) & (t_wall < depth)
        depth = np.where(on_wall, t_wall, depth)
        color[on_wall] = WALL_COLOR
    for box in boxes:
        t_box = box.ray_hits(origin, rays_base)
        closer = t_box < depth
        depth = np.where(closer, t_box, depth)
        color[closer] = box.color

    depth = depth + rng.normal(0.0, depth_noise_m, depth.shape) if depth_noise_m > 0 else depth
    depth = np.round(depth * 1000.0) / 1000.0
    color = np.clip(color + rng.normal(0.0, color_noise, color.shape), 0, 255)
    header = FrameHeader(
        frame_id=frame_id,
        stamp_ns=1_700_000_000_000_000_000 + frame_id * 33_000_000,
        width=width,
        height=height,
        intrinsics=intrinsics,
        camera_to_base=camera_to_base.tolist(),
        background=background,
    )
    return Frame(
        header=header,
        color=color.reshape(height, width, 3).astype(np.uint8),
        depth=depth.reshape(height, width).astype(np.float32),
    )


# Two graspable boxes (short sides 4 and 5 cm) and one wider than an 8 cm gripper.
SMALL_BOX = Box(center_xy=(0.48, -0.12), size=(0.04, 0.10, 0.06), yaw_deg=30.0, color=(200, 40, 40))
TALL_BOX = Box(center_xy=(0.62, 0.10), size=(0.07, 0.05, 0.09), yaw_deg=-20.0, color=(40, 180, 60))
WIDE_BOX = Box(center_xy=(0.60, -0.05), size=(0.12, 0.15, 0.04), yaw_deg=10.0, color=(40, 60, 200))


def segment_scene(
    boxes, params: TabletopParams | None = None, **render_options
) -> tuple[Frame, ForegroundMask, Segmentation]:
    """Run the built-in background and segmentation stages: learn the empty table, then
    segment a frame with ``boxes`` on it (both with 1 mm depth noise)."""
    background_model = Mog2Background(Mog2Params())
    background_model.apply(render(background=True, depth_noise_m=0.001, **render_options))
    frame = render(boxes, frame_id=1, depth_noise_m=0.001, seed=1, **render_options)
    foreground = background_model.apply(frame)
    return frame, foreground, TabletopSegmenter(params or TabletopParams()).segment(frame, foreground)
