"""Rectangle features (seed 000 §5): per-pixel channels, fuzzy histograms, strip layout.

Every channel is a per-pixel value in [0, 1] (kept as a uint8 code, value = code / 255:
fine enough for 15 bins, and the first search stage looks codes up in tables), so a
rectangle's strip histogram is a
sum of per-pixel fuzzy memberships over the strip, divided by its area: integral
images of the memberships (:mod:`.search`) give it in O(1) for any rectangle.

* image: colour to YCbCr; 6 oriented edge filters and the 9 Laws' masks on Y, the
  first Laws' mask (L3·L3, a smoothing) on Cb and Cr: 17 channels;
* point cloud: height above the table, the normal's z (base frame) and the local
  curvature, from a surface fit over a 7×7 window (49 neighbours, seed 000: ~50);
* FPFH (open3d), 33 bins averaged over the rectangle's points.

The image channels are computed on the rotated view, so the edge filters are
relative to the rectangle's closing axis and a feature means the same thing at
every orientation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

BINS = 15
STRIPS = 3
IMAGE_CHANNELS = 17
CLOUD_CHANNELS = 3
FPFH_BINS = 33
GROUPS = ("image", "cloud", "fpfh", "nonlinear")
HEIGHT_SCALE_M = 0.15  # heights above the table map to [0, 1] over this range
CURVATURE_SCALE = 3.0  # λ0 / (λ0 + λ1 + λ2) is at most 1/3
SURFACE_WINDOW = 7  # 7×7 = 49 neighbours for the normal and curvature fit
FPFH_RADIUS_M = 0.02
FPFH_MAX_NN = 50
NORMAL_FPFH_SCALE = 100.0  # open3d's FPFH bins of each of the 3 angle histograms sum to 100
RATIO_EPS = 0.05  # keeps f1/f2 finite where the middle strip's bin is empty

_L3 = np.array([1.0, 2.0, 1.0])
_E3 = np.array([-1.0, 0.0, 1.0])
_S3 = np.array([-1.0, 2.0, -1.0])
LAWS_MASKS = tuple(np.outer(a, b) for a in (_L3, _E3, _S3) for b in (_L3, _E3, _S3))
EDGE_ORIENTATIONS_DEG = (0, 30, 60, 90, 120, 150)


def _edge_kernel(angle_deg: float, size: int = 5, sigma: float = 1.0) -> np.ndarray:
    """Derivative of a Gaussian along ``angle_deg``: responds to edges across that direction."""
    r = np.arange(size) - size // 2
    x, y = np.meshgrid(r, r)
    t = np.radians(angle_deg)
    along = x * np.cos(t) + y * np.sin(t)
    return -along * np.exp(-(x**2 + y**2) / (2 * sigma**2))


EDGE_KERNELS = tuple(_edge_kernel(a) for a in EDGE_ORIENTATIONS_DEG)


@dataclass(frozen=True)
class FeatureGroups:
    """Which feature groups a model uses (seed 000 Table 2's ablation switches them)."""

    image: bool = True
    cloud: bool = True
    fpfh: bool = True
    nonlinear: bool = True

    @classmethod
    def from_names(cls, names) -> "FeatureGroups":
        names = set(names)
        unknown = names - set(GROUPS)
        if unknown:
            raise ValueError(f"unknown feature group(s) {sorted(unknown)}; known: {list(GROUPS)}")
        return cls(**{group: group in names for group in GROUPS})

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(group for group in GROUPS if getattr(self, group))

    @property
    def strip_channels(self) -> int:
        return IMAGE_CHANNELS * self.image + CLOUD_CHANNELS * self.cloud

    @property
    def linear_size(self) -> int:
        return STRIPS * BINS * self.strip_channels + FPFH_BINS * self.fpfh

    @property
    def size(self) -> int:
        return self.linear_size + 3 * BINS * self.strip_channels * self.nonlinear


LEVELS = 255  # channel values are stored as uint8 codes: value = code / LEVELS (steps of 1/255)


def to_codes(values: np.ndarray) -> np.ndarray:
    """Channel values in [0, 1] (any shape) -> uint8 codes, rounded to the nearest level."""
    return np.rint(np.clip(values, 0.0, 1.0) * LEVELS).astype(np.uint8)


def _code_filter(kernel: np.ndarray) -> tuple[np.ndarray, float]:
    """A filter bank kernel as (scaled kernel, offset) whose response on a uint8 image is the
    channel's code: the response on the [0, 1] image mapped to [0, 1] with a fixed,
    image-independent scale (a per-image min-max would make the same edge look different in
    two images).  Averaging kernels (all weights >= 0) map to response / sum; the others to
    0.5 + response / (half their absolute sum), clipped (OpenCV's filter saturates)."""
    kernel = np.asarray(kernel, dtype=np.float64)
    if kernel.sum() > 0 and (kernel >= 0).all():
        return (kernel / kernel.sum()).astype(np.float32), 0.0
    return (kernel * (2.0 / np.abs(kernel).sum())).astype(np.float32), LEVELS / 2


LAWS_FILTERS = tuple(_code_filter(kernel) for kernel in LAWS_MASKS)
CHROMA_FILTER = _code_filter(LAWS_MASKS[0])
# An edge kernel is -(x cos t + y sin t)·g(x)·g(y) = cos t·(d(x) g(y)) + sin t·(g(x) d(y)) with
# g the 1-D Gaussian and d = -r·g: all 6 are weighted sums of two separable responses.
_GAUSS = np.exp(-(np.arange(5) - 2.0) ** 2 / 2).astype(np.float32)
_GAUSS_DERIVATIVE = (-(np.arange(5) - 2.0) * _GAUSS).astype(np.float32)
EDGE_WEIGHTS = tuple((2.0 / np.abs(k).sum() * np.cos(np.radians(a)), 2.0 / np.abs(k).sum() * np.sin(np.radians(a)))
                     for k, a in zip(EDGE_KERNELS, EDGE_ORIENTATIONS_DEG))


def image_codes(rgb: np.ndarray) -> np.ndarray:
    """The 17 filter channels of an RGB image as codes: (H, W, 17) uint8 (value = code / 255)."""
    return cv2.merge(image_planes(rgb)).reshape(rgb.shape[:2] + (IMAGE_CHANNELS,))


def image_planes(rgb: np.ndarray) -> list[np.ndarray]:
    """:func:`image_codes` as 17 (H, W) uint8 planes.

    Colour to YCbCr (OpenCV's 8-bit conversion); the 6 edge filters and 9 Laws' masks on Y,
    the first Laws' mask on Cb and Cr."""
    ycrcb = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb)
    luma = np.ascontiguousarray(ycrcb[..., 0])
    along_x = cv2.sepFilter2D(luma, cv2.CV_32F, _GAUSS_DERIVATIVE, _GAUSS, borderType=cv2.BORDER_REPLICATE)
    along_y = cv2.sepFilter2D(luma, cv2.CV_32F, _GAUSS, _GAUSS_DERIVATIVE, borderType=cv2.BORDER_REPLICATE)
    planes = [cv2.addWeighted(along_x, wx, along_y, wy, LEVELS / 2, dtype=cv2.CV_8U) for wx, wy in EDGE_WEIGHTS]
    planes += [cv2.filter2D(luma, cv2.CV_8U, kernel, delta=delta, borderType=cv2.BORDER_REPLICATE)
               for kernel, delta in LAWS_FILTERS]
    kernel, delta = CHROMA_FILTER
    planes += [cv2.filter2D(np.ascontiguousarray(ycrcb[..., channel]), cv2.CV_8U, kernel, delta=delta,
                            borderType=cv2.BORDER_REPLICATE) for channel in (2, 1)]  # Cb, Cr
    return planes


