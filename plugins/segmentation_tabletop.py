"""Segmentation stage ``tabletop``: table plane, objects above it, connected regions of the image.

Paper 003 §2: estimate the table plane by RANSAC, take the 2-D convex hull of
the table points, and keep the points whose projection falls inside the hull
and whose height above the plane is in ``(zmin, zmax)`` (the "polygonal
prism"; ``grasp_daemon/table.py``).  Instead of the paper's supervoxel/LCCP
segmentation (§3, the ``convexity`` segmenter) the remaining pixels are split
into connected regions of the depth image, with a depth step of more than
``cluster_tolerance`` between neighbouring pixels as a border (the gap the
Euclidean clusters of the paper bridge; a part of an object that hides another
part of it steps by less).  Regions that come within ``cluster_tolerance`` of
each other in 3-D without touching in the image (an object's parts on either
side of a low bridge the prism cut away) are joined, as the Euclidean clusters
would.  That separates objects that do not touch; objects that touch (no depth step between them)
stay one segment.  ``th_points`` drops small regions as in §3.4.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.segments import segments_from_labels
from grasp_daemon.stages import Segmenter, StageSpec
from grasp_daemon.table import TableParams, tabletop_view
from grasp_daemon.types import ForegroundMask, Frame, Segmentation


class TabletopParams(TableParams):
    pass


class TabletopSegmenter(Segmenter):
    def __init__(self, params: TabletopParams):
        self.params = params

    def segment(self, frame: Frame, foreground: ForegroundMask) -> Segmentation:
        """Objects on the table.

        ``Segmentation.scene`` is the whole frame subsampled to points about
        ``voxel_size`` apart (actual pixels, so ``pixels`` stay exact);
        ``Segmentation.organized`` has every pixel's point and normal.  Segments
        keep every full-resolution pixel.  No table in view gives no segments
        and ``table=None``.
        """
        view = tabletop_view(frame, foreground, self.params)
        if view.table is None:
            return Segmentation(segments=(), scene=view.scene, table=None, organized=view.cloud)
        labels = connected_regions(foreground.depth, view.candidates, self.params.cluster_tolerance)
        labels = merge_close_regions(labels, view.cloud.points, self.params.cluster_tolerance)
        segments = segments_from_labels(labels, view.cloud, frame, self.params.th_points)
        return Segmentation(segments=segments, scene=view.scene, table=view.table, organized=view.cloud)


def connected_regions(depth: np.ndarray, candidates: np.ndarray, max_depth_jump: float) -> np.ndarray:
    """(H, W) int32 labels (0 = none) of the regions of ``candidates`` that no depth step splits.

    OpenCV's connected components know no edge weights, so both pixels of every
    step of more than ``max_depth_jump`` are taken out first (a border two pixels
    wide that 8-connectivity cannot cross), the rest is labelled, and each border
    pixel then joins a neighbour it has no step to.
    """
    depth = depth.astype(np.float32, copy=False)
    step_right = candidates[:, 1:] & candidates[:, :-1] & (np.abs(depth[:, 1:] - depth[:, :-1]) > max_depth_jump)
    step_down = candidates[1:] & candidates[:-1] & (np.abs(depth[1:] - depth[:-1]) > max_depth_jump)
    border = np.zeros_like(candidates)
    border[:, 1:] |= step_right
    border[:, :-1] |= step_right
    border[1:] |= step_down
    border[:-1] |= step_down
    _, labels = cv2.connectedComponents((candidates & ~border).astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    if not border.any():
        return labels
    # Two passes: a border pixel may only touch other border pixels on its own surface.
    for _ in range(2):
        _adopt_neighbour_labels(labels, depth, border & (labels == 0), max_depth_jump)
    return labels


def merge_close_regions(labels: np.ndarray, points: np.ndarray, tolerance: float) -> np.ndarray:
    """Labels with every two regions that have points within about ``tolerance`` of each other made one.

    Every second pixel of every second row goes into voxels of half the
    tolerance; regions in the same or neighbouring voxels are linked.  Links
    within a voxel chain all its regions, so linking to the first region of a
    neighbouring voxel is enough.
    """
    sampled = labels[::2, ::2]
    inside = sampled > 0
    region_count = int(labels.max())
    if region_count < 2:
        return labels
    region = sampled[inside]
    cells = np.floor(points[::2, ::2][inside] / (tolerance / 2)).astype(np.int64)
    cells -= cells.min(axis=0) - 1  # a one-voxel margin: neighbour keys never wrap around
    extent = cells.max(axis=0) + 2
    keys = (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]
    pairs = np.unique(np.column_stack([keys, region]), axis=0)  # sorted by key, then region
    keys, region = pairs[:, 0], pairs[:, 1]
    same_voxel = keys[1:] == keys[:-1]
    links = [np.column_stack([region[1:][same_voxel], region[:-1][same_voxel]])]
    for dx, dy, dz in np.ndindex(3, 3, 3):
        offset = ((dx - 1) * extent[1] + (dy - 1)) * extent[2] + (dz - 1)
        if offset <= 0:  # each neighbour pair once; the voxel itself is done above
            continue
        found = np.searchsorted(keys, keys + offset)
        found = np.minimum(found, len(keys) - 1)
        hit = keys[found] == keys + offset
        links.append(np.column_stack([region[hit], region[found[hit]]]))
    links = np.concatenate(links)
    links = links[links[:, 0] != links[:, 1]]
    if len(links) == 0:
        return labels
    graph = coo_matrix((np.ones(len(links)), (links[:, 0], links[:, 1])), shape=(region_count + 1, region_count + 1))
    _, component = connected_components(graph, directed=False)
    relabel = np.zeros(region_count + 1, dtype=np.int32)
    relabel[1:] = np.unique(component[1:], return_inverse=True)[1] + 1  # region 0 (no object) stays 0
    return relabel[labels]


def _adopt_neighbour_labels(labels: np.ndarray, depth: np.ndarray, orphans: np.ndarray, max_depth_jump: float) -> None:
    """Give each orphan pixel the label of a 4-neighbour within ``max_depth_jump`` of its depth."""
    v, u = np.nonzero(orphans)
    height, width = labels.shape
    adopted = np.zeros(len(v), dtype=np.int32)
    for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        nv, nu = np.clip(v + dv, 0, height - 1), np.clip(u + du, 0, width - 1)
        neighbour_label = labels[nv, nu]
        fits = (adopted == 0) & (neighbour_label > 0) & (np.abs(depth[nv, nu] - depth[v, u]) <= max_depth_jump)
        adopted[fits] = neighbour_label[fits]
    labels[v, u] = adopted


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="segmentation",
            name="tabletop",
            params=TabletopParams,
            factory=TabletopSegmenter,
            summary="RANSAC table plane, convex-hull prism, connected image regions split at depth steps",
        )
    ]
