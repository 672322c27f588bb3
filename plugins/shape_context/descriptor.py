"""Shape context (Belongie et al.; 002 §III): log-polar histograms of where the other outline
points lie, and a fixed-length, rotation- and scale-invariant descriptor from them.

Each outline point's histogram counts the other points in ``angular_bins`` x ``radial_bins``
log-polar bins.  Angles are measured from the outline's tangent at the point, so turning the
shape turns the tangent with it (rotation invariance); distances are divided by the mean
distance between outline points (scale invariance).

The descriptor is a bag of features: every point's histogram is assigned to the words of a small
codebook (k-means over training histograms), softly (weights falling off as a Gaussian of the
squared distance, with the width learnt with the codebook, so a histogram between two words
does not flip from one to the other with a pixel of contour noise), and the descriptor is the
points' mean assignment: the share of the outline per word.  Why this and not e.g. sorted moments: it keeps what a shape context is for -- which
*kinds* of local configurations an outline has (a box has corners, a cup seen from above has a
handle bump, a round rim has neither) -- while forgetting where on the outline they are, which
is what makes it independent of the contour's start point and of the object's yaw.
"""

from __future__ import annotations

import numpy as np

ANGULAR_BINS = 8  # as 002
RADIAL_BINS = 5
INNER_RADIUS, OUTER_RADIUS = 0.125, 2.0  # of the mean distance between outline points (Belongie et al.)


def _radial_edges(radial_bins: int) -> np.ndarray:
    return np.geomspace(INNER_RADIUS, OUTER_RADIUS, radial_bins + 1)[1:-1]


_RADIAL_EDGES = _radial_edges(RADIAL_BINS)


def shape_contexts(points: np.ndarray, angular_bins: int = ANGULAR_BINS, radial_bins: int = RADIAL_BINS) -> np.ndarray:
    """(N, angular_bins * radial_bins) histograms of the closed outline ``points`` (N, 2), each summing to 1."""
    count = len(points)
    offsets = points[None, :, :] - points[:, None, :]  # [i, j]: from point i to point j
    distances = np.linalg.norm(offsets, axis=2)
    others = ~np.eye(count, dtype=bool)
    scale = distances[others].mean()
    if not scale > 0:
        raise ValueError("outline points all coincide")
    tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    heading = np.arctan2(tangent[:, 1], tangent[:, 0])
    angles = np.mod(np.arctan2(offsets[..., 1], offsets[..., 0]) - heading[:, None], 2 * np.pi)
    angle_bin = np.minimum((angles * (angular_bins / (2 * np.pi))).astype(np.int64), angular_bins - 1)
    # Log-spaced radii; nearer than the inner one counts in the first bin, farther than the outer in the last.
    edges = _RADIAL_EDGES if radial_bins == RADIAL_BINS else _radial_edges(radial_bins)
    radial_bin = np.searchsorted(edges, distances / scale)
    bins = angle_bin * radial_bins + radial_bin + (np.arange(count) * angular_bins * radial_bins)[:, None]
    histograms = np.bincount(bins[others], minlength=count * angular_bins * radial_bins).astype(np.float64)
    return histograms.reshape(count, angular_bins * radial_bins) / (count - 1)


def squared_distances(histograms: np.ndarray, codebook: np.ndarray) -> np.ndarray:
    """(N, K) squared Euclidean distance of every histogram to every word."""
    squared = (histograms ** 2).sum(axis=1)[:, None] - 2 * histograms @ codebook.T + (codebook ** 2).sum(axis=1)[None, :]
    return np.maximum(squared, 0.0)


def bag_of_words(histograms: np.ndarray, codebook: np.ndarray, width: float) -> np.ndarray:
    """(K,) the histograms' mean soft assignment to the codebook's K words; ``width`` is the squared
    distance at which a word's weight falls to exp(-1/2) of the nearest one's."""
    distances = squared_distances(histograms, codebook)
    weights = np.exp(-(distances - distances.min(axis=1, keepdims=True)) / (2 * width))
    return (weights / weights.sum(axis=1, keepdims=True)).mean(axis=0)
