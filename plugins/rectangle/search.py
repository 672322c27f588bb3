"""The rectangle search (seed 001 §III.C, made fast with seed 000's integral images).

For one object, a crop around its mask is shrunk to the working scale and rotated to
each of 12 orientations (0°–165°), so that the closing axis runs along the rotated
view's x axis.  In a view every candidate is axis-aligned: ``[x0, x0 + 3·s) × [y0, y0 + h)``,
its three strips ``s`` pixels wide each.  Integral images of the fuzzy memberships give
any strip's histogram in O(1).

Two stages (Jiang et al.'s two-step search): a linear model on the linear features is
a weighted sum of memberships, so per strip one weighted image (a table look-up of each
pixel's channel codes) and its integral image score *every* candidate with four look-ups;
the full model (with the non-linear features) re-ranks the best few hundred, a step
skipped when the full model is the linear one.  Non-maximum suppression keeps the top K.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from grasp_daemon_plugins.rectangle import features as F

ORIENTATIONS = 12  # 0°, 15°, ..., 165°: a closing axis and its reverse are the same grasp


@dataclass(frozen=True)
class SearchSettings:
    """How candidates are drawn; sizes in full-image pixels at ``reference_depth_m`` for a
    camera with ``reference_focal_px`` (640×480, 45° vertical field of view)."""

    widths_px: tuple[float, ...] = (20, 30, 40, 50, 60, 70, 80, 100, 120, 140)
    heights_px: tuple[float, ...] = (20, 40)
    reference_depth_m: float = 0.7
    reference_focal_px: float = 579.4
    work_scale: float = 0.5  # working pixels per full-image pixel, for a camera with reference_focal_px
    stride_px: float = 4.0  # between candidate centres, full-image pixels at the reference
    corner_margin_px: float = 25.0  # corners must lie in the object's mask dilated by this
    orientations: int = ORIENTATIONS


@dataclass(frozen=True)
class ObjectImage:
    """What the search needs of one object in one image (detection and training alike)."""

    color: np.ndarray  # (H, W, 3) uint8 RGB
    xyz: np.ndarray | None  # (H, W, 3) base frame, m (None when the groups use no cloud or FPFH features)
    valid: np.ndarray  # (H, W) bool, depth present
    height: np.ndarray | None  # (H, W) m above the table (None as xyz)
    mask: np.ndarray  # (H, W) bool, the object's pixels
    focal_px: float
    depth_m: float  # typical camera distance of the object, scales the candidate sizes


@dataclass(eq=False)
class View:
    """One orientation of an object's crop, with its channels."""

    angle: float  # radians: the image direction of the closing axis (view x axis)
    to_crop: np.ndarray  # (2, 3) affine, view pixel -> crop pixel (working scale)
    from_crop: np.ndarray  # (2, 3) its inverse
    size: int  # the view is size × size
    codes: np.ndarray  # (h, w, C) uint8: the strip channels of the active region, value = code / 255
    active: tuple[int, int, int, int]  # x, y, w, h: the region the codes cover (the channels are 0 elsewhere)
    fpfh_integral: np.ndarray | None  # (34, size + 1, size + 1): 33 bins, then the point count
    centre_mask: np.ndarray  # (size, size) bool, the object's pixels
    corner_mask: np.ndarray  # (size, size) bool, dilated
    _channels: np.ndarray | None = None
    _integral: np.ndarray | None = None

    @property
    def channels(self) -> np.ndarray:
        """(C, size, size) float32 channel values in [0, 1]."""
        if self._channels is None:
            x, y, w, h = self.active
            self._channels = np.zeros((self.codes.shape[2], self.size, self.size), dtype=np.float32)
            self._channels[:, y:y + h, x:x + w] = np.moveaxis(self.codes, -1, 0).astype(np.float32) / F.LEVELS
        return self._channels

    @property
    def integral(self) -> np.ndarray:
        """(C·15, size + 1, size + 1) integral images of the fuzzy memberships, built on first use
        (the search never needs them: its first stage uses :meth:`weighted_integral`)."""
        if self._integral is None:
            self._integral = integral_image(F.fuzzy_memberships(self.channels).reshape(-1, self.size, self.size))
        return self._integral

    def weighted_integral(self, tables: np.ndarray) -> np.ndarray:
        """(h + 1, w + 1, 3): per strip (last axis), the integral image of Σ_j w_j · membership_j
        over the active region (x, y, w, h): a box's coordinates in it are the view's minus (x, y).

        ``tables`` (3, 1, 256, C) float32 from :func:`strip_tables`: with a linear partition a
        pixel's weighted membership sum in one channel depends on its code only, so per strip
        one table look-up per channel (OpenCV's LUT, all channels at once) and a sum over
        channels give the weighted image; the memberships are never built."""
        c = self.codes.shape[2]
        _, _, w, h = self.active
        weighted = np.zeros((h, w, F.STRIPS), dtype=np.float32)
        if c and w and h:
            ones = np.ones(c, dtype=np.float32)
            codes = self.codes if c > 1 else np.ascontiguousarray(self.codes[..., 0])
            for k in range(F.STRIPS):
                weighted[..., k] = (cv2.LUT(codes, tables[k]).reshape(-1, c) @ ones).reshape(h, w)
        return cv2.integral(weighted).reshape(h + 1, w + 1, F.STRIPS)


