"""Small geometry helpers shared by the stages: back-projection, frames, quaternions."""

from __future__ import annotations

import numpy as np

from grasp_daemon.types import Intrinsics


def backproject(depth: np.ndarray, intrinsics: Intrinsics, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of the pixels with valid depth (and inside ``mask``).

    Returns ``(points (N, 3) float64, pixels (N, 2) int32 as (u, v))``.
    """
    valid = depth > 0
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    return camera_points(u, v, depth[v, u], intrinsics), np.column_stack([u, v]).astype(np.int32)


def camera_points(u: np.ndarray, v: np.ndarray, z: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(..., 3) camera-frame points of pixels (u, v) at depths z (the pinhole model; u, v and z broadcast)."""
    z = np.asarray(z, dtype=np.float64)
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([x, y, z], axis=-1)


def points_image(depth: np.ndarray, intrinsics: Intrinsics, camera_to_base: np.ndarray) -> np.ndarray:
    """(H, W, 3) base-frame point of every pixel with depth, 0 where there is none: the image
    form of ``backproject`` and ``transform_points`` (the same values), computed densely, which
    is several times faster than gathering the valid pixels and scattering them back."""
    columns, rows = np.arange(depth.shape[1])[None, :], np.arange(depth.shape[0])[:, None]
    points = transform_points(camera_to_base, camera_points(columns, rows, depth, intrinsics))
    points[~(depth > 0)] = 0.0
    return points


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors: np.cross's formula (the same values) without its overhead, which
    costs more than the rest of a grasp's geometry when called per candidate."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def project(points_base: np.ndarray, intrinsics: Intrinsics, camera_to_base: np.ndarray) -> np.ndarray:
    """Pixel coordinates (u, v) float of base-frame points."""
    base_to_camera = np.linalg.inv(camera_to_base)
    cam = transform_points(base_to_camera, np.atleast_2d(points_base))
    u = intrinsics.fx * cam[:, 0] / cam[:, 2] + intrinsics.cx
    v = intrinsics.fy * cam[:, 1] / cam[:, 2] + intrinsics.cy
    return np.column_stack([u, v])


def unit(vector: np.ndarray) -> np.ndarray:
    vector = np.asarray(vector, dtype=np.float64)
    norm = np.linalg.norm(vector)
    if norm < 1e-12:
        raise ValueError("cannot normalise a zero vector")
    return vector / norm


def perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors that make ``(first, second, axis)`` a right-handed orthonormal frame."""
    axis = unit(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    first = unit(helper - axis * float(helper @ axis))
    return first, np.cross(axis, first)


def estimate_normals(points: np.ndarray, camera_position: np.ndarray, radius: float, max_neighbours: int = 30) -> np.ndarray:
    """Unit normals of a cloud (open3d, hybrid radius/k search), turned towards the camera."""
    import open3d as o3d  # heavy: only where clouds are processed

    if len(points) == 0:
        return np.zeros((0, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_neighbours))
    cloud.orient_normals_towards_camera_location(camera_position)
    return np.asarray(cloud.normals, dtype=np.float64)


def orthonormal_axes(approach: np.ndarray, closing_axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit approach, and the closing axis made perpendicular to it (Gram-Schmidt)."""
    approach = unit(approach)
    closing = np.asarray(closing_axis, dtype=np.float64)
    closing = closing - approach * float(closing @ approach)
    return approach, unit(closing)


def gripper_rotation(approach: np.ndarray, closing_axis: np.ndarray) -> np.ndarray:
    """Rotation matrix whose columns are the gripper axes: x = closing, y = z × x, z = approach."""
    z, x = orthonormal_axes(approach, closing_axis)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def quaternion_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` of a rotation matrix, with w >= 0."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quaternion(quaternion: np.ndarray) -> np.ndarray:
    x, y, z, w = unit(quaternion)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def gripper_quaternion(approach: np.ndarray, closing_axis: np.ndarray) -> np.ndarray:
    return quaternion_from_matrix(gripper_rotation(approach, closing_axis))


DOWN = np.array([0.0, 0.0, -1.0])


def angle_from_vertical(approach: np.ndarray) -> float:
    """Angle in radians between an approach vector and straight down."""
    return float(np.arccos(np.clip(unit(approach) @ DOWN, -1.0, 1.0)))
