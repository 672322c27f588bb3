"""The score of a hand, in [0, 1]:

    score = (0.4 + 0.6 * antipodal) * (0.5 + 0.5 * handle) * (0.7 + 0.3 * cos(tilt))

- ``antipodal`` in [0, 1]: contact points in the friction cone on each side of the closing
  region, each side capped at ``min_antipodal_points`` and the two averaged.  One camera
  rarely sees both sides, so a half-antipodal hand keeps 0.7 of the factor, not zero.
- ``handle`` in [0, 1]: hands in the same handle, capped at ``handle_full``; a lone hand
  (often on noise or an edge) keeps half.
- ``tilt``: angle between the approach and straight down; a side grasp keeps 0.7, since
  the arm reaches it less easily, but is not ruled out (standing objects need it).

With a classifier (``model`` parameter) the detector multiplies this by its probability
that the hand lifts the object.
"""

from __future__ import annotations

import numpy as np


def antipodal_support(counts: np.ndarray, min_points: int) -> np.ndarray:
    """(N,) from (N, 2) per-side counts."""
    return np.minimum(counts, min_points).mean(axis=1) / min_points


def hand_scores(
    antipodal: np.ndarray, handle_sizes: np.ndarray, handle_full: int, approaches: np.ndarray
) -> np.ndarray:
    handle = np.minimum(handle_sizes, handle_full) / handle_full
    cos_tilt = np.clip(-approaches[:, 2], 0.0, 1.0)
    return (0.4 + 0.6 * antipodal) * (0.5 + 0.5 * handle) * (0.7 + 0.3 * cos_tilt)
