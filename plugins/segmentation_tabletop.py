"""Segmentation stage ``tabletop``: table plane by RANSAC, objects above it, Euclidean clusters.

Paper 003 §2: estimate the table plane by RANSAC, take the 2-D convex hull of
the table points, and keep the points whose projection falls inside the hull
and whose height above the plane is in ``(zmin, zmax)`` (the "polygonal
prism").  Instead of the paper's supervoxel/LCCP segmentation (§3) the
remaining points are split by DBSCAN, which separates objects that do not
touch; ``th_points`` drops small clusters as in §3.4.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import open3d as o3d
from pydantic import Field, model_validator

from grasp_daemon.geometry import backproject, estimate_normals, transform_points
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import Segmenter, StageParams, StageSpec
from grasp_daemon.types import ForegroundMask, Frame, SceneCloud, Segment, Segmentation, TablePlane

RANSAC_SEED = 0  # a fixed seed makes the same frame give the same table, run after run
# A voxel needs this many voxels within cluster_tolerance to grow a cluster: a thin
# chain of stray voxels then cannot bridge two objects, while real surfaces easily can.
DBSCAN_MIN_VOXELS = 3
NORMAL_MAX_NEIGHBOURS = 30


class TabletopParams(StageParams):
    voxel_size: float = Field(default=0.005, gt=0, description="voxel edge of the downsampled cloud, m")
    ransac_distance: float = Field(default=0.01, gt=0, description="max distance of a table inlier from the plane, m")
    ransac_iterations: int = Field(default=200, gt=0)
    max_planes: int = Field(
        default=3, ge=1, description="planes RANSAC may find (walls, floor) before the table is given up on"
    )
    max_table_tilt_deg: float = Field(
        default=30.0, ge=0, le=90, description="max angle between the table normal and base +z"
    )
    zmin: float = Field(default=0.01, ge=0, description="min height above the table of an object point, m")
    zmax: float = Field(default=0.5, gt=0, description="max height above the table of an object point, m")
    th_points: int = Field(default=50, ge=1, description="min points (full resolution) of an object cluster")
    cluster_tolerance: float = Field(default=0.02, gt=0, description="DBSCAN eps: max gap inside one object, m")
    normal_radius: float = Field(default=0.015, gt=0, description="neighbourhood radius of normal estimation, m")

    @model_validator(mode="after")
    def _check_heights(self) -> "TabletopParams":
        if self.zmin >= self.zmax:
            raise ValueError(f"zmin ({self.zmin}) must be below zmax ({self.zmax})")
        return self


class TabletopSegmenter(Segmenter):
    def __init__(self, params: TabletopParams):
        self.params = params

    def segment(self, frame: Frame, foreground: ForegroundMask) -> Segmentation:
        """Objects on the table.

        ``Segmentation.scene`` is the whole frame downsampled to one point per
        ``voxel_size`` voxel (an actual pixel's point, so ``pixels`` stay exact).
        Segments keep every full-resolution point.  No table in view gives no
        segments and ``table=None``.
        """
        image_shape = (frame.header.height, frame.header.width)
        for what, image in (("foreground depth", foreground.depth), ("foreground mask", foreground.mask)):
            if image.shape != image_shape:
                raise ValueError(f"{what} has shape {image.shape}, the frame is {image_shape}")

        camera_to_base = frame.camera_to_base
        camera_position = camera_to_base[:3, 3]
        points_camera, pixels = backproject(foreground.depth, frame.header.intrinsics)
        points = transform_points(camera_to_base, points_camera)
        if len(points) == 0:
            return Segmentation(segments=(), scene=_empty_scene(), table=None)

        voxel_of_point, representatives = _voxelise(points, self.params.voxel_size)
        scene_points = points[representatives]
        scene = SceneCloud(
            points=scene_points,
            normals=estimate_normals(scene_points, camera_position, self.params.normal_radius, NORMAL_MAX_NEIGHBOURS),
            pixels=pixels[representatives],
        )
        table = self._find_table(scene_points)
        if table is None:
            return Segmentation(segments=(), scene=scene, table=None)

        heights = table.height_of(points)
        above_table = (heights > self.params.zmin) & (heights < self.params.zmax)
        above_table &= foreground.mask[pixels[:, 1], pixels[:, 0]]
        candidates = np.flatnonzero(above_table)
        candidates = candidates[_inside_convex_polygon(points[candidates, :2], table.hull)]
        clusters = self._cluster(scene_points, voxel_of_point[candidates])

        segments = []
        for segment_id, members in enumerate(clusters):
            indices = candidates[members]
            segment_pixels = pixels[indices]
            mask = np.zeros(image_shape, dtype=bool)
            mask[segment_pixels[:, 1], segment_pixels[:, 0]] = True
            u_min, v_min = segment_pixels.min(axis=0)
            u_max, v_max = segment_pixels.max(axis=0)
            segments.append(
                Segment(
                    segment_id=segment_id,
                    points=points[indices],
                    normals=estimate_normals(points[indices], camera_position, self.params.normal_radius, NORMAL_MAX_NEIGHBOURS),
                    colors=frame.color[segment_pixels[:, 1], segment_pixels[:, 0]],
                    pixels=segment_pixels,
                    mask=mask,
                    bbox=(int(u_min), int(v_min), int(u_max), int(v_max)),
                )
            )
        return Segmentation(segments=tuple(segments), scene=scene, table=table)

    def _find_table(self, scene_points: np.ndarray) -> TablePlane | None:
        """The dominant plane whose normal is within ``max_table_tilt_deg`` of +z.

        A wall or a tilted surface may be the largest plane in view: its inliers
        are removed and RANSAC runs again, up to ``max_planes`` times.
        """
        min_normal_z = math.cos(math.radians(self.params.max_table_tilt_deg))
        remaining = np.arange(len(scene_points))
        for _ in range(self.params.max_planes):
            if len(remaining) < 3:
                return None
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene_points[remaining]))
            o3d.utility.random.seed(RANSAC_SEED)
            _, inlier_positions = cloud.segment_plane(
                distance_threshold=self.params.ransac_distance,
                ransac_n=3,
                num_iterations=self.params.ransac_iterations,
            )
            inliers = remaining[np.asarray(inlier_positions, dtype=np.int64)]
            normal, offset = _fit_plane(scene_points[inliers])
            if normal[2] >= min_normal_z:
                hull = cv2.convexHull(scene_points[inliers, :2].astype(np.float32))[:, 0, :].astype(np.float64)
                return TablePlane(normal=normal, offset=offset, hull=hull)
            remaining = np.setdiff1d(remaining, inliers, assume_unique=True)
        return None

    def _cluster(self, scene_points: np.ndarray, candidate_voxels: np.ndarray) -> list[np.ndarray]:
        """Indices into the candidates of each kept cluster, largest cluster first.

        DBSCAN runs on one point per occupied voxel; every candidate point then
        takes the label of its own voxel.
        """
        if len(candidate_voxels) == 0:
            return []
        voxels, voxel_position = np.unique(candidate_voxels, return_inverse=True)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene_points[voxels]))
        voxel_labels = np.asarray(
            cloud.cluster_dbscan(eps=self.params.cluster_tolerance, min_points=DBSCAN_MIN_VOXELS)
        )
        point_labels = voxel_labels[voxel_position]
        clustered = np.flatnonzero(point_labels >= 0)
        if len(clustered) == 0:
            return []
        sizes = np.bincount(point_labels[clustered])
        # Stable sort: equal sizes keep DBSCAN's order, which is deterministic for a given cloud.
        kept_labels = [label for label in np.argsort(-sizes, kind="stable") if sizes[label] >= self.params.th_points]
        return [clustered[point_labels[clustered] == label] for label in kept_labels]


def _empty_scene() -> SceneCloud:
    return SceneCloud(points=np.zeros((0, 3)), normals=np.zeros((0, 3)), pixels=np.zeros((0, 2), dtype=np.int32))


def _voxelise(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """``(voxel index of each point, index of the first point of each voxel)``.

    Unlike open3d's voxel_down_sample, which averages, this keeps one real point
    per voxel: scene points keep their pixel, and every full-resolution point
    knows its voxel, so DBSCAN on voxels labels all points without a search.
    """
    cells = np.floor(points / voxel_size).astype(np.int64)
    cells -= cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    keys = (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]
    _, representatives, voxel_of_point = np.unique(keys, return_index=True, return_inverse=True)
    return voxel_of_point, representatives


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through RANSAC's inliers (RANSAC's own model rests on 3 noisy
    points), as ``(unit normal with z >= 0, offset)``."""
    centroid = points.mean(axis=0)
    normal = np.linalg.svd(points - centroid, full_matrices=False)[2][-1]
    if normal[2] < 0:
        normal = -normal
    return normal, float(-normal @ centroid)


def _inside_convex_polygon(xy: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Whether each point lies inside (or on) a convex polygon given by its vertices in order."""
    following = np.roll(polygon, -1, axis=0)
    twice_area = np.sum(polygon[:, 0] * following[:, 1] - following[:, 0] * polygon[:, 1])
    if len(polygon) < 3 or twice_area == 0:
        return np.zeros(len(xy), dtype=bool)
    # Cross product of each edge with the vector to the point: the same sign for every
    # edge means inside.  Multiplying by the winding makes that sign non-negative.
    # One edge at a time keeps memory at O(points) for a frame full of candidates.
    winding = np.sign(twice_area)
    inside = np.ones(len(xy), dtype=bool)
    for (x0, y0), (x1, y1) in zip(polygon, following):
        inside &= winding * ((x1 - x0) * (xy[:, 1] - y0) - (y1 - y0) * (xy[:, 0] - x0)) >= 0
    return inside


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="segmentation",
            name="tabletop",
            params=TabletopParams,
            factory=TabletopSegmenter,
            summary="RANSAC table plane, convex-hull prism, DBSCAN clusters of the points above it",
        )
    ]