def strip_tables(strip_weights: np.ndarray) -> np.ndarray:
    """(3, C·15) weights of the strips' histogram bins -> (3, 1, 256, C) float32: per strip and
    channel, Σ_j w_j · membership_j(code / 255) for every code (the linear interpolation of
    the channel's 15 bin weights at the code's value)."""
    table = np.asarray(strip_weights, dtype=np.float64).reshape(F.STRIPS, -1, F.BINS)
    v = np.arange(F.LEVELS + 1) / F.LEVELS * (F.BINS - 1)
    lower = np.minimum(v.astype(np.int64), F.BINS - 2)
    t = v - lower
    values = table[:, :, lower] * (1.0 - t) + table[:, :, lower + 1] * t  # (3, C, 256)
    return np.ascontiguousarray(np.moveaxis(values, 1, 2)[:, None]).astype(np.float32)


@dataclass(frozen=True, eq=False)
class Crop:
    """An object's crop at the working scale, with its rotated views."""

    origin: np.ndarray  # (2,) full-image x, y of the crop's top-left pixel
    scale: float  # working pixels per full-image pixel
    size_scale: float  # candidate sizes in px are multiplied by this (distance and focal length)
    views: tuple[View, ...]


@dataclass(frozen=True)
class Rectangles:
    """N rectangles in views: view index, left x, top y, strip width, height (working pixels)."""

    view: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    strip: np.ndarray
    height: np.ndarray

    def __len__(self) -> int:
        return len(self.view)

    def take(self, index) -> "Rectangles":
        return Rectangles(self.view[index], self.x0[index], self.y0[index], self.strip[index], self.height[index])

    @staticmethod
    def concat(parts: list["Rectangles"]) -> "Rectangles":
        if not parts:
            empty = np.zeros(0, dtype=np.int64)
            return Rectangles(empty, empty, empty, empty, empty)
        return Rectangles(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("view", "x0", "y0", "strip", "height")))


def _rows_by_view(rects: Rectangles):
    """(view index, rows of its rectangles) for every view with rectangles; slices when the
    rectangles come grouped by view (as :func:`candidates` makes them)."""
    view = rects.view
    if len(view) and (np.diff(view) >= 0).all():
        starts = np.flatnonzero(np.r_[True, view[1:] != view[:-1]])
        ends = np.r_[starts[1:], len(view)]
        for start, end in zip(starts, ends):
            yield int(view[start]), slice(int(start), int(end))
        return
    for index in np.unique(view):
        yield int(index), np.nonzero(view == index)[0]


def integral_image(channels: np.ndarray) -> np.ndarray:
    """(C, H, W) -> (C, H + 1, W + 1) with a zero first row and column."""
    out = np.zeros((channels.shape[0], channels.shape[1] + 1, channels.shape[2] + 1), dtype=np.float64)
    np.cumsum(channels, axis=1, out=out[:, 1:, 1:])
    np.cumsum(out[:, 1:, 1:], axis=2, out=out[:, 1:, 1:])
    return out


