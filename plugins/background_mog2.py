"""Background stage ``mog2``: colour mixture-of-Gaussians plus a depth-difference model.

Paper 000 §4 subtracts a picture of the empty workspace with OpenCV's
Mixture-of-Gaussians and dilates the result, because the subtraction tends to
miss parts of the object.  Colour alone misses objects that look like the
table, so a per-pixel background depth (running mean of the smoothed depth of
the background frames) votes too: the foreground is the union of both.  The
colour model works on 2x2 block means by default (``color_downsample``): a
quarter of the cost, and the dilation covers the coarser outline.
"""

from __future__ import annotations

import logging
from typing import Literal

import cv2
import numpy as np
from pydantic import Field

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.perception.depth import smooth_depth
from grasp_daemon.stages import BackgroundModel, StageParams, StageSpec
from grasp_daemon.types import ForegroundMask, Frame

log = logging.getLogger(__name__)


class Mog2Params(StageParams):
    learn_frames: int = Field(
        default=0, ge=0, description="also learn from the first N frames (0: only from frames flagged background)"
    )
    history: int = Field(default=500, gt=0, description="frames the model averages over")
    var_threshold: float = Field(
        default=16.0, gt=0, description="MOG2 squared Mahalanobis distance above which a colour is foreground"
    )
    depth_threshold_m: float = Field(
        default=0.01, gt=0, description="depth change from the background that makes a pixel foreground, m"
    )
    dilate_px: int = Field(default=7, ge=0, description="radius the foreground is grown by, pixels")
    median_ksize: Literal[1, 3, 5] = Field(default=5, description="median filter of the depth smoothing")
    color_downsample: Literal[1, 2] = Field(
        default=2, description="the colour model sees every 2x2 block as one pixel (1: full resolution)"
    )


class Mog2Background(BackgroundModel):
    """Learns from background frames; afterwards marks what differs in colour or depth."""

    def __init__(self, params: Mog2Params):
        self.params = params
        self._dilation_kernel = cv2.getStructuringElement(
            cv2.MORPH_ELLIPSE, (2 * params.dilate_px + 1, 2 * params.dilate_px + 1)
        )
        self._reset(shape=None)

    def _reset(self, shape: tuple[int, int] | None) -> None:
        self._shape = shape
        self._frames_seen = 0
        self._frames_learned = 0
        self._color_model = cv2.createBackgroundSubtractorMOG2(
            history=self.params.history, varThreshold=self.params.var_threshold, detectShadows=False
        )
        self._background_depth: np.ndarray | None = None  # running mean, 0 = never seen valid depth
        self._depth_samples: np.ndarray | None = None  # valid samples per pixel, capped at history

    def apply(self, frame: Frame) -> ForegroundMask:
        shape = frame.depth.shape
        if frame.color.shape[:2] != shape:
            raise ValueError(f"color {frame.color.shape[:2]} and depth {shape} differ in size")
        if self._shape != shape:
            if self._shape is not None:
                log.warning("frame size changed from %s to %s: background model reset", self._shape, shape)
            self._reset(shape)

        depth = smooth_depth(frame.depth, self.params.median_ksize)
        learn = frame.header.background or self._frames_seen < self.params.learn_frames
        self._frames_seen += 1
        if learn:
            # Filled holes (the depth filter's, when it says which pixels it measured) do not
            # become background depth: only measurements do.
            self._learn(frame.color, depth, None if frame.measured is None else frame.measured & (depth > 0))
            return ForegroundMask(mask=np.zeros(shape, dtype=bool), depth=depth, learned=True)
        if self._frames_learned == 0:
            return ForegroundMask(mask=np.ones(shape, dtype=bool), depth=depth, learned=False)

        color_foreground = self._color_model.apply(self._color_input(frame.color), learningRate=0.0) > 0
        if self.params.color_downsample > 1:
            color_foreground = cv2.resize(
                color_foreground.view(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST
            ).view(bool)
        background_missing = self._depth_samples == 0
        depth_foreground = background_missing | (np.abs(depth - self._background_depth) > self.params.depth_threshold_m)
        foreground = (color_foreground | depth_foreground).astype(np.uint8)
        if self.params.dilate_px > 0:
            foreground = cv2.dilate(foreground, self._dilation_kernel)
        return ForegroundMask(mask=foreground.astype(bool), depth=depth, learned=True)

    def _color_input(self, color: np.ndarray) -> np.ndarray:
        """The image the colour model works on.  MOG2 costs ~7 ms per 640x480 frame; on 2x2 block
        means (which also average out sensor noise) a quarter of that, and the foreground
        is dilated by ``dilate_px`` afterwards anyway."""
        factor = self.params.color_downsample
        if factor == 1:
            return color
        height, width = color.shape[:2]
        return cv2.resize(color, (max(1, width // factor), max(1, height // factor)), interpolation=cv2.INTER_AREA)

    def _learn(self, color: np.ndarray, depth: np.ndarray, valid: np.ndarray | None = None) -> None:
        self._frames_learned += 1
        # Same schedule for colour and depth: a plain mean over the first `history`
        # frames, then an exponential average that forgets older backgrounds.
        self._color_model.apply(self._color_input(color), learningRate=1.0 / min(self._frames_learned, self.params.history))
        if self._background_depth is None:
            self._background_depth = np.zeros_like(depth)
            self._depth_samples = np.zeros(depth.shape, dtype=np.int32)
        if valid is None:
            valid = depth > 0
        self._depth_samples[valid] = np.minimum(self._depth_samples[valid] + 1, self.params.history)
        rate = 1.0 / self._depth_samples[valid]
        self._background_depth[valid] += rate * (depth[valid] - self._background_depth[valid])


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="background",
            name="mog2",
            params=Mog2Params,
            factory=Mog2Background,
            summary="OpenCV MOG2 on colour plus a depth-difference model, learnt from background frames",
        )
    ]
