"""Height Accumulated Features of a 14 x 14 window around a candidate grasp centre.

A HAF feature is a weighted sum of the height sums of 2-4 axis-aligned
rectangles of the window; the sums come from the window's integral image, so
each rectangle costs four look-ups whatever its size.  Because a feature is
linear in the integral image, a whole set of features is one sparse matrix
(``integral window`` (225) -> features), applied to every candidate at once.

* HAF features are drawn at random (:func:`random_features`), mostly "this
  inner rectangle is higher than the one around it" with weights that balance
  (sum of weight x area = 0), as the paper does; training keeps a few hundred.
* Symmetry features (SHAF): three bands across the closing axis (columns);
  ``min(mid - left, mid - right)`` of their mean heights when the middle band
  is higher than both sides, else -1 -- the "object between two free finger
  slots" shape.
* Unknown-share features: the share of hidden cells under each finger slot
  and in the middle (columns run along the closing axis).

Heights are relative (:func:`relative_heights`): the window's heights minus the
local top at its centre, clipped to a band around it.  The fingers only ever
reach a few centimetres below the top, so a 20 cm bottle's window looks like a
6 cm box's with the table far below, and a model trained mostly on low objects
still recognises the same "top between two free slots" on a tall one (with
absolute heights its features fell outside everything the SVM had seen).

Window convention: rows ``i-7 .. i+6`` and columns ``j-7 .. j+6`` of a roll
grid around the candidate cell ``(i, j)``; the fingers close along the columns.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse

WINDOW = 14
HALF_WINDOW = 7  # the window is rows i-7 .. i+6
INTEGRAL = WINDOW + 1
MAX_REGIONS = 4
SYMMETRY_TOLERANCE = 1e-6  # m: equal bands differ by rounding, and equal is not higher
UNKNOWN_BANDS = ((0, 4), (4, 10), (10, 14))  # columns: left finger slot, middle, right finger slot
CENTRE = slice(HALF_WINDOW - 1, HALF_WINDOW + 2)  # the 3 x 3 cells whose highest is the local top (search._fingers)


@dataclass(frozen=True, eq=False)
class FeatureSet:
    """HAF rectangles and weights plus symmetry bands.  Rectangles are half-open ``(r0, r1, c0, c1)``."""

    rectangles: np.ndarray  # (F, 4, 4) int16, rows r0 r1 cols c0 c1; unused regions have weight 0
    weights: np.ndarray  # (F, 4) float64
    bands: np.ndarray  # (S, 6) int16: rows r0 r1, column edges b0 b1 b2 b3 -> bands [b0,b1) [b1,b2) [b2,b3)

    @classmethod
    def of(cls, rectangles, weights, bands) -> "FeatureSet":
        rectangles = np.asarray(rectangles, dtype=np.int16).reshape(-1, MAX_REGIONS, 4)
        weights = np.asarray(weights, dtype=np.float64).reshape(-1, MAX_REGIONS)
        bands = np.asarray(bands, dtype=np.int16).reshape(-1, 6)
        check_geometry(rectangles, weights, bands)
        return cls(rectangles, weights, bands)

    @property
    def haf_count(self) -> int:
        return len(self.rectangles)

    @property
    def count(self) -> int:
        return len(self.rectangles) + len(self.bands) + len(UNKNOWN_BANDS)

    def subset(self, haf_indices: np.ndarray) -> "FeatureSet":
        return FeatureSet.of(self.rectangles[haf_indices], self.weights[haf_indices], self.bands)

    @cached_property
    def _haf_matrix(self) -> scipy.sparse.csr_matrix:
        return _rectangle_matrix(self.rectangles, self.weights)

    @cached_property
    def _band_matrix(self) -> scipy.sparse.csr_matrix:
        """Mean height of each band: (225, 3 S)."""
        rows = self.bands[:, 0:2]
        edges = self.bands[:, 2:6]
        rectangles, weights = [], []
        for (r0, r1), (b0, b1, b2, b3) in zip(rows.tolist(), edges.tolist()):
            for c0, c1 in ((b0, b1), (b1, b2), (b2, b3)):
                rectangles.append([(r0, r1, c0, c1)] + [(0, 0, 0, 0)] * (MAX_REGIONS - 1))
                weights.append([1.0 / ((r1 - r0) * (c1 - c0)), 0.0, 0.0, 0.0])
        return _rectangle_matrix(np.asarray(rectangles, np.int16).reshape(-1, MAX_REGIONS, 4), np.asarray(weights).reshape(-1, MAX_REGIONS))

    def compute(self, heights: np.ndarray, unknown: np.ndarray) -> np.ndarray:
        """Features of windows ``heights`` (C, 14, 14) (unknown cells already filled) -> (C, count)."""
        flat = integral_windows(heights).reshape(len(heights), -1)
        haf = np.asarray((self._haf_matrix.T @ flat.T).T)
        means = np.asarray((self._band_matrix.T @ flat.T).T).reshape(len(heights), -1, 3)
        left, middle, right = means[:, :, 0], means[:, :, 1], means[:, :, 2]
        contrast = np.minimum(middle - left, middle - right)
        symmetric = np.where(contrast > SYMMETRY_TOLERANCE, contrast, -1.0)
        unknown = np.asarray(unknown, dtype=np.float64)
        shares = np.column_stack([unknown[:, :, c0:c1].mean(axis=(1, 2)) for c0, c1 in UNKNOWN_BANDS])
        return np.hstack([haf, symmetric, shares])


def relative_heights(heights: np.ndarray, below: float, above: float) -> np.ndarray:
    """Windows (C, 14, 14) minus each one's local top (highest of its centre 3 x 3), clipped to [-below, above] m."""
    heights = np.asarray(heights, dtype=np.float32)
    top = heights[:, CENTRE, CENTRE].max(axis=(1, 2))
    return np.clip(heights - top[:, None, None], -below, above)


