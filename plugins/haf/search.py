"""Where to look and how to score: candidate centres, the neighbourhood score, pose geometry.

For one segment and every approach direction, :class:`SegmentSearch` builds
the base grid (the segment's points with the scene around it: neighbours and
table, for collisions), then one 56 x 56 roll grid per closing rotation (12 by
default, 0-165 deg).  Candidate centres are the cells the segment's own points
fall in, far enough from the border for a full 14 x 14 window.

The classifier labels every candidate; :func:`integrated_scores` then scores a
positive centre by its positive neighbours with the original's weighted mask,
so the middle of a good region beats an isolated positive.  The mask's long
row runs along the closing axis: a grasp shifted along the closing line still
encloses the object while the opening leaves room, so that is the direction of
tolerance worth rewarding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from grasp_daemon.types import GripperLimits, Segment, TablePlane
from grasp_daemon_plugins.haf.features import HALF_WINDOW, WINDOW
from grasp_daemon_plugins.haf.grid import ApproachFrame, RollGrid, base_grid, fill_unknown, roll_grid

# Rows -2..2 (along the finger plates) x columns -4..4 (along the closing axis); centre 55, total 123.
SCORE_MASK = np.array(
    [
        [0, 0, 1, 2, 3, 2, 1, 0, 0],
        [0, 0, 2, 3, 4, 3, 2, 0, 0],
        [2, 2, 3, 4, 55, 4, 3, 2, 2],
        [0, 0, 2, 3, 4, 3, 2, 0, 0],
        [0, 0, 1, 2, 3, 2, 1, 0, 0],
    ],
    dtype=np.float32,
)
MAX_SCORE = float(SCORE_MASK.sum())  # 123
NEGATIVE_OFFSET = 2 * MAX_SCORE  # a negative centre ranks below every positive one


@dataclass(frozen=True)
class SearchParams:
    cell: float = 0.01
    grid_size: int = 56
    rolls: int = 12
    unknown_fill_radius: int = 3
    table_clearance: float = 0.01
    width_margin: float = 0.01


@dataclass(frozen=True, eq=False)
class Candidates:
    """Every candidate of a segment, one row each."""

    heights: np.ndarray  # (C, 14, 14) float32 windows, unknown cells filled
    unknown: np.ndarray  # (C, 14, 14) bool
    approach: np.ndarray  # (C,) index into the search's approaches
    roll: np.ndarray  # (C,) index into the rolls
    row: np.ndarray  # (C,) cell of the roll grid
    column: np.ndarray

    def __len__(self) -> int:
        return len(self.row)


@dataclass(frozen=True)
class GraspGeometry:
    position: np.ndarray
    approach: np.ndarray
    closing_axis: np.ndarray
    width: float
    top_height: float  # local top, along the approach frame's up, m above the frame's origin


def integrated_scores(positive: np.ndarray) -> np.ndarray:
    """Score of every cell of a label grid (True = positive): sum of mask x (+1/-1) over its neighbours."""
    labels = np.where(positive, 1.0, -1.0).astype(np.float32)
    return cv2.filter2D(labels, -1, SCORE_MASK, borderType=cv2.BORDER_CONSTANT)


class SegmentSearch:
    """The grids and candidates of one segment over all approaches and rolls."""

    def __init__(self, segment: Segment, scene_points: np.ndarray, table: TablePlane | None,
                 approaches: list[np.ndarray], params: SearchParams):
        self.segment = segment
        self.table = table
        self.params = params
        self.frames: list[ApproachFrame] = []
        self.grids: list[list[RollGrid]] = []  # [approach][roll]
        self.filled: list[list[np.ndarray]] = []
        centroid = segment.points.mean(axis=0)
        for approach in approaches:
            frame = ApproachFrame.make(approach, _table_point_along(centroid, approach, table))
            base = base_grid(frame.to_frame(np.vstack([scene_points, segment.points])),
                             frame.to_frame(segment.points), params.cell, params.grid_size)
            rolls = [roll_grid(base, math.pi * k / params.rolls, params.cell, params.grid_size) for k in range(params.rolls)]
            self.frames.append(frame)
            self.grids.append(rolls)
            self.filled.append([fill_unknown(grid.heights, params.unknown_fill_radius) for grid in rolls])

    def candidates(self) -> Candidates:
        size = self.params.grid_size
        inner = np.zeros((size, size), dtype=bool)
        inner[HALF_WINDOW: size - WINDOW + HALF_WINDOW + 1, HALF_WINDOW: size - WINDOW + HALF_WINDOW + 1] = True
        parts: dict[str, list] = {key: [] for key in ("heights", "unknown", "approach", "roll", "row", "column")}
        for a, rolls in enumerate(self.grids):
            for k, grid in enumerate(rolls):
                rows, columns = np.nonzero(grid.occupied & inner)
                windows = sliding_window_view(self.filled[a][k], (WINDOW, WINDOW))
                unknown = sliding_window_view(np.isnan(grid.heights), (WINDOW, WINDOW))
                parts["heights"].append(windows[rows - HALF_WINDOW, columns - HALF_WINDOW])
                parts["unknown"].append(unknown[rows - HALF_WINDOW, columns - HALF_WINDOW])
                parts["approach"].append(np.full(len(rows), a))
                parts["roll"].append(np.full(len(rows), k))
                parts["row"].append(rows)
                parts["column"].append(columns)
        if not parts["row"] or sum(len(r) for r in parts["row"]) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return Candidates(np.zeros((0, WINDOW, WINDOW), np.float32), np.zeros((0, WINDOW, WINDOW), bool), empty, empty, empty, empty)
        return Candidates(**{key: np.concatenate(value) for key, value in parts.items()})

    def scores(self, candidates: Candidates, decision: np.ndarray) -> np.ndarray:
        """Integrated score of each candidate (positives 0..123, negatives below -123)."""
        score = np.empty(len(candidates))
        size = self.params.grid_size
        for a, rolls in enumerate(self.grids):
            for k in range(len(rolls)):
                chosen = np.flatnonzero((candidates.approach == a) & (candidates.roll == k))
                if len(chosen) == 0:
                    continue
                positive = np.zeros((size, size), dtype=bool)
                rows, columns = candidates.row[chosen], candidates.column[chosen]
                is_positive = decision[chosen] > 0
                positive[rows[is_positive], columns[is_positive]] = True
                integrated = integrated_scores(positive)[rows, columns]
                score[chosen] = np.where(is_positive, integrated, integrated - NEGATIVE_OFFSET)
        return score

    def geometry(self, candidates: Candidates, index: int, gripper: GripperLimits) -> GraspGeometry | None:
        """The pose of candidate ``index``; None when the object there is wider than the opening."""
        a, k = int(candidates.approach[index]), int(candidates.roll[index])
        i, j = int(candidates.row[index]), int(candidates.column[index])
        frame, grid, filled = self.frames[a], self.grids[a][k], self.filled[a][k]
        cell = self.params.cell
        top = float(filled[i - 1: i + 2, j - 1: j + 2].max())
        across = grid.cell_centres(np.array([i]), np.array([j]))
        table = float(frame.table_height(self.table, across)[0])
        height = min(max(top - 0.5 * gripper.finger_depth, table + self.params.table_clearance), top)

        # Width from the height profile across the closing line: the fingers go down where the
        # profile (the max over the rows the finger pads cover) drops below the fingertips.
        profile = filled[i - 1: i + 2].max(axis=0)
        blocked = profile > height
        reach = [0, 0]
        for side, step in enumerate((1, -1)):
            c = j + step
            while 0 <= c < len(profile) and blocked[c]:
                c += step
            if not 0 <= c < len(profile):
                return None
            reach[side] = abs(c - j)
        half = (max(reach) - 0.5) * cell
        width = 2 * half + self.params.width_margin
        if width > gripper.max_opening + cell / 2:
            return None
        width = min(width, gripper.max_opening)
        position = frame.to_base(np.array([across[0, 0], across[0, 1], height]))
        closing = frame.axes[:, :2] @ grid.closing
        return GraspGeometry(position, frame.approach, closing, float(width), top)


def _table_point_along(point: np.ndarray, approach: np.ndarray, table: TablePlane | None) -> np.ndarray:
    """Where the approach line through ``point`` meets the table: the approach frame's origin."""
    if table is None:
        return point.copy()
    rate = float(table.normal @ approach)
    if abs(rate) < 1e-6:
        return point.copy()
    t = -(float(table.normal @ point) + table.offset) / rate
    return point + t * np.asarray(approach, dtype=np.float64)