def box_sums(integral: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    """Sums over ``[x0, x1) × [y0, y1)`` of every channel: (C, H+1, W+1) -> (N, C)."""
    return (integral[:, y1, x1] - integral[:, y0, x1] - integral[:, y1, x0] + integral[:, y0, x0]).T


FILTER_REACH = 2  # the largest filter (5×5) reads this many pixels beyond a pixel


def _strip_codes(rotated_color: np.ndarray | None, rotated_cloud: np.ndarray | None, groups: F.FeatureGroups,
                 active: tuple[int, int, int, int], size: int) -> np.ndarray:
    """(h, w, C) codes of a view's ``active`` region (x, y, w, h).  The filters read the view's
    pixels up to FILTER_REACH beyond it, so the values are those of filtering the whole view."""
    x, y, w, h = active
    if not (w and h and groups.strip_channels):
        return np.zeros((h, w, groups.strip_channels), dtype=np.uint8)
    planes = []
    if groups.image:
        xa, ya = max(0, x - FILTER_REACH), max(0, y - FILTER_REACH)
        xb, yb = min(size, x + w + FILTER_REACH), min(size, y + h + FILTER_REACH)
        inner = (slice(y - ya, y - ya + h), slice(x - xa, x - xa + w))
        planes += [plane[inner] for plane in F.image_planes(np.ascontiguousarray(rotated_color[ya:yb, xa:xb]))]
    if groups.cloud:
        planes += list(cv2.split(np.ascontiguousarray(rotated_cloud[y:y + h, x:x + w])))
    return cv2.merge(planes).reshape(h, w, groups.strip_channels)


def candidate_size_scale(obj: ObjectImage, settings: SearchSettings) -> float:
    """Candidate sizes in px are multiplied by this (the object's distance and the focal length)."""
    return (obj.focal_px / settings.reference_focal_px) * (settings.reference_depth_m / max(obj.depth_m, 1e-3))


def crop_bounds(obj: ObjectImage, settings: SearchSettings,
                extra_region: np.ndarray | None = None) -> tuple[int, int, int, int] | None:
    """The pixels :func:`build_crop` reads, columns [x_lo, x_hi) and rows [y_lo, y_hi): the mask's
    (and ``extra_region``'s) bounding box and a margin; None for an empty mask."""
    cols, rows = np.flatnonzero(obj.mask.any(axis=0)), np.flatnonzero(obj.mask.any(axis=1))
    if len(rows) == 0:
        return None
    # A candidate's corners lie in the mask dilated by the corner margin, so the whole
    # rectangle lies in that region's bounding box: that margin (and rounding) is enough.
    margin = settings.corner_margin_px * candidate_size_scale(obj, settings) + 4
    xs, ys = cols[[0, -1]], rows[[0, -1]]
    if extra_region is not None and len(extra_region):
        xs = np.concatenate([xs, extra_region[:, 0]])
        ys = np.concatenate([ys, extra_region[:, 1]])
    height, width = obj.mask.shape
    return (int(max(0, math.floor(xs.min() - margin))), int(min(width, math.ceil(xs.max() + margin) + 1)),
            int(max(0, math.floor(ys.min() - margin))), int(min(height, math.ceil(ys.max() + margin) + 1)))


def build_crop(obj: ObjectImage, settings: SearchSettings, groups: F.FeatureGroups,
               max_width_px: float | None = None, extra_region: np.ndarray | None = None) -> Crop | None:
    """Crop around the object's mask (and ``extra_region``'s points, (K, 2) x y), shrink, rotate.
    ``max_width_px``: the widest opening the gripper has, in full-image pixels at the object."""
    bounds = crop_bounds(obj, settings, extra_region)
    if bounds is None:
        return None
    x_lo, x_hi, y_lo, y_hi = bounds
    size_scale = candidate_size_scale(obj, settings)
    scale = settings.work_scale * settings.reference_focal_px / obj.focal_px  # same working pixel at any resolution
    crop_w = max(2, int(round((x_hi - x_lo) * scale)))
    crop_h = max(2, int(round((y_hi - y_lo) * scale)))
    window = (slice(y_lo, y_hi), slice(x_lo, x_hi))

    def shrink(image, interpolation):
        return cv2.resize(image, (crop_w, crop_h), interpolation=interpolation)

    color = shrink(obj.color[window], cv2.INTER_AREA) if groups.image else None  # only the image channels need it
    mask = shrink(obj.mask[window].astype(np.uint8), cv2.INTER_NEAREST)
    cloud = fpfh = None
    if groups.cloud or groups.fpfh:
        valid = shrink(obj.valid[window].astype(np.uint8), cv2.INTER_NEAREST).astype(bool)
        xyz = shrink(obj.xyz[window].astype(np.float32), cv2.INTER_NEAREST)
        height_img = shrink(obj.height[window].astype(np.float32), cv2.INTER_NEAREST)
        cloud = F.cloud_codes(xyz, valid, height_img) if groups.cloud else None
        fpfh = F.fpfh_channels(xyz, valid & (height_img > 0.003)) if groups.fpfh else None
    radius = max(1, int(round(settings.corner_margin_px * size_scale * scale)))
    dilated = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1)))

    side = int(math.ceil(math.hypot(crop_w, crop_h)))
    crop_centre = np.array([(crop_w - 1) / 2, (crop_h - 1) / 2])
    view_centre = np.array([(side - 1) / 2, (side - 1) / 2])
    views = []
    for k in range(settings.orientations):
        angle = math.pi * k / settings.orientations
        rotation = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        to_crop = np.hstack([rotation, (crop_centre - rotation @ view_centre)[:, None]])
        from_crop = np.hstack([rotation.T, (view_centre - rotation.T @ crop_centre)[:, None]])

        def rotate(image, interpolation, border=cv2.BORDER_REPLICATE):
            return cv2.warpAffine(image, to_crop, (side, side), flags=interpolation | cv2.WARP_INVERSE_MAP,
                                  borderMode=border)

        rotated_color = rotate(color, cv2.INTER_LINEAR) if color is not None else None
        rotated_cloud = rotate(cloud, cv2.INTER_NEAREST).reshape(side, side, -1) if cloud is not None else None
        corner_mask = rotate(dilated, cv2.INTER_NEAREST, cv2.BORDER_CONSTANT)
        # The search's rectangles have their corners in the dilated mask, so they lie in its
        # bounding box: only there are the channels needed.  Training's rectangles may lie
        # anywhere in the crop (extra_region).
        active = cv2.boundingRect(corner_mask) if extra_region is None else (0, 0, side, side)
        codes = _strip_codes(rotated_color, rotated_cloud, groups, active, side)
        fpfh_integral = None
        if fpfh is not None:
            rotated_fpfh = rotate(np.ascontiguousarray(np.moveaxis(fpfh, 0, -1)), cv2.INTER_NEAREST, cv2.BORDER_CONSTANT)
            fpfh_integral = integral_image(np.moveaxis(rotated_fpfh.reshape(side, side, -1), -1, 0))
        views.append(View(
            angle=angle, to_crop=to_crop, from_crop=from_crop, size=side,
            codes=codes, active=tuple(int(v) for v in active), fpfh_integral=fpfh_integral,
            centre_mask=rotate(mask, cv2.INTER_NEAREST, cv2.BORDER_CONSTANT).astype(bool),
            corner_mask=corner_mask.astype(bool),
        ))
    return Crop(origin=np.array([x_lo, y_lo], dtype=np.float64), scale=scale, size_scale=size_scale, views=tuple(views))