def integral_windows(heights: np.ndarray) -> np.ndarray:
    """(C, 14, 14) -> (C, 15, 15) integral images with a zero first row and column."""
    heights = np.asarray(heights, dtype=np.float64)
    integral = np.zeros((len(heights), INTEGRAL, INTEGRAL))
    integral[:, 1:, 1:] = heights.cumsum(axis=1).cumsum(axis=2)
    return integral


def _rectangle_matrix(rectangles: np.ndarray, weights: np.ndarray) -> scipy.sparse.csr_matrix:
    """(225, F): column f holds feature f's +-weights at its rectangles' four integral corners."""
    count = len(rectangles)
    r0, r1, c0, c1 = (rectangles[:, :, k].astype(np.int64) for k in range(4))
    corners = [(r1, c1, 1.0), (r0, c1, -1.0), (r1, c0, -1.0), (r0, c0, 1.0)]
    rows = np.concatenate([(r * INTEGRAL + c).ravel() for r, c, _ in corners])
    values = np.concatenate([(sign * weights).ravel() for _, _, sign in corners])
    columns = np.tile(np.repeat(np.arange(count), MAX_REGIONS), 4)
    return scipy.sparse.csr_matrix((values, (rows, columns)), shape=(INTEGRAL * INTEGRAL, count))


