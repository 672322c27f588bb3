"""The way in: the hand starts ``approach_distance`` back along its approach (the executor's
pre-grasp point) and slides to the pose, so its palm sweeps a long box behind the fingers.

The hand search (``hands``) only looks at the scene points within ``search_radius`` of a
sample; a neighbour standing farther back, where the palm is at the pre-grasp point, is not
among them.  A tall neighbour behind a side grasp is the common case (standing bottles and
cylinders side by side).  This checks the whole swept box against the whole collision cloud,
for the few hands that are about to be returned only.
"""

from __future__ import annotations

import numpy as np

from .hands import PALM_THICKNESS, Hand, hand_rotation
from .params import AgileParams


def sweep_is_free(hand: Hand, points: np.ndarray, params: AgileParams) -> bool:
    """No point of ``points`` lies in the box the palm and the fingers sweep on the way in."""
    rotation = hand_rotation(hand.approach, hand.closing)
    local = (points - hand.position) @ rotation  # hand frame: z along the approach, 0 at the fingertips
    slack = params.clearance
    # Behind the finger base: the palm's footprint, from the pose back to the pre-grasp point.
    back = params.hand_depth + PALM_THICKNESS + params.approach_distance
    in_palm = (
        (np.abs(local[:, 0]) <= params.palm_length / 2)
        & (np.abs(local[:, 1]) <= params.palm_height / 2)
        & (local[:, 2] <= -params.hand_depth - slack)
        & (local[:, 2] >= -back)
    )
    if in_palm.any():
        return False
    # The fingers, from their tips at the pose back to the pre-grasp point.
    outer = hand.width / 2 + params.finger_width
    in_fingers = (
        (np.abs(local[:, 0]) >= hand.width / 2 + slack)
        & (np.abs(local[:, 0]) <= outer - slack)
        & (np.abs(local[:, 1]) <= params.hand_height / 2 - slack)
        & (local[:, 2] <= -slack)
        & (local[:, 2] >= -params.hand_depth - params.approach_distance)
    )
    return not in_fingers.any()
