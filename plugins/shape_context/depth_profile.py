"""The second feature group: how high the object is inside its outline, relative to the table.

From above, a plate and a bowl have the same round outline; what tells them apart is height:
how tall the object stands, how its points spread over heights (a cup's rim high and its
inside low, a bottle's cap high and its shoulders lower) and how height changes from the
middle of the footprint to its edge (a bowl dips in the middle, a box is flat).  These are
metric (metres), unlike the outline: the camera gives real heights, and size is part of a class.
"""

from __future__ import annotations

import numpy as np

HEIGHT_BINS = 8
RINGS = 4
FEATURES = 2 + HEIGHT_BINS + RINGS


def _upper(values: np.ndarray) -> float:
    """The 95th percentile (nearest rank): robust to a few stray points, and a partition, not a sort."""
    rank = min(len(values) - 1, int(0.95 * len(values)))
    return float(np.partition(values, rank)[rank])


def depth_profile(points: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """(FEATURES,) features of a segment's base-frame ``points`` and their ``heights`` above the table:
    top height (m), footprint radius (m), the share of points per height band (of the top height),
    and the mean height (of the top) in rings from the footprint's centre to its edge."""
    top = _upper(heights)
    if not top > 0:
        return np.zeros(FEATURES)
    xy = points[:, :2]
    centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
    radii = np.hypot(xy[:, 0] - centre[0], xy[:, 1] - centre[1])
    footprint = _upper(radii)
    relative = np.clip(heights / top, 0.0, 1.0 - 1e-9)
    bands = np.bincount((relative * HEIGHT_BINS).astype(np.int64), minlength=HEIGHT_BINS) / len(heights)
    ring = np.minimum((radii / max(footprint, 1e-6) * RINGS).astype(np.int64), RINGS - 1)
    sums = np.bincount(ring, weights=relative, minlength=RINGS)
    counts = np.bincount(ring, minlength=RINGS)
    # An empty ring (a plate's well below the segmentation's height cut) reads as height 0.
    rings = np.divide(sums, counts, out=np.zeros(RINGS), where=counts > 0)
    return np.concatenate([[top, footprint], bands, rings])
