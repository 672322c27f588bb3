"""Depth pre-processing before the stages, after librealsense's post-processing chain.

Intel's "Depth Post-Processing for Intel RealSense D400 Depth Cameras" runs, in order, a
spatial edge-preserving filter, a temporal filter and hole filling; this module does the
same on the daemon's float32 metre depth (0 = no measurement), every number a setting of
``depth_filter:`` in the config (docs/perception/depth_filter.md):

* **spatial**: a recursive exponential filter ``y[i] = alpha x[i] + (1 - alpha) y[i-1]``
  run left→right, right→left, top→bottom and bottom→top, ``iterations`` times.  The
  recursion restarts (``y[i] = x[i]``) where neighbouring depths differ by more than
  ``delta`` or either is a hole, so it never smooths across a depth step or into a hole
  (the domain transform's edge stop on the input's neighbour differences).
* **temporal**: per pixel, the exponential average of the frames
  ``y = alpha x + (1 - alpha) y_prev`` while the depth stays within ``delta`` of the last
  value (a larger change restarts it); a hole takes the last value if the pixel was valid in
  at least ``persistence_valid`` of the last ``persistence_frames`` frames.
* **holes**: every remaining hole takes the farthest or the nearest depth on its rim, or the
  nearest valid pixel to its left in the row.

A filled pixel is not a measurement.  :meth:`DepthFilterChain.apply` returns the frame with
the filtered depth and ``measured``: the pixels the sensor measured in this frame.  The
pipeline keeps every other pixel out of the foreground, so a filled pixel never becomes a
foreground or segment point; it stays in the depth image (normals, image features) and in
the scene cloud, where it is an obstacle at its filled depth.

The recursion is vectorised with a prefix scan (recursive doubling): the pass is the linear
recurrence ``y[i] = w[i] y[i-1] + (1 - w[i]) x[i]`` with ``w = (1 - alpha)`` on connected
neighbours and 0 at a restart, and ``levels`` doublings combine spans of 1, 2, 4, ... pixels
until the weight left beyond the span, at most ``(1 - alpha) ** 2**levels``, is below
:data:`SCAN_TOLERANCE`.  Every pass runs along axis 0 of a C-contiguous image (whole rows
per numpy operation); the horizontal passes run on the transposed image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from grasp_daemon.types import Frame

# The scan stops doubling once the weight it leaves out is below this (relative to the depth:
# 1e-4 of 1 m is 0.1 mm, far below any sensor's noise); alpha 0.5 needs 4 doublings (16 px).
SCAN_TOLERANCE = 1e-4
# Stands in for a hole inside the spatial filter: no valid depth is within delta of it, so
# every hole restarts the recursion on both sides (and 0 * hole is 0, unlike NaN).
_HOLE = np.float32(-1e6)
_POPCOUNT = np.array([bin(value).count("1") for value in range(256)], dtype=np.uint8)


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SpatialFilterSettings(_Settings):
    """The edge-preserving spatial filter (librealsense ``spatial_filter``, without its hole filling)."""

    enabled: bool = Field(default=True, description="run the spatial filter (when depth_filter.enabled)")
    alpha: float = Field(default=0.5, gt=0, le=1, description="weight of the new pixel in the recursive "
                         "average: 1 = no smoothing, smaller = stronger")
    delta: float = Field(default=0.02, gt=0, le=1, description="a depth step larger than this between neighbouring "
                         "pixels is an edge the filter does not smooth across, m")
    iterations: int = Field(default=2, ge=1, le=5, description="repetitions of the four passes (x, then y)")


class TemporalFilterSettings(_Settings):
    """The temporal filter (librealsense ``temporal_filter``)."""

    enabled: bool = Field(default=True, description="run the temporal filter (when depth_filter.enabled)")
    alpha: float = Field(default=0.4, gt=0, le=1, description="weight of the new frame in the per-pixel average: "
                         "1 = no averaging")
    delta: float = Field(default=0.02, gt=0, le=1, description="a depth change larger than this from the last "
                         "value restarts the pixel's average (motion, not noise), m")
    persistence_valid: int = Field(default=2, ge=0, le=8, description="a hole takes the pixel's last value if it "
                                   "was valid in at least this many of the last persistence_frames frames (0: never)")
    persistence_frames: int = Field(default=4, ge=1, le=8, description="the frames persistence_valid counts over "
                                    "(this one included)")
    reset_gap_s: float = Field(default=1.0, gt=0, le=3600, description="a frame this much later than the previous "
                               "one (or earlier) starts the history afresh: the stream was interrupted")

    @model_validator(mode="after")
    def _persistence_within_window(self) -> "TemporalFilterSettings":
        if self.persistence_valid > self.persistence_frames:
            raise ValueError(f"persistence_valid ({self.persistence_valid}) must be at most persistence_frames "
                             f"({self.persistence_frames})")
        return self


class HoleFillingSettings(_Settings):
    """Hole filling (librealsense ``hole_filling_filter``)."""

    enabled: bool = Field(default=True, description="fill the holes left after the other filters")
    mode: Literal["nearest", "farthest", "left"] = Field(
        default="nearest", description="nearest / farthest: each hole takes the smallest / largest depth on its rim; "
        "left: each hole pixel takes the nearest valid pixel to its left in its row (none there: stays a hole)")
    max_hole_pixels: int = Field(default=0, ge=0, le=1 << 26, description="nearest / farthest: holes with more "
                                 "pixels than this stay holes (0: fill every hole)")


class DepthFilterSettings(_Settings):
    """Depth pre-processing on every frame before the background stage (docs/perception/depth_filter.md).

    Off by default: the stages' parameters were chosen on unfiltered depth, and the background
    stage (mog2) smooths and fills depth itself."""

    enabled: bool = Field(default=False, description="run the chain (false: the frames reach the stages as decoded)")
    spatial: SpatialFilterSettings = SpatialFilterSettings()
    temporal: TemporalFilterSettings = TemporalFilterSettings()
    hole_filling: HoleFillingSettings = HoleFillingSettings()


def scan_levels(alpha: float, tolerance: float = SCAN_TOLERANCE) -> int:
    """Doublings after which the weight ``(1 - alpha) ** 2**levels`` left beyond the span is below ``tolerance``."""
    if alpha >= 1:
        return 0
    span = math.log(tolerance) / math.log(1.0 - alpha)
    return max(1, math.ceil(math.log2(max(span, 2.0))))


class SpatialFilter:
    """The edge-preserving recursive filter; buffers are kept between frames of one size."""

    def __init__(self, settings: SpatialFilterSettings):
        self.settings = settings
        self.levels = scan_levels(settings.alpha)
        self._shape: tuple[int, int] | None = None

    def _buffers(self, shape: tuple[int, int]) -> list[np.ndarray]:
        if self._shape not in (shape, shape[::-1]):
            self._shape = shape
            self._by_orientation = {
                orientation: [np.empty(orientation, dtype=np.float32) for _ in range(5)]
                for orientation in (shape, shape[::-1])
            }
        return self._by_orientation[shape]

    def apply(self, depth: np.ndarray) -> np.ndarray:
        """The filtered copy of ``depth`` (float32 metres, 0 = hole); holes stay 0."""
        settings = self.settings
        if settings.alpha >= 1:
            return depth.copy()
        holes = depth <= 0
        image = np.where(holes, _HOLE, depth).astype(np.float32, copy=False)
        # Each pass runs down or up the rows of a contiguous image, the x passes on the
        # transposed image.  The order alternates, (y, x), (x, y), ..., so that the
        # iterations take one transpose each, not two.
        for _ in range(settings.iterations):
            for half in range(2):
                image = self._pass(image, reverse=False)
                image = self._pass(image, reverse=True)
                if half == 0:
                    image = np.ascontiguousarray(cv2.transpose(image))
        if settings.iterations % 2 == 1:
            image = np.ascontiguousarray(cv2.transpose(image))
        return np.where(holes, np.float32(0), image)  # a new array: the buffers are the next frame's

    def _pass(self, x: np.ndarray, reverse: bool) -> np.ndarray:
        """One recursive pass down (``reverse``: up) the rows of ``x``: a new array."""
        w, spare, tmp, out_a, out_b = self._buffers(x.shape)
        y = out_b if x is out_a else out_a  # x may be the previous pass's result
        n = x.shape[0]
        one_minus_alpha = np.float32(1.0 - self.settings.alpha)
        # Row i's predecessor is row i-1 (down) or i+1 (up); the first row has none (weight 0).
        here, before = (slice(None, -1), slice(1, None)) if reverse else (slice(1, None), slice(None, -1))
        w[-1 if reverse else 0] = 0
        difference = tmp[here]
        cv2.absdiff(x[here], x[before], dst=difference)
        # (1 - alpha) where the step to the predecessor is at most delta, else 0: a restart.
        cv2.threshold(difference, self.settings.delta, float(one_minus_alpha), cv2.THRESH_BINARY_INV, dst=w[here])
        np.multiply(w, x, out=y)
        np.subtract(x, y, out=y)  # (1 - w) x: the pixel's own share
        for level in range(self.levels):
            step = 1 << level
            if step >= n:
                break
            here, before = (slice(None, -step), slice(step, None)) if reverse else (slice(step, None), slice(None, -step))
            part = tmp[here]
            np.multiply(w[here], y[before], out=part)
            np.add(y[here], part, out=y[here])
            if level < self.levels - 1:
                # The weight of what lies beyond the doubled span: the product of the two halves'.
                kept = slice(n - step, None) if reverse else slice(0, step)
                spare[kept] = w[kept]
                np.multiply(w[here], w[before], out=spare[here])
                w, spare = spare, w
        return y


class TemporalFilter:
    """The per-pixel exponential average over frames, with persistence for holes.

    Its history belongs to one stream: :meth:`apply` starts afresh when the image size,
    the intrinsics or the camera pose change, when frame ids stop increasing (the camera
    restarted) or when frames are more than ``reset_gap_s`` apart."""

    def __init__(self, settings: TemporalFilterSettings):
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        self._last: np.ndarray | None = None  # the last filtered value of each pixel, 0 = never valid
        self._history: np.ndarray | None = None  # uint8 bits: valid in frame t, t-1, ... (bit 0 = newest)
        self._stream: tuple | None = None
        self._last_id: int | None = None
        self._last_stamp: int | None = None
        self.resets = 0

    def _continues(self, frame: Frame, shape: tuple[int, int]) -> bool:
        header = frame.header
        stream = (shape, header.intrinsics, tuple(map(tuple, header.camera_to_base)))
        continues = (
            self._last is not None and stream == self._stream
            and self._last_id is not None and header.frame_id > self._last_id
            and 0 <= header.stamp_ns - self._last_stamp <= self.settings.reset_gap_s * 1e9
        )
        self._stream, self._last_id, self._last_stamp = stream, header.frame_id, header.stamp_ns
        return continues

    def apply(self, frame: Frame, depth: np.ndarray) -> np.ndarray:
        settings = self.settings
        valid = depth > 0
        if not self._continues(frame, depth.shape):
            if self._last is not None:
                self.resets += 1
            self._last = depth.copy()
            self._history = valid.astype(np.uint8)
            return depth.copy()
        last = self._last
        had = last > 0
        averaged = valid & had & (cv2.absdiff(depth, last) <= np.float32(settings.delta))
        out = np.where(averaged, cv2.addWeighted(depth, settings.alpha, last, 1.0 - settings.alpha, 0.0), depth)
        # Bit 0 is this frame; the window keeps the newest persistence_frames bits.
        window = np.uint8((1 << settings.persistence_frames) - 1)
        history = ((self._history << np.uint8(1)) | valid.view(np.uint8)) & window
        if settings.persistence_valid > 0:
            persistent = ~valid & had & (cv2.LUT(history, _POPCOUNT) >= settings.persistence_valid)
            np.copyto(out, last, where=persistent)
        self._history = history
        # A hole keeps the pixel's last valid value (librealsense keeps it the same way).
        self._last = np.where(valid, out, last)
        return out


def fill_holes(depth: np.ndarray, settings: HoleFillingSettings) -> np.ndarray:
    """``depth`` with its holes (0) filled as ``settings.mode`` says; a new array."""
    holes = depth <= 0
    if not holes.any() or holes.all():
        return depth.copy()
    if settings.mode == "left":
        return _fill_from_left(depth, holes)
    count, labels = cv2.connectedComponents(holes.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    # The rim of a hole: its valid 4-neighbours.  Each rim pixel gets the label of the hole
    # next to it (dilating the labels; where two holes touch one pixel the larger label wins).
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    near_label = cv2.dilate(labels.astype(np.float32), cross)  # labels < 2**24 are exact in float32
    # Integer indices, not boolean masks: numpy gathers through a mask several times slower.
    rim = np.flatnonzero(~holes & (near_label > 0))
    rim_labels = near_label.ravel().take(rim).astype(np.intp)
    rim_depths = depth.ravel().take(rim)
    if settings.mode == "farthest":
        value = np.zeros(count, dtype=np.float32)
        np.maximum.at(value, rim_labels, rim_depths)
    else:
        value = np.full(count, np.inf, dtype=np.float32)
        np.minimum.at(value, rim_labels, rim_depths)
        value[~np.isfinite(value)] = 0
    value[0] = 0  # label 0: the valid pixels
    if settings.max_hole_pixels > 0:
        sizes = np.bincount(labels.ravel(), minlength=count)
        value[sizes > settings.max_hole_pixels] = 0
    out = depth.copy()
    inside = np.flatnonzero(holes)
    out.ravel()[inside] = value.take(labels.ravel().take(inside))
    return out


def _fill_from_left(depth: np.ndarray, holes: np.ndarray) -> np.ndarray:
    width = depth.shape[1]
    columns = np.where(holes, -1, np.arange(width, dtype=np.int32)[None, :])
    np.maximum.accumulate(columns, axis=1, out=columns)  # the last valid column at or left of each pixel
    source = np.where(columns >= 0, columns, 0) + np.arange(depth.shape[0], dtype=np.int32)[:, None] * width
    return np.where(holes & (columns >= 0), depth.ravel().take(source), depth)


@dataclass(frozen=True, eq=False)
class FilteredDepth:
    depth: np.ndarray  # (H, W) float32 metres, 0 = still a hole
    measured: np.ndarray  # (H, W) bool: the sensor measured the pixel in this frame


class DepthFilterChain:
    """Spatial → temporal → hole filling, as configured; one per camera stream (it keeps the
    temporal filter's history)."""

    def __init__(self, settings: DepthFilterSettings):
        self.settings = settings
        self.spatial = SpatialFilter(settings.spatial) if settings.spatial.enabled else None
        self.temporal = TemporalFilter(settings.temporal) if settings.temporal.enabled else None

    def filter(self, frame: Frame) -> FilteredDepth:
        depth = np.asarray(frame.depth, dtype=np.float32)
        if depth.ndim != 2:
            raise ValueError(f"depth must be a 2-D image, got shape {depth.shape}")
        measured = depth > 0  # a Frame's depth is 0 where missing (the decoder turns NaN, inf, <= 0 into 0)
        if self.spatial is not None:
            depth = self.spatial.apply(depth)
        if self.temporal is not None:
            depth = self.temporal.apply(frame, depth)
        if self.settings.hole_filling.enabled:
            depth = fill_holes(depth, self.settings.hole_filling)
        return FilteredDepth(depth=depth, measured=measured)

    def apply(self, frame: Frame) -> Frame:
        """The frame with the filtered depth and its ``measured`` mask."""
        filtered = self.filter(frame)
        return replace(frame, depth=filtered.depth, measured=filtered.measured)
