"""The simulated Panda hand as boxes (palm and finger pads) and whether it meets the scene on its way
to a grasp: a check on the scene's points, for a detector to drop poses the executor would abort
with ``collision_on_approach``; and the objects' hidden sides, which that check cannot see."""

from __future__ import annotations

import math

import cv2
import numpy as np

from grasp_daemon.geometry import cross
from grasp_daemon.types import TablePlane

# The simulated Franka Panda hand (grasp_daemon/sim/gripper.py): its palm's collision mesh
# spans ±PALM_HALF_LENGTH_M along the closing axis and ±PALM_HALF_WIDTH_M across it and starts
# FINGER_LENGTH_M behind the fingertips; each finger pad is FINGER_THICKNESS_M thick (along the
# closing axis, outside the opening) and FINGER_PAD_WIDTH_M wide.
PALM_HALF_LENGTH_M = 0.104
PALM_HALF_WIDTH_M = 0.032
FINGER_LENGTH_M = 0.046
FINGER_THICKNESS_M = 0.014
FINGER_PAD_WIDTH_M = 0.021
HAND_REACH_M = math.hypot(PALM_HALF_LENGTH_M, PALM_HALF_WIDTH_M) + 0.01


def hand_collides(points: np.ndarray, position: np.ndarray, approach: np.ndarray, closing: np.ndarray,
                  width: float, clearance: float) -> bool:
    """Would the hand, opened to ``width`` and swept along ``approach`` to ``position`` (the
    centre between the fingertips), meet one of the scene's ``points``?  Whatever lies behind
    the fingertips in a finger's footprint, or behind the palm's face in the palm's footprint,
    is on the sweep (the executor's approach is straight along ``approach``)."""
    return hand_collisions(points, position, approach, closing, [width], clearance)[0]


def hand_collisions(points: np.ndarray, position: np.ndarray, approach: np.ndarray, closing: np.ndarray,
                    widths, clearance: float) -> list[bool]:
    """``hand_collides`` for each of several openings of the same grasp (the points' projections
    are computed once)."""
    relative = points - position
    behind = relative @ -approach  # distance behind the fingertips, towards the palm
    candidate = behind >= -clearance
    relative, behind = relative[candidate], behind[candidate]
    along = np.abs(relative @ closing)
    side = cross(approach, closing)
    across = np.abs(relative @ side)
    in_palm = ((behind >= FINGER_LENGTH_M - clearance) & (along <= PALM_HALF_LENGTH_M + clearance)
               & (across <= PALM_HALF_WIDTH_M + clearance))
    if in_palm.any():
        return [True] * len(widths)
    near_finger = across <= FINGER_PAD_WIDTH_M / 2 + clearance
    along = along[near_finger]
    return [bool(((along >= width / 2 - clearance) & (along <= width / 2 + FINGER_THICKNESS_M + clearance)).any())
            for width in widths]


def hidden_walls(points: np.ndarray, table: TablePlane | None, spacing: float) -> np.ndarray:
    """(M, 3) points on the walls of an object's footprint, from the table up to its top.

    One camera sees an object's front and top only: its back (and whatever of it bulges out
    below the visible rim) has no points, so a finger found free in the visible cloud can land
    in it.  The object is taken as solid inside the convex hull of its points' footprint
    (x, y), from the table (or its lowest point without one) to its top (98th percentile of z,
    robust to stray points); the hull's outline is sampled every ``spacing`` m along and up.
    """
    if len(points) < 3:
        return np.zeros((0, 3))
    hull = cv2.convexHull(points[:, :2].astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if len(hull) < 2:
        return np.zeros((0, 3))
    edges = np.roll(hull, -1, axis=0) - hull
    steps = np.maximum(1, np.ceil(np.linalg.norm(edges, axis=1) / spacing)).astype(int)
    fraction = np.concatenate([np.arange(n) / n for n in steps])
    ring = np.repeat(hull, steps, axis=0) + np.repeat(edges, steps, axis=0) * fraction[:, None]
    top = float(np.percentile(points[:, 2], 98))
    bottom = float(points[:, 2].min()) if table is None else table.z_at(ring.mean(axis=0))
    levels = np.arange(bottom, top + 1e-9, spacing)
    if len(levels) == 0:
        levels = np.array([top])
    return np.column_stack([np.repeat(ring, len(levels), axis=0), np.tile(levels, len(ring))])