def candidate_sizes(crop: Crop, settings: SearchSettings, max_width_px: float | None) -> list[tuple[int, int]]:
    """(strip width, height) in working pixels; widths above ``max_width_px`` (full image) dropped."""
    sizes = []
    for width in settings.widths_px:
        full = width * crop.size_scale
        if max_width_px is not None and full > max_width_px:
            continue
        strip = max(1, int(round(full * crop.scale / 3)))
        for height in settings.heights_px:
            sizes.append((strip, max(1, int(round(height * crop.size_scale * crop.scale)))))
    return sorted(set(sizes))


def candidates(crop: Crop, settings: SearchSettings, max_width_px: float | None) -> Rectangles:
    """Every rectangle whose centre is on the object and whose four corners are in its dilated mask."""
    stride = max(1, int(round(settings.stride_px * crop.size_scale * crop.scale)))
    sizes = candidate_sizes(crop, settings, max_width_px)
    if not sizes:
        return Rectangles.concat([])
    strip = np.array([s for s, _ in sizes])[:, None]  # (sizes, 1) against (1, centres): size-major order
    height = np.array([h for _, h in sizes])[:, None]
    # All views at once: their centres (view-major, row-major in a view), every size at each.
    view_of, cy, cx = np.nonzero(np.stack([view.centre_mask[::stride, ::stride] for view in crop.views]))
    cy, cx = cy[None] * stride, cx[None] * stride
    x0, y0 = cx - (3 * strip) // 2, cy - height // 2
    x1, y1 = x0 + 3 * strip - 1, y0 + height - 1
    size = crop.views[0].size
    ok = (x0 >= 0) & (y0 >= 0) & (x1 < size) & (y1 < size)
    m = np.stack([view.corner_mask for view in crop.views])
    xs0, ys0 = np.maximum(x0, 0), np.maximum(y0, 0)  # in range wherever ok, so the look-ups are safe
    xs1, ys1 = np.minimum(x1, size - 1), np.minimum(y1, size - 1)
    ok &= m[view_of, ys0, xs0] & m[view_of, ys0, xs1] & m[view_of, ys1, xs0] & m[view_of, ys1, xs1]
    sizes_at, centres_at = np.nonzero(ok)  # size-major over all views' centres
    order = np.argsort(view_of[centres_at], kind="stable")  # view-major, size-major within a view
    sizes_at, centres_at = sizes_at[order], centres_at[order]
    return Rectangles(view_of[centres_at], x0[sizes_at, centres_at], y0[sizes_at, centres_at], strip[sizes_at, 0],
                      height[sizes_at, 0])


