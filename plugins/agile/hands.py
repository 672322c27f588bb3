"""Hand hypotheses at one sample: rotate about the curvature axis, slide the fingers, deepen the bite.

Hand frame (the grasp pose's): x = closing axis, y = finger pad width (the curvature
axis), z = approach; its origin is the centre between the fingertips.  The hand comes in
along z from far back, so a finger collides with every point in its column at or
behind its tip, and the palm with every point in its footprint behind the finger base.
Every point of the scene counts (table, the object, its neighbours), and the table plane
is checked too, where the camera could not see it (under and behind the objects).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_daemon.types import TablePlane

from .params import AgileParams

PALM_THICKNESS = 0.066  # m: the Panda hand mesh behind the finger base (sim PANDA_PALM_Z)


@dataclass(frozen=True)
class Hand:
    """One collision-free placement."""

    position: np.ndarray  # (3,) centre between the fingertips, base frame
    approach: np.ndarray  # (3,)
    closing: np.ndarray  # (3,)
    axis: np.ndarray  # (3,) finger pad width direction (the curvature axis)
    width: float  # m, opening to command
    bite: float  # m, fingertips past the sample
    closing_points: np.ndarray  # (K, 3) in the hand frame
    closing_normals: np.ndarray  # (K, 3) in the hand frame
    segment_id: int  # the segment the sample was on


def rotations(
    normal: np.ndarray, axis: np.ndarray, binormal: np.ndarray, count: int, through_normal: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Approaches and closing axes of the hand turned about ``axis`` over [-90°, 90°);
    ``through_normal``: one of them straight along the normal (a top frame's straight-down grasp)."""
    angles = np.linspace(-np.pi / 2, np.pi / 2, count, endpoint=False)
    if through_normal:
        angles = angles - angles[count // 2]
    elif count > 1:
        angles = angles + np.pi / (2 * count)
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    approaches = -(cos * normal + sin * binormal)
    closings = -sin * normal + cos * binormal
    return approaches, closings


COLUMN_BIN = 0.002  # m: points are binned along the closing axis; a column takes every bin it touches


class ColumnMinima:
    """Smallest z (depth along the approach) of the points in each bin along x, per rotation;
    the smallest over a column [low, high] is then a min over a few bins (conservative by up
    to one bin), instead of a mask over every point for every slot."""

    def __init__(self, x: np.ndarray, z: np.ndarray, in_slab: np.ndarray, reach: float):
        self.reach = reach
        bins = int(np.ceil(2 * reach / COLUMN_BIN)) + 1
        index = np.floor((x + reach) / COLUMN_BIN).astype(np.int64)
        keep = in_slab & (index >= 0) & (index < bins)
        rows = np.broadcast_to(np.arange(x.shape[0])[:, None], x.shape)
        self.minima = np.full((x.shape[0], bins), np.inf)
        np.minimum.at(self.minima, (rows[keep], index[keep]), z[keep])

    def column(self, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        """(T, S) for column bounds ``low``, ``high`` of shape (S,)."""
        last = self.minima.shape[1] - 1
        first_bins = np.clip(np.floor((low + self.reach) / COLUMN_BIN).astype(np.int64), 0, last)
        last_bins = np.clip(np.floor((high + self.reach) / COLUMN_BIN).astype(np.int64), 0, last)
        return np.column_stack([self.minima[:, a : b + 1].min(axis=1) for a, b in zip(first_bins, last_bins)])


def hands_at_sample(
    sample: np.ndarray,
    frame: tuple[np.ndarray, np.ndarray, np.ndarray],
    points: np.ndarray,
    normals: np.ndarray,
    owners: np.ndarray,
    table: TablePlane | None,
    camera_position: np.ndarray,
    max_opening: float,
    params: AgileParams,
    segment_id: int,
    through_normal: bool = False,
) -> list[Hand]:
    normal, axis, binormal = frame
    approaches, closings = rotations(normal, axis, binormal, params.num_rotations, through_normal)
    view = sample - camera_position
    view /= max(np.linalg.norm(view), 1e-12)
    # Not from behind the object (the camera never saw what a hand would meet there), not from below.
    keep = (approaches @ view > 0.0) & (approaches[:, 2] <= np.cos(np.radians(180.0 - params.max_approach_up_deg)) + 1e-9)
    approaches, closings = approaches[keep], closings[keep]
    if len(approaches) == 0:
        return []
    relative = points - sample
    x = closings @ relative.T  # (T, K)
    y = np.broadcast_to(relative @ axis, x.shape)
    z = approaches @ relative.T

    opening = max_opening
    finger = params.finger_width
    half = opening / 2
    limit = half - 0.005
    slots = np.linspace(-limit, limit, params.num_slots) if params.num_slots > 1 else np.zeros(1)
    slots = np.broadcast_to(slots, (len(approaches), len(slots)))
    slack = params.clearance
    finger_slab = np.abs(y) <= params.hand_height / 2 + slack
    palm_slab = np.abs(y) <= params.palm_height / 2 + slack
    reach = limit + params.palm_length / 2 + COLUMN_BIN
    fingers = ColumnMinima(x, z, finger_slab, reach)
    left = fingers.column(slots[0] - half - finger - slack, slots[0] - half + slack)
    right = fingers.column(slots[0] + half - slack, slots[0] + half + finger + slack)
    palm = ColumnMinima(x, z, palm_slab, reach).column(slots[0] - params.palm_length / 2, slots[0] + params.palm_length / 2)
    deepest = np.minimum(np.minimum(left, right), palm + params.hand_depth) - slack  # (T, S)

    depths = np.arange(params.init_bite, params.max_bite + 1e-9, params.bite_step)  # (D,)
    feasible = depths[None, None, :] <= deepest[..., None]  # (T, S, D)
    if table is not None:
        feasible &= _clear_of_table(sample, approaches, closings, axis, slots, depths, table, opening, params)
    any_depth = feasible.any(axis=2)  # (T, S)
    # The deepest free bite of each placement (feasible depths need not be contiguous).
    bite = depths[feasible.shape[2] - 1 - np.argmax(feasible[..., ::-1], axis=2)]  # (T, S)
    hands = []
    for t in np.nonzero(any_depth.any(axis=1))[0]:
        regions = (
            finger_slab[t][None]
            & (np.abs(x[t][None] - slots[t][:, None]) < half)
            & (z[t][None] <= bite[t][:, None])
            & (z[t][None] >= bite[t][:, None] - params.hand_depth)
        )  # (S, K)
        held = regions.sum(axis=1)
        # A hand closing on two objects lifts either (or both): the region holds this one only.
        foreign = (regions & ((owners >= 0) & (owners != segment_id))[None]).sum(axis=1)
        valid = np.nonzero(any_depth[t] & (held >= params.min_closing_points)
                           & (foreign <= params.max_foreign_fraction * held))[0]
        if len(valid) == 0:
            continue
        s = valid[len(valid) // 2]  # the middle placement, as AGILE
        hands.append(_hand(sample, approaches[t], closings[t], axis, x[t], z[t], finger_slab[t], palm_slab[t],
                           slots[t, s], bite[t, s], regions[s], relative, normals, opening, params, segment_id))
    return hands


def _hand(sample, approach, closing, axis, x, z, finger_slab, palm_slab, slot, d, region, relative, normals,
          opening, params, segment_id) -> Hand:
    xs = x[region]
    low, high = float(xs.min()), float(xs.max())
    centre = (low + high) / 2
    width = min(high - low + params.width_margin, opening)
    # The fingers, narrower and centred on the object, must still come in free; otherwise the
    # hand keeps the placement it was found at, fully open.
    half = width / 2
    finger = params.finger_width
    slack = params.clearance
    behind_tip = z <= d - slack
    hit = finger_slab & behind_tip & (
        ((x >= centre - half - finger - slack) & (x <= centre - half + slack))
        | ((x >= centre + half - slack) & (x <= centre + half + finger + slack))
    )
    if hit.any():
        centre, width = slot, opening
    rotation = np.column_stack([closing, np.cross(approach, closing), approach])  # hand axes in the base frame
    position = sample + rotation @ np.array([centre, 0.0, d])
    local_points = relative[region] @ rotation
    local_points[:, 0] -= centre
    local_points[:, 2] -= d
    return Hand(
        position=position,
        approach=approach,
        closing=closing,
        axis=axis,
        width=float(width),
        bite=float(d),
        closing_points=local_points,
        closing_normals=normals[region] @ rotation,
        segment_id=segment_id,
    )


def _clear_of_table(sample, approaches, closings, axis, slots, depths, table, opening, params) -> np.ndarray:
    """(T, S, D): every corner of both fingers and of the palm stays above the table plane."""
    n = table.normal
    height = float(table.height_of(sample[None])[0])
    outer = opening / 2 + params.finger_width
    # Corners relative to (slot, 0, depth) in the hand frame.
    corners = np.array(
        [[sx * outer, sy * params.hand_height / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)]
        + [
            [sx * params.palm_length / 2, sy * params.palm_height / 2, -params.hand_depth - back]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for back in (0.0, PALM_THICKNESS)
        ]
    )
    along_closing = closings @ n  # (T,)
    along_approach = approaches @ n
    along_axis = float(axis @ n)
    lowest_corner = (corners[:, 0][None] * along_closing[:, None] + corners[:, 1][None] * along_axis
                     + corners[:, 2][None] * along_approach[:, None]).min(axis=1)  # (T,)
    heights = (height + lowest_corner[:, None, None] + slots[..., None] * along_closing[:, None, None]
               + depths[None, None, :] * along_approach[:, None, None])
    return heights >= params.table_clearance
