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
from functools import lru_cache

import numpy as np

from grasp_daemon.geometry import cross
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


def hand_rotation(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """The hand's axes (closing, finger pad width, approach) as columns, in the base frame.
    (``geometry.cross``: np.cross costs ~0.1 ms on two 3-vectors.)"""
    return np.column_stack([closing, cross(approach, closing), approach])


def rotations(
    normal: np.ndarray, axis: np.ndarray, binormal: np.ndarray, count: int, through_normal: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Approaches and closing axes of the hand turned about ``axis`` over [-90°, 90°);
    ``through_normal``: one of them straight along the normal (a top frame's straight-down grasp)."""
    cos, sin = _rotation_angles(count, through_normal)
    approaches = -(cos * normal + sin * binormal)
    closings = -sin * normal + cos * binormal
    return approaches, closings


@lru_cache(maxsize=16)
def _rotation_angles(count: int, through_normal: bool) -> tuple[np.ndarray, np.ndarray]:
    angles = np.linspace(-np.pi / 2, np.pi / 2, count, endpoint=False)
    if through_normal:
        angles = angles - angles[count // 2]
    elif count > 1:
        angles = angles + np.pi / (2 * count)
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    cos.flags.writeable = sin.flags.writeable = False  # shared by every call
    return cos, sin


COLUMN_BIN = 0.002  # m: points are binned along the closing axis; a column takes every bin it touches


@dataclass(frozen=True)
class HandLayout:
    """What the search at every sample of a frame shares: the finger slots across the closing
    direction, the bites, and the bins along the closing axis each slot's fingers and palm cover.

    The scene's points are binned along x (the closing axis) per rotation, keeping each bin's
    smallest z (depth along the approach); a finger's or the palm's column is then a min over
    its bins (conservative by up to one bin), instead of a mask over every point for every slot."""

    opening: float
    slots: np.ndarray  # (S,) finger-centre offsets along the closing axis
    depths: np.ndarray  # (D,) bites tried
    reach: float  # bins cover [-reach, reach] along x
    bins: int
    left: np.ndarray  # (S, bins) True where a bin is outside the left finger's column at that slot
    right: np.ndarray
    palm: np.ndarray

    @classmethod
    def of(cls, params: AgileParams, max_opening: float) -> "HandLayout":
        half = max_opening / 2
        limit = half - 0.005
        slots = np.linspace(-limit, limit, params.num_slots) if params.num_slots > 1 else np.zeros(1)
        finger, slack = params.finger_width, params.clearance
        reach = limit + params.palm_length / 2 + COLUMN_BIN
        bins = int(np.ceil(2 * reach / COLUMN_BIN)) + 1

        def outside(low: np.ndarray, high: np.ndarray) -> np.ndarray:
            first = np.clip(np.floor((low + reach) / COLUMN_BIN).astype(np.int64), 0, bins - 1)
            last = np.clip(np.floor((high + reach) / COLUMN_BIN).astype(np.int64), 0, bins - 1)
            every = np.arange(bins)
            return (every < first[:, None]) | (every > last[:, None])

        return cls(
            opening=max_opening,
            slots=slots,
            depths=np.arange(params.init_bite, params.max_bite + 1e-9, params.bite_step),
            reach=reach,
            bins=bins,
            left=outside(slots - half - finger - slack, slots - half + slack),
            right=outside(slots + half - slack, slots + half + finger + slack),
            palm=outside(slots - params.palm_length / 2, slots + params.palm_length / 2),
        )

    def column_minima(self, x: np.ndarray, z: np.ndarray, in_slab: np.ndarray | None = None) -> np.ndarray:
        """(T, bins): the smallest z of the points (those in ``in_slab`` (K,), default all) in each bin, per rotation."""
        index = np.floor((x + self.reach) / COLUMN_BIN).astype(np.int64)
        keep = (index >= 0) & (index < self.bins)
        if in_slab is not None:
            keep &= in_slab[None]
        # One flat index per (rotation, bin): np.minimum.at is much faster on 1-D indices.
        cells = (index + (np.arange(x.shape[0]) * self.bins)[:, None])[keep]
        minima = np.full(x.shape[0] * self.bins, np.inf)
        np.minimum.at(minima, cells, z[keep])
        return minima.reshape(x.shape[0], self.bins)


def _column(minima: np.ndarray, outside: np.ndarray) -> np.ndarray:
    """(T, S): the smallest z over each slot's column of bins."""
    return np.where(outside[None], np.inf, minima[:, None, :]).min(axis=2)


def hands_at_sample(
    sample: np.ndarray,
    frame: tuple[np.ndarray, np.ndarray, np.ndarray],
    points: np.ndarray,
    normals: np.ndarray,
    owners: np.ndarray,
    table: TablePlane | None,
    camera_position: np.ndarray,
    layout: HandLayout,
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
    # Only points in the palm's slab across the curvature axis can meet the hand (the
    # fingers' slab is inside it): the rest are dropped before the per-rotation work.
    across = relative @ axis
    slack = params.clearance
    in_reach = np.abs(across) <= params.palm_height / 2 + slack
    relative, normals, owners, across = relative[in_reach], normals[in_reach], owners[in_reach], across[in_reach]
    x = closings @ relative.T  # (T, K)
    z = approaches @ relative.T
    finger_slab = np.abs(across) <= params.hand_height / 2 + slack  # (K,)

    half = layout.opening / 2
    slots, depths = layout.slots, layout.depths
    fingers = layout.column_minima(x, z, finger_slab)
    palm = _column(layout.column_minima(x, z), layout.palm)  # every point left is in the palm's slab
    left, right = _column(fingers, layout.left), _column(fingers, layout.right)
    deepest = np.minimum(np.minimum(left, right), palm + params.hand_depth) - slack  # (T, S)

    feasible = depths[None, None, :] <= deepest[..., None]  # (T, S, D)
    if table is not None:
        feasible &= _clear_of_table(sample, approaches, closings, axis, slots, depths, table, layout.opening, params)
    any_depth = feasible.any(axis=2)  # (T, S)
    # The deepest free bite of each placement (feasible depths need not be contiguous).
    bite = depths[feasible.shape[2] - 1 - np.argmax(feasible[..., ::-1], axis=2)]  # (T, S)
    free = np.nonzero(any_depth.any(axis=1))[0]  # the rotations with a free placement
    if len(free) == 0:
        return []
    x_free, z_free, bite_free = x[free][:, None, :], z[free][:, None, :], bite[free][..., None]
    regions = (
        finger_slab[None, None]
        & (np.abs(x_free - slots[None, :, None]) < half)
        & (z_free <= bite_free)
        & (z_free >= bite_free - params.hand_depth)
    )  # (F, S, K)
    held = regions.sum(axis=2)
    # A hand closing on two objects lifts either (or both): the region holds this one only.
    foreign = (regions & ((owners >= 0) & (owners != segment_id))[None, None]).sum(axis=2)
    valid = any_depth[free] & (held >= params.min_closing_points) & (foreign <= params.max_foreign_fraction * held)
    hands = []
    for row in np.nonzero(valid.any(axis=1))[0]:
        placements = np.nonzero(valid[row])[0]
        s, t = placements[len(placements) // 2], free[row]  # the middle placement, as AGILE
        hands.append(_hand(sample, approaches[t], closings[t], axis, x[t], z[t], finger_slab,
                           slots[s], bite[t, s], regions[row, s], relative, normals, layout.opening, params, segment_id))
    return hands


def _hand(sample, approach, closing, axis, x, z, finger_slab, slot, d, region, relative, normals,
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
    rotation = hand_rotation(approach, closing)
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
