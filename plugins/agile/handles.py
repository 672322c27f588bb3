"""Handles: hands lined up along one axis with parallel approaches (AGILE's clustering).

A hand j belongs to hand i's handle when its axis and approach are within an angle of
i's and its centre lies within a distance of the line through i's centre along i's axis.
A long, straight graspable stretch (a handle, the side of a bottle) gathers many hands;
an isolated hand, often found on noise or an edge, gathers none.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def handle_members(
    positions: np.ndarray, axes: np.ndarray, approaches: np.ndarray, distance: float, angle_deg: float
) -> np.ndarray:
    """(N, N) bool: hand j is in hand i's handle (the diagonal is True)."""
    cos_limit = np.cos(np.radians(angle_deg))
    parallel_axes = np.abs(axes @ axes.T) >= cos_limit
    parallel_approaches = approaches @ approaches.T >= cos_limit
    offsets = positions[None, :, :] - positions[:, None, :]  # [i, j] = p_j - p_i
    along = np.einsum("ijk,ik->ij", offsets, axes)
    off_axis = np.linalg.norm(offsets - along[..., None] * axes[:, None, :], axis=2)
    return parallel_axes & parallel_approaches & (off_axis <= distance)


def one_per_handle(
    scores: np.ndarray, members: np.ndarray, limit: int, admissible: Callable[[int], bool] = lambda index: True
) -> list[int]:
    """Indices of the best hand of each handle, best first: the best hand left takes its
    handle's members out of the running.  A hand that is not ``admissible`` is passed over
    (its handle stays open to the others)."""
    order = np.argsort(-scores, kind="stable")
    taken = np.zeros(len(scores), dtype=bool)
    chosen = []
    for index in order:
        if taken[index] or not admissible(int(index)):
            continue
        chosen.append(int(index))
        taken |= members[index]
        if len(chosen) == limit:
            break
    return chosen
