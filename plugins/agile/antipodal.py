"""The geometric antipodal test on the closing region's points, in the hand frame (x = closing).

A contact point on the left (-x) side must have its outward normal within the friction
cone of -x, and one on the right within that of +x; only points within ``extremal`` of
the region's ends count, since only those touch a finger.  Seen from one camera the far
side usually has no points at all: such a hand is half antipodal at best, which the score
says rather than hides.
"""

from __future__ import annotations

import math

import numpy as np


def antipodal_counts(
    points: np.ndarray, normals: np.ndarray, friction_deg: float, extremal: float
) -> tuple[int, int]:
    """Points on the left and on the right end of the closing region that a finger could push
    without slipping.  ``points`` and ``normals`` are in the hand frame (x = closing axis)."""
    if len(points) == 0:
        return 0, 0
    cos_cone = math.cos(math.radians(friction_deg))
    x = points[:, 0]
    left = (x <= x.min() + extremal) & (normals[:, 0] <= -cos_cone)
    right = (x >= x.max() - extremal) & (normals[:, 0] >= cos_cone)
    return int(left.sum()), int(right.sum())


def is_antipodal(counts: tuple[int, int], min_points: int) -> bool:
    return min(counts) >= min_points