def surface_fit(xyz: np.ndarray, valid: np.ndarray, window: int = SURFACE_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Normal z (base frame, facing up) and curvature per pixel from the covariance of the
    valid points in a ``window``×``window`` neighbourhood (box filters: O(1) per pixel).

    Returns (normal_z, curvature), each (H, W) float32 in [0, 1]; 0 where there are too few points."""
    weight = valid.astype(np.float32)
    count = cv2.boxFilter(weight, -1, (window, window), normalize=False, borderType=cv2.BORDER_CONSTANT)
    safe = np.maximum(count, 1.0)
    p = xyz.astype(np.float32) * weight[..., None]
    mean = np.stack([cv2.boxFilter(p[..., i], -1, (window, window), normalize=False,
                                   borderType=cv2.BORDER_CONSTANT) for i in range(3)], axis=-1) / safe[..., None]
    cov = np.empty(xyz.shape[:2] + (3, 3), dtype=np.float32)
    for i in range(3):
        for j in range(i, 3):
            second = cv2.boxFilter(p[..., i] * xyz[..., j].astype(np.float32), -1, (window, window),
                                   normalize=False, borderType=cv2.BORDER_CONSTANT) / safe
            cov[..., i, j] = cov[..., j, i] = second - mean[..., i] * mean[..., j]
    enough = (count >= 6) & valid
    normal_z = np.zeros(xyz.shape[:2], dtype=np.float32)
    curvature = np.zeros(xyz.shape[:2], dtype=np.float32)
    if enough.any():
        values, up = smallest_eigenvector_z(cov[enough].astype(np.float64))
        values = np.maximum(values, 0.0)
        normal_z[enough] = up
        curvature[enough] = np.clip(CURVATURE_SCALE * values[:, 0] / np.maximum(values.sum(axis=1), 1e-12), 0, 1)
    return normal_z, curvature


def smallest_eigenvector_z(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (N, 3), ascending, of symmetric 3×3 matrices (N, 3, 3) and the |z| of the
    smallest one's unit eigenvector (N,).

    Closed form (the trigonometric solution of the characteristic cubic; the eigenvector as the
    largest cross product of two rows of ``cov - λ·I``), about three times faster than
    np.linalg.eigh on a few thousand matrices per crop; matrices where it is ill-conditioned (a
    repeated smallest eigenvalue) go to np.linalg.eigh.  On the 882 104 pixels of 243 detection
    crops the codes equal eigh's."""
    a00, a11, a22 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a01, a02, a12 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    q = (a00 + a11 + a22) / 3
    p = np.sqrt(((a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2 * (a01 ** 2 + a02 ** 2 + a12 ** 2)) / 6)
    scale = np.where(p > 0, p, 1.0)
    b00, b11, b22, b01, b02, b12 = (a00 - q) / scale, (a11 - q) / scale, (a22 - q) / scale, a01 / scale, a02 / scale, a12 / scale
    half_det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)) / 2
    phi = np.arccos(np.clip(half_det, -1.0, 1.0)) / 3
    high = q + 2 * p * np.cos(phi)
    low = q + 2 * p * np.cos(phi + 2 * np.pi / 3)
    values = np.stack([low, 3 * q - high - low, high], axis=1)
    rows = cov - low[:, None, None] * np.eye(3)
    r0, r1, r2 = rows[:, 0], rows[:, 1], rows[:, 2]
    # The three cross products of two rows, written out per component (np.cross's formula,
    # without its stacking of (N, 3) arrays), and their lengths.
    crosses = [(a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) for a, b in ((r0, r1), (r0, r2), (r1, r2))]
    lengths = np.stack([np.sqrt(x * x + y * y + z * z) for x, y, z in crosses], axis=1)
    best = np.argmax(lengths, axis=1)
    index = np.arange(len(cov))
    length = lengths[index, best]
    up = np.abs(np.stack([z for _, _, z in crosses], axis=1)[index, best]) / np.where(length > 0, length, 1.0)
    ill = (p <= 0) | (length <= 1e-6 * (high - low) ** 2)
    if ill.any():
        exact_values, vectors = np.linalg.eigh(cov[ill])
        values[ill] = exact_values
        up[ill] = np.abs(vectors[:, 2, 0])
    return values, up


