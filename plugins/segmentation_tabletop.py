"""Segmentation stage ``tabletop``: table plane, objects above it, connected regions of the image.

Paper 003 §2: estimate the table plane by RANSAC, take the 2-D convex hull of
the table points, and keep the points whose projection falls inside the hull
and whose height above the plane is in ``(zmin, zmax)`` (the "polygonal
prism"; ``grasp_daemon/table.py``).  Instead of the paper's supervoxel/LCCP
segmentation (§3, the ``convexity`` segmenter) the remaining pixels are split
into connected regions of the depth image, with a depth step of more than
``max_depth_jump`` between neighbouring pixels as a border.  That separates
objects that do not touch; objects that touch (no depth step between them)
stay one segment.  ``th_points`` drops small regions as in §3.4.
"""

from __future__ import annotations

import cv2
import numpy as np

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
        labels = connected_regions(foreground.depth, view.candidates, self.params.max_depth_jump)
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
