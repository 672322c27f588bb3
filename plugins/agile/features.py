"""The classifier's view of a hand: occupancy images of its closing region in the hand frame.

Like AGILE's (occupancy of the closing region, 1 mm cells there) but coarse and split by
what the camera saw: seen points, the unseen backs (``hidden`` walls, zero normals), and
the seen normals' closing component per column; then a few scalars of the hand.
"""

from __future__ import annotations

import numpy as np

from .hands import Hand

GRID_X, GRID_Z = 10, 8  # cells across the opening, along the fingers
FEATURE_COUNT = 2 * GRID_X * GRID_Z + GRID_X + 7


def hand_features(hand: Hand, antipodal: tuple[int, int], handle_size: int, opening: float, depth: float) -> np.ndarray:
    points, normals = hand.closing_points, hand.closing_normals
    seen = np.linalg.norm(normals, axis=1) > 0.5
    edges = (np.linspace(-opening / 2, opening / 2, GRID_X + 1), np.linspace(-depth, 0.0, GRID_Z + 1))
    seen_image = _occupied(points[seen, 0], points[seen, 2], edges)
    hidden_image = _occupied(points[~seen, 0], points[~seen, 2], edges)
    column = np.clip(np.digitize(points[seen, 0], edges[0]) - 1, 0, GRID_X - 1)
    normal_sum = np.bincount(column, weights=normals[seen, 0], minlength=GRID_X)
    normal_count = np.bincount(column, minlength=GRID_X)
    normal_x = normal_sum / np.maximum(normal_count, 1)
    scalars = [
        hand.width / opening,
        hand.bite / depth,
        float(np.clip(-hand.approach[2], -1.0, 1.0)),
        min(antipodal[0], 10) / 10,
        min(antipodal[1], 10) / 10,
        min(handle_size, 10) / 10,
        min(int(seen.sum()), 300) / 300,
    ]
    return np.concatenate([seen_image.ravel(), hidden_image.ravel(), normal_x, scalars]).astype(np.float64)


def _occupied(x: np.ndarray, z: np.ndarray, edges: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(GRID_X, GRID_Z): cells holding a point, binned as np.histogram2d bins (the last edge
    inclusive, points outside dropped), without its overhead."""
    image = np.zeros((len(edges[0]) - 1, len(edges[1]) - 1), dtype=bool)
    cells = []
    for values, bounds in ((x, edges[0]), (z, edges[1])):
        cell = np.searchsorted(bounds, values, side="right")
        cell[values == bounds[-1]] -= 1
        cells.append(cell - 1)
    inside = (cells[0] >= 0) & (cells[0] < image.shape[0]) & (cells[1] >= 0) & (cells[1] < image.shape[1])
    image[cells[0][inside], cells[1][inside]] = True
    return image