def strip_histograms(crop: Crop, rects: Rectangles) -> tuple[np.ndarray, np.ndarray | None]:
    """(N, 3, C, 15) strip histograms (each normalised by the strip's area) and (N, 33) FPFH
    means over the rectangle's points (None without FPFH), from the integral images."""
    n = len(rects)
    channels = crop.views[0].codes.shape[2] * F.BINS
    strips = np.zeros((n, F.STRIPS, channels), dtype=np.float64)
    has_fpfh = crop.views[0].fpfh_integral is not None
    fpfh = np.zeros((n, F.FPFH_BINS), dtype=np.float64) if has_fpfh else None
    for index in np.unique(rects.view):
        rows = np.nonzero(rects.view == index)[0]
        view = crop.views[index]
        x0, y0, s, h = rects.x0[rows], rects.y0[rows], rects.strip[rows], rects.height[rows]
        for k in range(F.STRIPS):
            strips[rows, k] = box_sums(view.integral, x0 + k * s, y0, x0 + (k + 1) * s, y0 + h) / (s * h)[:, None]
        if has_fpfh:
            sums = box_sums(view.fpfh_integral, x0, y0, x0 + 3 * s, y0 + h)
            fpfh[rows] = sums[:, :F.FPFH_BINS] / np.maximum(sums[:, F.FPFH_BINS:], 1.0)
    return strips.reshape(n, F.STRIPS, -1, F.BINS), fpfh


