"""Preprocessing: the collision cloud (voxelized, cropped) and the samples on the objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from grasp_daemon.types import Segment, Segmentation

from .hidden import hidden_walls

TABLE_SAMPLE_CLEARANCE = 0.006  # m: samples this close to the table plane would be on the table
NO_OWNER = -1  # a point on no segment (the table, what the segmentation left out)


@dataclass(frozen=True)
class PreparedCloud:
    """The scene the hands must not hit, and where they are tried."""

    points: np.ndarray  # (N, 3) voxelized scene: table, objects, everything the camera saw nearby
    normals: np.ndarray  # (N, 3) unit, facing the camera
    owners: np.ndarray  # (N,) segment id of the object each point is on; NO_OWNER for the table and the rest
    samples: np.ndarray  # (S, 3) sample points on the objects
    sample_normals: np.ndarray  # (S, 3)
    sample_segments: np.ndarray  # (S,) segment id of each sample


def voxelize(points: np.ndarray, normals: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """One point per occupied voxel (the voxel's mean point and renormalised mean normal)."""
    if len(points) == 0:
        return points.reshape(0, 3), normals.reshape(0, 3)
    cells = np.floor(points / voxel_size).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]  # one integer per voxel: 1-D unique is fast
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    # bincount adds in the points' order, as np.add.at does (the same sums), at a fraction of its cost.
    sums = np.column_stack([np.bincount(inverse, points[:, i], len(counts)) for i in range(3)])
    normal_sums = np.column_stack([np.bincount(inverse, normals[:, i], len(counts)) for i in range(3)])
    lengths = np.linalg.norm(normal_sums, axis=1, keepdims=True)
    return sums / counts[:, None], normal_sums / np.maximum(lengths, 1e-12)


def point_owners(points: np.ndarray, segments: list[Segment], voxel_size: float) -> np.ndarray:
    """(N,) the segment each voxel point lies on: that of the nearest segment point within a
    voxel, else NO_OWNER (the table, background)."""
    segment_points = np.concatenate([s.points for s in segments])
    segment_ids = np.concatenate([np.full(len(s.points), s.segment_id, dtype=np.int64) for s in segments])
    distances, nearest = cKDTree(segment_points).query(points, k=1, distance_upper_bound=voxel_size)
    found = np.isfinite(distances)
    owners = np.full(len(points), NO_OWNER, dtype=np.int64)
    owners[found] = segment_ids[nearest[found]]
    return owners


def prepare(
    segmentation: Segmentation, voxel_size: float,
    crop_margin: float,
    num_samples: int,
    rng: np.random.Generator,
    wall_spacing: float,
) -> PreparedCloud:
    """Voxelize the scene cloud with the segments' points, crop it to the objects' surroundings
    (``crop_margin`` around them: nothing farther can touch a hand on them), add the objects'
    hidden walls (``hidden``) and sample
    ``num_samples`` object points, shared out over the segments by their voxel counts."""
    segments = [s for s in segmentation.segments if len(s.points)]
    empty = np.zeros((0, 3))
    if not segments:
        return PreparedCloud(empty, empty, np.zeros(0, dtype=np.int64), empty, empty, np.zeros(0, dtype=np.int64))
    object_points = np.concatenate([s.points for s in segments])
    low = object_points.min(axis=0) - crop_margin
    high = object_points.max(axis=0) + crop_margin
    scene = segmentation.scene
    inside = np.all((scene.points >= low) & (scene.points <= high), axis=1)
    all_points = np.concatenate([scene.points[inside], object_points])
    all_normals = np.concatenate([scene.normals[inside], *[s.normals for s in segments]])
    points, normals = voxelize(all_points, all_normals, voxel_size)
    # The unseen backs, as walls of zero-normal points (after voxelizing: a wall point must not
    # blur a seen normal, nor be merged away).
    owners = point_owners(points, segments, voxel_size)
    walls = [hidden_walls(s, segmentation.table, wall_spacing) for s in segments]
    wall_owners = [np.full(len(w), s.segment_id, dtype=np.int64) for s, w in zip(segments, walls)]
    walls = np.concatenate(walls)
    points = np.concatenate([points, walls])
    normals = np.concatenate([normals, np.zeros_like(walls)])
    owners = np.concatenate([owners, *wall_owners])

    table = segmentation.table
    per_segment = []
    for segment in segments:
        seg_points, seg_normals = voxelize(segment.points, segment.normals, voxel_size)
        if table is not None:
            keep = table.height_of(seg_points) > TABLE_SAMPLE_CLEARANCE
            seg_points, seg_normals = seg_points[keep], seg_normals[keep]
        per_segment.append((segment.segment_id, seg_points, seg_normals))
    total = sum(len(p) for _, p, _ in per_segment)
    samples, sample_normals, sample_segments = [], [], []
    for segment_id, seg_points, seg_normals in per_segment:
        if total == 0 or len(seg_points) == 0:
            continue
        # Every object gets a few samples, however small it looks.
        count = min(len(seg_points), max(3, int(round(num_samples * len(seg_points) / total))))
        chosen = rng.choice(len(seg_points), size=count, replace=False)
        samples.append(seg_points[chosen])
        sample_normals.append(seg_normals[chosen])
        sample_segments.append(np.full(count, segment_id, dtype=np.int64))
    if not samples:
        return PreparedCloud(points, normals, owners, empty, empty, np.zeros(0, dtype=np.int64))
    return PreparedCloud(
        points, normals, owners, np.concatenate(samples), np.concatenate(sample_normals), np.concatenate(sample_segments)
    )