def check_geometry(rectangles: np.ndarray, weights: np.ndarray, bands: np.ndarray) -> None:
    """Refuse rectangles or bands outside the window or empty (a corrupt model)."""
    if len(rectangles) != len(weights):
        raise ValueError(f"{len(rectangles)} rectangle sets but {len(weights)} weight rows")
    if not np.all(np.isfinite(weights)):
        raise ValueError("feature weights are not all finite")
    used = weights != 0
    r0, r1, c0, c1 = (rectangles[:, :, k] for k in range(4))
    valid = (0 <= r0) & (r0 < r1) & (r1 <= WINDOW) & (0 <= c0) & (c0 < c1) & (c1 <= WINDOW)
    if np.any(used & ~valid):
        raise ValueError("a feature rectangle lies outside the 14 x 14 window or is empty")
    if len(bands):
        b = bands.astype(np.int64)
        if np.any((b[:, 0] < 0) | (b[:, 0] >= b[:, 1]) | (b[:, 1] > WINDOW)):
            raise ValueError("a symmetry band's rows lie outside the window")
        if np.any((b[:, 2] < 0) | (b[:, 2] >= b[:, 3]) | (b[:, 3] >= b[:, 4]) | (b[:, 4] >= b[:, 5]) | (b[:, 5] > WINDOW)):
            raise ValueError("a symmetry band's column edges are not increasing inside the window")


def _random_rectangle(rng: np.random.Generator, min_size: int = 1, inside: tuple[int, int, int, int] | None = None):
    r_lo, r_hi, c_lo, c_hi = inside or (0, WINDOW, 0, WINDOW)
    height = int(rng.integers(min_size, r_hi - r_lo + 1))
    width = int(rng.integers(min_size, c_hi - c_lo + 1))
    r0 = int(rng.integers(r_lo, r_hi - height + 1))
    c0 = int(rng.integers(c_lo, c_hi - width + 1))
    return (r0, r0 + height, c0, c0 + width)


def _area(rectangle) -> int:
    return (rectangle[1] - rectangle[0]) * (rectangle[3] - rectangle[2])


def random_features(count: int, rng: np.random.Generator, inner_share: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random HAF features: (rectangles (F, 4, 4), weights (F, 4)).

    Weights are per cell (divided by the area), so a feature is a combination of
    mean heights in metres.  ``inner_share`` of them are "inner higher than the
    surrounding rectangle" (balanced, maybe with a balanced pair added); the rest
    are 2-4 rectangles with random weights, not necessarily balanced.
    """
    rectangles = np.zeros((count, MAX_REGIONS, 4), dtype=np.int16)
    weights = np.zeros((count, MAX_REGIONS))
    for f in range(count):
        chosen: list[tuple[int, int, int, int]] = []
        if rng.random() < inner_share:
            outer = _random_rectangle(rng, min_size=3)
            inner = _random_rectangle(rng, min_size=1, inside=outer)
            if inner == outer:
                inner = (outer[0] + 1, outer[1] - 1, outer[2] + 1, outer[3] - 1)
            chosen = [inner, outer]
            values = [1.0, -1.0]
            if rng.random() < 0.3:  # a second, smaller contrast elsewhere
                extra_outer = _random_rectangle(rng, min_size=3)
                extra_inner = _random_rectangle(rng, min_size=1, inside=extra_outer)
                if extra_inner != extra_outer:
                    strength = float(rng.uniform(0.2, 1.0)) * (1 if rng.random() < 0.5 else -1)
                    chosen += [extra_inner, extra_outer]
                    values += [strength, -strength]
        else:
            regions = int(rng.integers(2, MAX_REGIONS + 1))
            chosen = [_random_rectangle(rng) for _ in range(regions)]
            values = list(rng.uniform(-1.0, 1.0, size=regions))
        for k, (rectangle, value) in enumerate(zip(chosen, values)):
            rectangles[f, k] = rectangle
            weights[f, k] = value / _area(rectangle)
    return rectangles, weights


def symmetry_bands() -> np.ndarray:
    """The 21 symmetry features' bands: middle bands of 2-8 columns centred in the window, over
    three row spans, sides reaching the window's edges."""
    bands = []
    for r0, r1 in ((0, WINDOW), (3, 11), (5, 9)):
        for middle in (2, 3, 4, 5, 6, 7, 8):
            b1 = (WINDOW - middle) // 2
            bands.append((r0, r1, 0, b1, b1 + middle, WINDOW))
    return np.asarray(bands, dtype=np.int16)