def cloud_codes(xyz: np.ndarray, valid: np.ndarray, height: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 codes (value = code / 255): height above the table, normal z, curvature."""
    normal_z, curvature = surface_fit(xyz, valid)
    scaled_height = np.where(valid, np.clip(height / HEIGHT_SCALE_M, 0.0, 1.0), 0.0)
    return to_codes(np.dstack([scaled_height, normal_z, curvature]))


def fpfh_channels(xyz: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(34, H, W) float32: the 33 FPFH bins (open3d, scaled to about [0, 1]) of each valid
    pixel's point, and a last channel that is 1 where a point is (to average over points)."""
    import open3d as o3d

    out = np.zeros((FPFH_BINS + 1,) + valid.shape, dtype=np.float32)
    rows, cols = np.nonzero(valid)
    if len(rows) < 3:
        return out
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[rows, cols].astype(np.float64)))
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=FPFH_RADIUS_M, max_nn=FPFH_MAX_NN)
    cloud.estimate_normals(search)
    cloud.orient_normals_towards_camera_location(np.array([0.0, 0.0, 10.0]))
    fpfh = np.asarray(o3d.pipelines.registration.compute_fpfh_feature(cloud, search).data, dtype=np.float32)
    out[:FPFH_BINS, rows, cols] = fpfh / NORMAL_FPFH_SCALE
    out[FPFH_BINS, rows, cols] = 1.0
    return out