def direct_strip_histograms(crop: Crop, rects: Rectangles) -> tuple[np.ndarray, np.ndarray | None]:
    """The same as :func:`strip_histograms`, summing each rectangle's pixels directly.

    For a few hundred rectangles this is cheaper than building 300 membership integral
    images per view (the integral images pay off for the thousands of the first stage,
    which uses one weighted integral image per strip instead)."""
    n = len(rects)
    c = crop.views[0].codes.shape[2]
    strips = np.zeros((n, F.STRIPS, c * F.BINS), dtype=np.float64)
    offsets = (np.arange(c) * F.BINS)[:, None, None]
    for row in range(n):
        view = crop.views[rects.view[row]]
        x0, y0, s, h = int(rects.x0[row]), int(rects.y0[row]), int(rects.strip[row]), int(rects.height[row])
        values = np.clip(view.channels[:, y0:y0 + h, x0:x0 + 3 * s], 0.0, 1.0) * (F.BINS - 1)
        lower = np.minimum(values.astype(np.int64), F.BINS - 2)
        t = values - lower
        index = lower + offsets
        for k in range(F.STRIPS):
            part = slice(k * s, (k + 1) * s)
            idx, frac = index[:, :, part].ravel(), t[:, :, part].ravel()
            strips[row, k] = (np.bincount(idx, 1.0 - frac, c * F.BINS)
                              + np.bincount(idx + 1, frac, c * F.BINS)) / (s * h)
    fpfh = None
    if crop.views[0].fpfh_integral is not None:
        fpfh = np.zeros((n, F.FPFH_BINS))
        for index in np.unique(rects.view):
            rows = np.nonzero(rects.view == index)[0]
            x0, y0, s, h = rects.x0[rows], rects.y0[rows], rects.strip[rows], rects.height[rows]
            sums = box_sums(crop.views[index].fpfh_integral, x0, y0, x0 + 3 * s, y0 + h)
            fpfh[rows] = sums[:, :F.FPFH_BINS] / np.maximum(sums[:, F.FPFH_BINS:], 1.0)
    return strips.reshape(n, F.STRIPS, -1, F.BINS), fpfh


def rectangle_features(crop: Crop, rects: Rectangles, groups: F.FeatureGroups) -> np.ndarray:
    strips, fpfh = direct_strip_histograms(crop, rects)
    return F.assemble(strips, fpfh, groups)


def linear_scores(crop: Crop, rects: Rectangles, strip_weights: np.ndarray, fpfh_weights: np.ndarray | None) -> np.ndarray:
    """Scores of a linear model on the linear features, for many rectangles (each inside its
    view's active region, as candidates are), without building their feature vectors: per
    strip, one weighted membership image and its integral image.

    ``strip_weights`` (3, C·15) and ``fpfh_weights`` (33,) are the model's weights (already
    divided by the feature scales); the constant term does not change a ranking."""
    tables = strip_tables(strip_weights)
    # Every view's integral in one flat array: a candidate's four corner look-ups a strip are
    # flat indices (its view's offset, rows of (columns + 1) · 3 values, 3 strips interleaved).
    used = np.flatnonzero(np.bincount(rects.view, minlength=len(crop.views)))
    integrals = [crop.views[index].weighted_integral(tables) for index in used]
    offset, row_step, ax, ay = (np.zeros(len(crop.views), dtype=np.int64) for _ in range(4))
    offset[used] = np.cumsum([0] + [integral.size for integral in integrals[:-1]])
    row_step[used] = [integral.shape[1] * F.STRIPS for integral in integrals]
    ax[used] = [crop.views[index].active[0] for index in used]  # candidates lie in the active region
    ay[used] = [crop.views[index].active[1] for index in used]
    flat = np.concatenate([integral.ravel() for integral in integrals]) if integrals else np.zeros(0)
    view, x0, y0, s, h = rects.view, rects.x0, rects.y0, rects.strip, rects.height
    area = (s * h).astype(np.float64)
    scores = np.zeros(len(rects))
    top = offset[view] + (y0 - ay[view]) * row_step[view]
    bottom = top + h * row_step[view]
    left = (x0 - ax[view]) * F.STRIPS
    for k in range(F.STRIPS):
        xa = left + k * (s * F.STRIPS) + k
        xb = xa + s * F.STRIPS
        scores += (flat[bottom + xb] - flat[top + xb] - flat[bottom + xa] + flat[top + xa]) / area
    if fpfh_weights is not None:
        for index, rows in _rows_by_view(rects):
            fpfh_integral = crop.views[index].fpfh_integral
            if fpfh_integral is not None:
                sums = box_sums(fpfh_integral, x0[rows], y0[rows], x0[rows] + 3 * s[rows], y0[rows] + h[rows])
                scores[rows] += sums[:, :F.FPFH_BINS] @ fpfh_weights / np.maximum(sums[:, F.FPFH_BINS], 1.0)
    return scores


