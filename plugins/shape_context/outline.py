"""A segment's outline: its largest outer contour (OpenCV), resampled to equally spaced points."""

from __future__ import annotations

import cv2
import numpy as np

MIN_CONTOUR_POINTS = 8  # fewer contour pixels than this is no shape


def outline_points(mask: np.ndarray, count: int = 64, bbox: tuple[int, int, int, int] | None = None) -> np.ndarray | None:
    """(count, 2) float points (u, v) along the mask's largest outer contour, equally spaced by arc
    length; None when the mask holds no contour of at least ``MIN_CONTOUR_POINTS`` pixels.
    ``bbox`` (u_min, v_min, u_max, v_max), when known, spares scanning the whole mask for it."""
    if bbox is None:
        rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
        if len(rows) == 0:
            return None
        bbox = (cols[0], rows[0], cols[-1], rows[-1])
    # Only the bounding box (padded by 1 px so the contour closes): a whole-frame search costs ~10x more.
    left, top = max(bbox[0] - 1, 0), max(bbox[1] - 1, 0)
    crop = np.ascontiguousarray(mask[top:bbox[3] + 2, left:bbox[2] + 2], dtype=np.uint8)
    contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    contour = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64) + (left, top)
    if len(contour) < MIN_CONTOUR_POINTS:
        return None
    return resample_closed(contour, count)


def resample_closed(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` points equally spaced by arc length along the closed polyline ``points``."""
    closed = np.vstack([points, points[:1]])
    lengths = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    at = np.linspace(0.0, lengths[-1], count, endpoint=False)
    return np.column_stack([np.interp(at, lengths, closed[:, 0]), np.interp(at, lengths, closed[:, 1])])
