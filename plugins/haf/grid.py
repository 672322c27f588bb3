"""Height grids: what the hand sees looking down one approach direction.

For an approach ``a`` (the direction the hand moves, pointing down at the
table) the cloud is expressed in an *approach frame*: ``up = -a`` and two axes
across it.  A height is measured along ``up`` from the table point under the
object's centre, so for the vertical approach it is the height above the table.

The cloud is first binned into a fine square *base grid* (half a cell) around
the centre; each roll of the gripper about the approach then samples its
1 cm grid from it (the max of the 2 x 2 fine cells under each coarse cell),
which is far cheaper than re-binning the points twelve times.

Cells no point fell in are *unknown* (NaN), not holes: the camera saw the table
wherever the table is free, so a cell with nothing in it was hidden, typically in
the shadow of a taller object.  :func:`fill_unknown` continues the lower
surface next to it, and the features get each finger slot's unknown share, so
the classifier learns how far to trust what was not seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np

from grasp_daemon.types import Segmentation, TablePlane

SUBCELLS = 2  # fine cells per coarse cell along each axis
POINTS_PER_FINE_CELL = 2  # along each axis: neighbouring grid points at most half a fine cell apart


@dataclass(frozen=True)
class ApproachFrame:
    """Orthonormal frame of one approach: ``axes`` columns are (across_1, across_2, up), ``origin`` on the table."""

    approach: np.ndarray  # (3,) unit, towards the table
    axes: np.ndarray  # (3, 3)
    origin: np.ndarray  # (3,) base frame: the table point under the object's centre

    @classmethod
    def make(cls, approach: np.ndarray, origin: np.ndarray) -> "ApproachFrame":
        approach = np.asarray(approach, dtype=np.float64)
        approach = approach / np.linalg.norm(approach)
        up = -approach
        # across_1 is base x made perpendicular to the approach, so the vertical frame is the base frame.
        helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        across_1 = helper - up * float(helper @ up)
        across_1 /= np.linalg.norm(across_1)
        across_2 = np.cross(up, across_1)
        return cls(approach=approach, axes=np.column_stack([across_1, across_2, up]), origin=np.asarray(origin, float))

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) base-frame points -> (N, 3) approach-frame coordinates (across_1, across_2, height)."""
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.axes

    def to_base(self, coordinates: np.ndarray) -> np.ndarray:
        return self.origin + np.asarray(coordinates, dtype=np.float64) @ self.axes.T

    def table_height(self, table: TablePlane | None, across: np.ndarray) -> np.ndarray:
        """Height (along up) of the table plane above approach-frame points ``across`` (K, 2)."""
        across = np.atleast_2d(across)
        if table is None:
            return np.zeros(len(across))
        base = self.origin + across @ self.axes[:, :2].T
        rate = float(table.normal @ self.axes[:, 2])
        if abs(rate) < 1e-6:  # looking along the table: it is never under the hand
            return np.full(len(across), -np.inf)
        return -(base @ table.normal + table.offset) / rate


def tilted_approaches(tilt_deg: float, azimuths: int) -> list[np.ndarray]:
    """Straight down, then ``azimuths`` approaches tilted ``tilt_deg`` from vertical, evenly around."""
    approaches = [np.array([0.0, 0.0, -1.0])]
    tilt = math.radians(tilt_deg)
    for k in range(azimuths):
        azimuth = 2 * math.pi * k / azimuths
        approaches.append(np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), -math.cos(tilt)]))
    return approaches


def grid_cloud(segmentation: Segmentation, cell: float) -> np.ndarray:
    """(N, 3) base-frame points the height grids are binned from.

    The scene cloud is for collision checks and keeps one pixel per ~5 mm block: about one
    point per fine cell, so many fine cells of the table around an object would catch none and
    read as unknown (hidden).  The organized cloud, when the segmenter made one, is sampled
    instead with a pixel stride that leaves about ``POINTS_PER_FINE_CELL`` points per fine
    cell along each axis at the median depth, so a cell is unknown only where the camera did
    not see.
    """
    organized = segmentation.organized
    if organized is None or not organized.valid.any():
        return segmentation.scene.points
    stride = _pixel_stride(organized.points, organized.valid, cell / SUBCELLS / POINTS_PER_FINE_CELL)
    valid = organized.valid[::stride, ::stride]
    return organized.points[::stride, ::stride][valid].astype(np.float64)


def _pixel_stride(points: np.ndarray, valid: np.ndarray, spacing: float) -> int:
    """Pixel stride that puts neighbouring points about ``spacing`` apart (median over the frame)."""
    rows = slice(None, None, 8)
    both = valid[rows, 1:] & valid[rows, :-1]
    steps = np.linalg.norm(points[rows, 1:] - points[rows, :-1], axis=-1)[both]
    if len(steps) == 0:
        return 1
    return max(1, round(spacing / float(np.median(steps))))


@dataclass(frozen=True, eq=False)
class BaseGrid:
    """Fine max-height grid in one approach frame, square, centred on the frame's origin."""

    heights: np.ndarray  # (M, M) float32, NaN = unknown
    occupied: np.ndarray  # (M, M) bool: the object's own points fell here
    fine_cell: float  # m

    @property
    def half_extent(self) -> float:
        return 0.5 * self.heights.shape[0] * self.fine_cell

    @cached_property
    def flat_for_max(self) -> np.ndarray:
        """Heights with unknown as -inf, flattened: what the roll grids take maxima of."""
        return np.nan_to_num(self.heights, nan=-np.inf).ravel()


