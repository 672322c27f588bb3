"""A segment's feature vector: the outline group (bag of shape-context words) and the depth group."""

from __future__ import annotations

import numpy as np

from grasp_daemon.types import Segment, TablePlane
from grasp_daemon_plugins.shape_context.depth_profile import depth_profile
from grasp_daemon_plugins.shape_context.descriptor import bag_of_words, shape_contexts
from grasp_daemon_plugins.shape_context.outline import outline_points


PROFILE_POINTS = 2000


def raw_features(segment: Segment, table: TablePlane | None, outline_count: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(shape-context histograms of the outline, depth profile), or None when the segment has no outline."""
    points = outline_points(segment.mask, outline_count, segment.bbox)
    if points is None or len(segment.points) == 0:
        return None
    # Every k-th point: the profile's shares and percentiles need ~2000, a near object has 20000.
    cloud = np.ascontiguousarray(segment.points[:: max(1, len(segment.points) // PROFILE_POINTS)])
    heights = table.height_of(cloud) if table is not None else cloud[:, 2] - cloud[:, 2].min()
    return shape_contexts(points), depth_profile(cloud, heights)


def feature_vector(histograms: np.ndarray, profile: np.ndarray, codebook: np.ndarray, word_width: float,
                   groups: tuple[str, ...]) -> np.ndarray:
    parts = []
    if "outline" in groups:
        parts.append(bag_of_words(histograms, codebook, word_width))
    if "depth" in groups:
        parts.append(profile)
    return np.concatenate(parts)