def distance_to_view_centre(crop: Crop, rects: Rectangles) -> np.ndarray:
    """(N,) working pixels from each rectangle's centre to its view's centre (the crop's)."""
    middle = (crop.views[0].size - 1) / 2
    return np.hypot(rects.x0 + 1.5 * rects.strip - 0.5 - middle, rects.y0 + rects.height / 2 - 0.5 - middle)


def to_image(crop: Crop, rects: Rectangles) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Full-image centre (N, 2), closing angle (N,) in radians, opening and plate length (N,) px."""
    centre = np.zeros((len(rects), 2))
    angle = np.zeros(len(rects))
    for index in np.unique(rects.view):
        rows = np.nonzero(rects.view == index)[0]
        view = crop.views[index]
        # Pixel x covers [x, x + 1): the centre of [x0, x0 + 3s) is x0 + 1.5 s - 0.5 in pixel-centre units.
        local = np.column_stack([rects.x0[rows] + 1.5 * rects.strip[rows] - 0.5, rects.y0[rows] + rects.height[rows] / 2 - 0.5])
        in_crop = local @ view.to_crop[:, :2].T + view.to_crop[:, 2]
        centre[rows] = crop.origin + (in_crop + 0.5) / crop.scale - 0.5
        angle[rows] = view.angle
    return centre, angle, 3 * rects.strip / crop.scale, rects.height / crop.scale


def from_image(crop: Crop, centre: np.ndarray, angle: np.ndarray, opening: np.ndarray, plate: np.ndarray) -> Rectangles:
    """The view rectangles nearest to full-image rectangles (angle snapped to the nearest view)."""
    n = len(centre)
    k = np.round(np.mod(angle, math.pi) / (math.pi / len(crop.views))).astype(np.int64) % len(crop.views)
    strip = np.maximum(1, np.round(opening * crop.scale / 3)).astype(np.int64)
    height = np.maximum(1, np.round(plate * crop.scale)).astype(np.int64)
    x0 = np.zeros(n, dtype=np.int64)
    y0 = np.zeros(n, dtype=np.int64)
    for index in np.unique(k):
        rows = np.nonzero(k == index)[0]
        view = crop.views[index]
        in_crop = (centre[rows] - crop.origin + 0.5) * crop.scale - 0.5
        local = in_crop @ view.from_crop[:, :2].T + view.from_crop[:, 2]
        x0[rows] = np.round(local[:, 0] + 0.5 - 1.5 * strip[rows]).astype(np.int64)
        y0[rows] = np.round(local[:, 1] + 0.5 - height[rows] / 2).astype(np.int64)
    size = crop.views[0].size
    x0 = np.clip(x0, 0, size - 3 * strip)
    y0 = np.clip(y0, 0, size - height)
    return Rectangles(k, x0, y0, strip, height)


def non_maximum_suppression(centre: np.ndarray, angle: np.ndarray, scores: np.ndarray, radius_px: float,
                            angle_deg: float, keep: int) -> list[int]:
    """Greedy: the best rectangle suppresses those whose centre is within ``radius_px`` and
    whose angle is within ``angle_deg`` of it; then the best one left, up to ``keep``."""
    order = np.argsort(-scores, kind="stable")
    centre, angle = centre[order], angle[order]
    alive = np.ones(len(order), dtype=bool)
    limit = math.radians(angle_deg)
    chosen: list[int] = []
    while len(chosen) < keep and alive.any():
        i = int(np.argmax(alive))  # the best one not suppressed
        chosen.append(int(order[i]))
        diff = np.abs((angle - angle[i] + math.pi / 2) % math.pi - math.pi / 2)
        near = np.hypot(centre[:, 0] - centre[i, 0], centre[:, 1] - centre[i, 1]) < radius_px
        alive &= ~(near & (diff < limit))
        alive[i] = False
    return chosen