def base_grid(coordinates: np.ndarray, object_coordinates: np.ndarray, cell: float, size: int) -> BaseGrid:
    """Bin approach-frame points; big enough that every roll of a ``size`` x ``size`` grid fits inside."""
    fine = cell / SUBCELLS
    # A multiple of 2 coarse cells, so that the fine cells tile the unrotated coarse grid exactly.
    block = 2 * SUBCELLS
    cells = block * (int(math.ceil(size * SUBCELLS * math.sqrt(2) / block)) + 1)
    half = 0.5 * cells * fine
    heights = np.full(cells * cells, -np.inf, dtype=np.float32)
    index = _cell_index(coordinates, half, fine, cells)
    inside = index >= 0
    np.maximum.at(heights, index[inside], coordinates[inside, 2].astype(np.float32))
    heights[np.isneginf(heights)] = np.nan
    occupied = np.zeros(cells * cells, dtype=bool)
    object_index = _cell_index(object_coordinates, half, fine, cells)
    occupied[object_index[object_index >= 0]] = True
    return BaseGrid(heights.reshape(cells, cells), occupied.reshape(cells, cells), fine)


def _cell_index(coordinates: np.ndarray, half: float, fine: float, cells: int) -> np.ndarray:
    """Flat fine-cell index of each point (row = across_2, column = across_1); -1 outside."""
    column = np.floor((coordinates[:, 0] + half) / fine).astype(np.int64)
    row = np.floor((coordinates[:, 1] + half) / fine).astype(np.int64)
    inside = (column >= 0) & (column < cells) & (row >= 0) & (row < cells)
    return np.where(inside, row * cells + column, -1)


@dataclass(frozen=True, eq=False)
class RollGrid:
    """The ``size`` x ``size`` grid of one gripper roll.  Columns run along the closing axis."""

    heights: np.ndarray  # (size, size) float32, NaN = unknown
    occupied: np.ndarray  # (size, size) bool, the object is in this cell
    roll: float  # rad, closing axis = cos(roll) across_1 + sin(roll) across_2
    cell: float

    @property
    def closing(self) -> np.ndarray:
        """Closing axis in approach-frame (across_1, across_2) coordinates."""
        return np.array([math.cos(self.roll), math.sin(self.roll)])

    @property
    def side(self) -> np.ndarray:
        """Along the finger plates (rows run along it)."""
        return np.array([-math.sin(self.roll), math.cos(self.roll)])

    def cell_centres(self, rows: np.ndarray, columns: np.ndarray) -> np.ndarray:
        """(K, 2) approach-frame across coordinates of cells (row, column)."""
        size = self.heights.shape[0]
        along = (np.asarray(columns) - (size - 1) / 2) * self.cell
        across = (np.asarray(rows) - (size - 1) / 2) * self.cell
        return along[:, None] * self.closing + across[:, None] * self.side


@lru_cache(maxsize=64)
def _roll_samples(roll: float, fine_cell: float, base_cells: int, size: int) -> np.ndarray:
    """Flat base-grid index of each fine sample under a ``size`` x ``size`` grid rotated by ``roll``
    (the same for every cloud, so computed once)."""
    fine_size = size * SUBCELLS
    offsets = (np.arange(fine_size) - (fine_size - 1) / 2) * fine_cell
    along, across = np.meshgrid(offsets, offsets)  # along: columns (closing), across: rows
    c, s = math.cos(roll), math.sin(roll)
    half = 0.5 * base_cells * fine_cell
    column = np.floor((along * c - across * s + half) / fine_cell).astype(np.int64)
    row = np.floor((along * s + across * c + half) / fine_cell).astype(np.int64)
    return np.clip(row, 0, base_cells - 1) * base_cells + np.clip(column, 0, base_cells - 1)  # (fine, fine)


def roll_grid(base: BaseGrid, roll: float, cell: float, size: int) -> RollGrid:
    """Sample the base grid under a grid rotated by ``roll``: each cell the max of its fine cells."""
    samples = _roll_samples(roll, base.fine_cell, base.heights.shape[0], size)
    # Max over each cell's SUBCELLS x SUBCELLS fine samples as elementwise maxima of strided views
    # (much faster than a reduction over two non-contiguous axes).
    fine_heights = base.flat_for_max[samples]
    fine_occupied = base.occupied.ravel()[samples]
    heights = fine_heights[0::SUBCELLS, 0::SUBCELLS].copy()
    occupied = fine_occupied[0::SUBCELLS, 0::SUBCELLS].copy()
    for dr in range(SUBCELLS):
        for dc in range(SUBCELLS):
            np.maximum(heights, fine_heights[dr::SUBCELLS, dc::SUBCELLS], out=heights)
            occupied |= fine_occupied[dr::SUBCELLS, dc::SUBCELLS]
    heights[np.isneginf(heights)] = np.nan
    return RollGrid(heights, occupied, roll, cell)


def fill_unknown(heights: np.ndarray, radius: int) -> np.ndarray:
    """Unknown cells take the lowest seen height within ``radius`` cells; cells with nothing seen that
    close take the grid's lowest seen height.

    A cell is hidden because something taller stands between it and the camera, so the hidden
    surface most likely continues the *lower* surface next to it (the table behind an object, not
    the object's top).  That differs from a hole: a depth dropout inside an object's top face is
    filled with the top's height, where the original read it as the table.
    """
    unknown = np.isnan(heights)
    if not unknown.any():
        return heights
    if unknown.all():
        return np.zeros_like(heights)
    seen = np.where(unknown, np.float32(1e6), heights).astype(np.float32)
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    nearby = cv2.erode(seen, kernel)
    filled = np.where(unknown, nearby, heights)
    return np.where(filled >= 1e5, np.nanmin(heights), filled).astype(np.float32)
