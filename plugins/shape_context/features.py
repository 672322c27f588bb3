"""A segment's feature vector: the outline group (bag of shape-context words) and the depth group."""

from __future__ import annotations

import numpy as np

from grasp_daemon.types import Segment, TablePlane
from grasp_daemon_plugins.shape_context.depth_profile import depth_profile
from grasp_daemon_plugins.shape_context.descriptor import bag_of_words, shape_contexts
from grasp_daemon_plugins.shape_context.outline import outline_points


def segment_heights(segment: Segment, table: TablePlane | None) -> np.ndarray:
    """Heights of the segment's points above the table (above its lowest point when there is no table)."""
    if table is not None:
        return table.height_of(segment.points)
    return segment.points[:, 2] - segment.points[:, 2].min()


def raw_features(segment: Segment, table: TablePlane | None, outline_count: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(shape-context histograms of the outline, depth profile), or None when the segment has no outline."""
    points = outline_points(segment.mask, outline_count)
    if points is None or len(segment.points) == 0:
        return None
    return shape_contexts(points), depth_profile(segment.points, segment_heights(segment, table))


def feature_vector(histograms: np.ndarray, profile: np.ndarray, codebook: np.ndarray, word_width: float,
                   groups: tuple[str, ...]) -> np.ndarray:
    parts = []
    if "outline" in groups:
        parts.append(bag_of_words(histograms, codebook, word_width))
    if "depth" in groups:
        parts.append(profile)
    return np.concatenate(parts)
