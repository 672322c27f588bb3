"""Frames for grasps from the top: a sample on an upward-facing surface gets its hand axes
from the object's footprint, not from its neighbourhood's normals.

On a flat top (a box's lid, a cylinder's end) every neighbour normal is the same, so the
Darboux frame's curvature axis is noise: the hand closes in a random direction, often
across a box's diagonal at the full opening, and slips.  Here the pad-width axis is the
footprint's long axis (so the fingers close across its short side, as a top-down grasp
would), and the sample slides along that axis to the footprint's centre line (a hand at
the middle of an object lifts it level), keeping the object's surface height there.
"""

from __future__ import annotations

import numpy as np

from .darboux import LocalFrames

UP = np.array([0.0, 0.0, 1.0])
SURFACE_RADIUS = 0.012  # m: the moved sample takes the height of the object's points this close (in xy)


def footprint_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The footprint's centre (xy mean) and unit long axis (3-vector, horizontal)."""
    xy = points[:, :2]
    centre = xy.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((xy - centre).T) + 1e-12 * np.eye(2))
    return centre, np.array([*vectors[:, 1], 0.0])


def top_frames(
    samples: np.ndarray,
    frames: LocalFrames,
    sample_segments: np.ndarray,
    segment_points: dict[int, np.ndarray],
    max_tilt_deg: float,
) -> tuple[np.ndarray, LocalFrames, np.ndarray]:
    """Samples and frames with the upward-facing ones replaced; (S,) bool: which were."""
    is_top = frames.valid & (frames.normals @ UP >= np.cos(np.radians(max_tilt_deg)))
    if not is_top.any():
        return samples, frames, is_top
    samples, normals, axes = samples.copy(), frames.normals.copy(), frames.axes.copy()
    for segment_id in np.unique(sample_segments[is_top]):
        points = segment_points[int(segment_id)]
        centre, long_axis = footprint_axes(points)
        for index in np.nonzero(is_top & (sample_segments == segment_id))[0]:
            moved = samples[index].copy()
            moved[:2] += float((centre - moved[:2]) @ long_axis[:2]) * long_axis[:2]
            near = np.linalg.norm(points[:, :2] - moved[:2], axis=1) <= SURFACE_RADIUS
            if not near.any():  # the centre line misses the object here (an L, a ring): stay put
                moved = samples[index]
            else:
                moved[2] = points[near, 2].max()
            samples[index] = moved
            normals[index], axes[index] = UP, long_axis
    binormals = np.cross(axes, normals)
    return samples, LocalFrames(normals=normals, axes=axes, binormals=binormals, valid=frames.valid), is_top