def fuzzy_memberships(values: np.ndarray, bins: int = BINS) -> np.ndarray:
    """Linear fuzzy partition (seed 000 §5) of values in [0, 1]: ``bins`` centres spaced evenly
    over [0, 1]; a value between centres c_i and c_(i+1) gives bin i ``1 - t`` and bin i+1 ``t``.

    values (C, H, W) -> (C, bins, H, W) float32; each pixel's memberships sum to 1 per channel."""
    v = np.clip(values, 0.0, 1.0) * (bins - 1)
    lower = np.minimum(v.astype(np.int64), bins - 2)
    t = (v - lower).astype(np.float32)
    out = np.zeros((values.shape[0], bins) + values.shape[1:], dtype=np.float32)
    index = np.indices(values.shape)
    out[index[0], lower, *index[1:]] = 1.0 - t
    out[index[0], lower + 1, *index[1:]] += t
    return out


def fuzzy_histogram(values: np.ndarray, bins: int = BINS) -> np.ndarray:
    """Normalised fuzzy histogram of 1-D values in [0, 1]: sums to 1."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        return np.zeros(bins)
    members = fuzzy_memberships(values.reshape(1, -1, 1), bins)[0, :, :, 0]
    return members.sum(axis=1) / values.size


def assemble(strips: np.ndarray, fpfh_mean: np.ndarray | None, groups: FeatureGroups) -> np.ndarray:
    """The feature vectors of N rectangles.

    ``strips`` (N, 3, C, 15): strip histograms of the strip channels the groups use (image
    channels first, then cloud); ``fpfh_mean`` (N, 33) or None.  Layout: the three strips'
    histograms, then FPFH, then for every strip feature f1/f2, f3/f2 and f1·f3/f2."""
    n = strips.shape[0]
    parts = [strips.reshape(n, -1)]
    if groups.fpfh:
        parts.append(fpfh_mean)
    if groups.nonlinear:
        f1, f2, f3 = (strips[:, s].reshape(n, -1) for s in range(STRIPS))
        middle = f2 + RATIO_EPS
        parts += [f1 / middle, f3 / middle, f1 * f3 / middle]
    return np.concatenate(parts, axis=1).astype(np.float32)
