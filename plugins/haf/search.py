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
_WINDOW_OFFSETS = np.arange(WINDOW)
_FINGER_ROWS = np.ones((3, 1), np.uint8)  # the finger pads (2.1 cm) cover about three 1 cm rows
_THREE_COLUMNS = np.ones((1, 3), np.uint8)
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
    """Every candidate of a segment the gripper can close around, one row each."""

    heights: np.ndarray  # (C, 14, 14) float32 windows, unknown cells filled
    unknown: np.ndarray  # (C, 14, 14) bool
    approach: np.ndarray  # (C,) index into the search's approaches
    roll: np.ndarray  # (C,) index into the rolls
    row: np.ndarray  # (C,) cell of the roll grid
    column: np.ndarray
    grasp_height: np.ndarray  # (C,) fingertips, along the approach frame's up, m
    width: np.ndarray  # (C,) opening, m

    def __len__(self) -> int:
        return len(self.row)


@dataclass(frozen=True)
class GraspGeometry:
    position: np.ndarray
    approach: np.ndarray
    closing_axis: np.ndarray
    width: float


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

    def candidates(self, gripper: GripperLimits) -> Candidates:
        """Object cells of every roll with a full window around them, where the fingers fit."""
        size = self.params.grid_size
        inner = np.zeros((size, size), dtype=bool)
        inner[HALF_WINDOW: size - WINDOW + HALF_WINDOW + 1, HALF_WINDOW: size - WINDOW + HALF_WINDOW + 1] = True
        parts: dict[str, list] = {key: [] for key in Candidates.__dataclass_fields__}
        for a, rolls in enumerate(self.grids):
            for k, grid in enumerate(rolls):
                rows, columns = np.nonzero(grid.occupied & inner)
                filled = self.filled[a][k]
                grasp_height, width = self._fingers(a, grid, filled, rows, columns, gripper)
                fits = np.isfinite(width)
                rows, columns = rows[fits], columns[fits]
                window_rows = (rows - HALF_WINDOW)[:, None, None] + _WINDOW_OFFSETS[None, :, None]
                window_columns = (columns - HALF_WINDOW)[:, None, None] + _WINDOW_OFFSETS[None, None, :]
                parts["heights"].append(filled[window_rows, window_columns])
                parts["unknown"].append(np.isnan(grid.heights)[window_rows, window_columns])
                parts["approach"].append(np.full(len(rows), a))
                parts["roll"].append(np.full(len(rows), k))
                parts["row"].append(rows)
                parts["column"].append(columns)
                parts["grasp_height"].append(grasp_height[fits])
                parts["width"].append(width[fits])
        if not parts["row"]:
            empty = np.zeros(0)
            return Candidates(np.zeros((0, WINDOW, WINDOW), np.float32), np.zeros((0, WINDOW, WINDOW), bool),
                              *(empty.astype(np.int64),) * 4, empty, empty)
        return Candidates(**{key: np.concatenate(value) for key, value in parts.items()})

    def _fingers(self, a: int, grid: RollGrid, filled: np.ndarray, rows: np.ndarray, columns: np.ndarray,
                 gripper: GripperLimits) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip height and opening of candidates; the opening is inf where the object is wider.

        The fingertips go half a finger below the local top (the 3 x 3 cells' highest), no lower
        than the table allows.  The opening comes from the height profile across the closing line
        (the max over the three rows the finger pads cover): each finger goes down at the first
        column on its side where the profile is below the fingertips; the fingers close
        symmetrically, so the farther side sets the opening.
        """
        cell = self.params.cell
        band_grid = cv2.dilate(filled, _FINGER_ROWS, borderType=cv2.BORDER_REPLICATE)  # max over rows r-1..r+1
        top = cv2.dilate(band_grid, _THREE_COLUMNS, borderType=cv2.BORDER_REPLICATE)[rows, columns]
        table = self.frames[a].table_height(self.table, grid.cell_centres(rows, columns)) if len(rows) else np.zeros(0)
        height = np.minimum(np.maximum(top - 0.5 * gripper.finger_depth, table + self.params.table_clearance), top)
        band = band_grid[rows]  # (C, size)
        free = band <= height[:, None]
        index = np.arange(band.shape[1])[None, :]
        right = np.where(free & (index > columns[:, None]), index, band.shape[1] + 100).min(axis=1)
        left = np.where(free & (index < columns[:, None]), index, -100).max(axis=1)
        reach = np.maximum(right - columns, columns - left)
        width = 2 * (reach - 0.5) * cell + self.params.width_margin
        # Up to half a cell over the opening is the grid's rounding: such grasps are kept, at the opening.
        fits = (width <= gripper.max_opening + cell / 2) & (right < band.shape[1]) & (left >= 0)
        return height, np.where(fits, np.minimum(width, gripper.max_opening), np.inf)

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

    def geometry(self, candidates: Candidates, index: int) -> GraspGeometry:
        """The pose of candidate ``index``."""
        a, k = int(candidates.approach[index]), int(candidates.roll[index])
        frame, grid = self.frames[a], self.grids[a][k]
        across = grid.cell_centres(candidates.row[index: index + 1], candidates.column[index: index + 1])[0]
        position = frame.to_base(np.array([across[0], across[1], candidates.grasp_height[index]]))
        closing = frame.axes[:, :2] @ grid.closing
        return GraspGeometry(position, frame.approach, closing, float(candidates.width[index]))


def _table_point_along(point: np.ndarray, approach: np.ndarray, table: TablePlane | None) -> np.ndarray:
    """Where the approach line through ``point`` meets the table: the approach frame's origin."""
    if table is None:
        return point.copy()
    rate = float(table.normal @ approach)
    if abs(rate) < 1e-6:
        return point.copy()
    t = -(float(table.normal @ point) + table.offset) / rate
    return point + t * np.asarray(approach, dtype=np.float64)
