"""Local (Darboux) frames: surface normal, principal curvature axis and binormal at each sample.

As in AGILE: the neighbours' normals within a few centimetres make M = sum n n^T.  On a
cylinder every normal is perpendicular to the axis, so the axis is the eigenvector with
the smallest eigenvalue; the normal is the one with the largest, turned towards the camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class LocalFrames:
    normals: np.ndarray  # (S, 3) unit, facing the camera
    axes: np.ndarray  # (S, 3) unit, principal curvature axis (least normal variation)
    binormals: np.ndarray  # (S, 3) unit, axes x normals
    valid: np.ndarray  # (S,) bool: enough neighbours for a frame


MIN_NEIGHBOURS = 5


def local_frames(
    samples: np.ndarray,
    tree: cKDTree,
    cloud_normals: np.ndarray,
    radius: float,
    camera_position: np.ndarray,
) -> LocalFrames:
    count = len(samples)
    matrices = np.zeros((count, 3, 3))
    valid = np.zeros(count, dtype=bool)
    for index, neighbours in enumerate(tree.query_ball_point(samples, radius)):
        if len(neighbours) >= MIN_NEIGHBOURS:
            n = cloud_normals[neighbours]
            matrices[index] = n.T @ n
            valid[index] = True
    matrices[~valid] = np.eye(3)
    _, vectors = np.linalg.eigh(matrices)  # ascending eigenvalues
    axes = vectors[:, :, 0]
    normals = vectors[:, :, 2]
    towards_camera = camera_position - samples
    normals = np.where((np.sum(normals * towards_camera, axis=1) < 0)[:, None], -normals, normals)
    binormals = np.cross(axes, normals)
    return LocalFrames(normals=normals, axes=axes, binormals=binormals, valid=valid)
