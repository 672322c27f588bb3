"""The objects' hidden sides: one camera sees only the front of an object, so a hand found
free in the visible cloud may put its far finger inside the object's back.

Each segment is taken to be solid down to the table inside the convex hull of its
footprint (as the simulator's segments world builds it): its walls are filled with
points at ``spacing``, up to the segment's top.  They join the collision cloud, so the
fingers, the palm and the measured width respect the unseen back; their normals are zero,
so they never count as antipodal contacts (nothing was seen there).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from grasp_daemon.types import Segment, TablePlane

TOP_PERCENTILE = 98  # the segment's top, robust to a few stray points


def hidden_walls(segment: Segment, table: TablePlane | None, spacing: float) -> np.ndarray:
    """(M, 3) points on the walls of the segment's footprint hull, from the table to its top."""
    points = segment.points
    if len(points) < 4:
        return np.zeros((0, 3))
    try:
        hull = ConvexHull(points[:, :2])
    except QhullError:  # a footprint of collinear points has no walls
        return np.zeros((0, 3))
    corners = points[hull.vertices, :2]
    top = float(np.percentile(points[:, 2], TOP_PERCENTILE))
    bottom = float(points[:, 2].min()) if table is None else table.z_at(corners.mean(axis=0))
    edges = np.roll(corners, -1, axis=0) - corners
    lengths = np.linalg.norm(edges, axis=1)
    perimeter = [
        corner + np.outer(np.arange(0.0, 1.0, spacing / max(length, 1e-9)), edge)
        for corner, edge, length in zip(corners, edges, lengths)
    ]
    ring = np.concatenate(perimeter)
    heights = np.arange(bottom, top + 1e-9, spacing)
    if len(heights) == 0:
        return np.zeros((0, 3))
    return np.column_stack([np.repeat(ring, len(heights), axis=0), np.tile(heights, len(ring))])
