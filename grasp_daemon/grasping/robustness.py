"""How well a grasp tolerates the cell: its expected success over perturbations of the pose,
estimated on the frame's points (after Dex-Net 2.0's robust grasp quality, which averages a grasp's
quality over perturbations; Mahler et al., RSS 2017).

A cell knows where the camera is only to within its calibration (``gripper.pose_uncertainty``):
a translation of ``translation_m`` and a rotation of ``rotation_deg`` about the camera, which at
the grasp adds ``rotation × distance from the camera``.  Each of ``samples`` perturbations moves the
hand by such an error (a fixed draw, so the ranking is deterministic) and asks, on the points:

- **free**: the hand's boxes (palm and fingers, :mod:`.hand`, opened to the published width) meet
  no point on the way in, and the fingertips stay above the table plane;
- **caught**: points of the grasp's segment lie between the finger pads, so closing meets the object.

Slips, most of an ideal cell's failures, were tried as a third term (the bite's depth, contact
normals out of a sampled friction cone, the centre of mass's lever about the closing line): on the
tuning objects none of them told a slip from a lift (ROC AUC 0.43–0.54 against the simulator's
outcomes, where the agile forest's own score reaches 0.83), so the quality leaves holding to the
detector's score (docs/robustness.md).

The robust quality is the share of perturbations that are free and caught; a pose's published score
becomes ``score × quality ** weight``.  The published width grows by the uncertainty on each side
(at most the gripper's opening), so the fingers still clear the object when it is not quite where
it was seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from grasp_daemon.geometry import cross
from grasp_daemon.grasping.hand import (
    FINGER_LENGTH_M,
    FINGER_PAD_WIDTH_M,
    FINGER_THICKNESS_M,
    HAND_REACH_M,
    PALM_HALF_LENGTH_M,
    PALM_HALF_WIDTH_M,
)
from grasp_daemon.types import GraspPose, PoseUncertainty, TablePlane

_MIN_CAUGHT_POINTS = 3
_SWEEP_M = 0.25  # how far behind the fingertips the check follows the hand's way in (pre-grasp 0.10 m + the palm)


class RobustnessSettings(BaseModel):
    """The robust ranking every detector's poses go through (``ranking`` in the daemon config)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = Field(default=True, description="rank by robust quality (false: the detector's score alone)")
    samples: int = Field(default=12, ge=1, le=256, description="pose perturbations per grasp")
    weight: float = Field(default=1.0, ge=0, le=10, description="published score = score × quality ** weight")
    clearance_m: float = Field(
        default=0.003, ge=0, le=0.05,
        description="the hand's boxes grow by this in the check: the seen surface can lie below the true one "
                    "(rims, edges, parts the camera does not see), m")
    widen_openings: bool = Field(
        default=True, description="open each grasp wider by the pose uncertainty on each side (at most max_opening)")


@dataclass(frozen=True)
class GripFeatures:
    """Per perturbation (each (K,)): whether the hand gets in and closes on the object."""

    free: np.ndarray  # bool
    caught: np.ndarray  # bool


def perturbations(uncertainty: PoseUncertainty, samples: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3, 3) rotations and (K, 3) translations of the camera's error: each of the full
    magnitude in a uniformly random direction (as ``--calibration-error`` draws a cell's).  The
    first sample is the nominal pose."""
    rng = np.random.default_rng(seed)
    axes = _unit_rows(rng.normal(size=(samples, 3)))
    directions = _unit_rows(rng.normal(size=(samples, 3)))
    rotations = Rotation.from_rotvec(math.radians(uncertainty.rotation_deg) * axes).as_matrix()
    translations = uncertainty.translation_m * directions
    rotations[0], translations[0] = np.eye(3), 0.0
    return rotations, translations


def grip_features(pose: GraspPose, width: float, segment_points: np.ndarray, scene_points: np.ndarray,
                  table: TablePlane | None, camera_position: np.ndarray, rotations: np.ndarray,
                  translations: np.ndarray, clearance: float = 0.0) -> GripFeatures:
    """The grasp's features under each perturbation (the hand moved, the points where they are)."""
    position = np.asarray(pose.position)
    approach, closing = np.asarray(pose.approach), np.asarray(pose.closing_axis)
    side = cross(approach, closing)
    # The hand as the robot puts it under each error: rotated about the camera, then shifted.
    positions = (position - camera_position) @ rotations.transpose(0, 2, 1) + camera_position + translations
    axes = np.stack([closing, side, approach])  # rows: the hand's x, y, z in the base frame
    hand_axes = axes @ rotations.transpose(0, 2, 1)  # (K, 3, 3): each perturbation's axes as rows

    # Only points in the nominal hand's swept column (grown by the largest perturbation) can meet any
    # of the perturbed hands: the rest are dropped before the (K, N) work.
    shift = float(np.max(np.linalg.norm(positions - position, axis=1)))
    turn = float(np.max(np.linalg.norm(hand_axes - axes, axis=2)))  # ≈ the largest rotation, rad
    margin = shift + turn * (HAND_REACH_M + _SWEEP_M) + clearance + 0.001
    column = _in_column(scene_points, position, axes, PALM_HALF_LENGTH_M + margin, PALM_HALF_WIDTH_M + margin,
                        margin, _SWEEP_M)
    scene = _in_hand(scene_points[column], positions, hand_axes)  # (K, M, 3): along, across, ahead
    free = ~_hand_meets(scene, width, clearance)
    if table is not None:
        free &= _fingertips_above(table, positions, hand_axes, width, clearance)

    between_fingers = _in_column(segment_points, position, axes, width / 2 + margin, FINGER_PAD_WIDTH_M / 2 + margin,
                                 margin, FINGER_LENGTH_M + margin)
    local = _in_hand(segment_points[between_fingers], positions, hand_axes)  # (K, N, 3)
    between = (np.abs(local[..., 1]) <= FINGER_PAD_WIDTH_M / 2) & (local[..., 2] <= 0) \
        & (local[..., 2] >= -FINGER_LENGTH_M) & (np.abs(local[..., 0]) < width / 2)
    return GripFeatures(free=free, caught=between.sum(axis=1) >= _MIN_CAUGHT_POINTS)


def robust_quality(features: GripFeatures) -> float:
    """The share of perturbations under which the grasp gets in and closes on the object, in [0, 1]."""
    return float(np.mean(features.free & features.caught))


def widened(width: float, slack_m: float, max_opening: float) -> float:
    """The opening that still clears the object when it is up to ``slack_m`` off on either side: never
    past ``max_opening`` by the widening, and never narrower than asked (a grasp too wide for the
    gripper stays too wide, for the grasp filter to drop)."""
    return max(width, min(width + 2 * slack_m, max_opening))


def _unit_rows(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.linalg.norm(vectors, axis=1, keepdims=True)


def _in_column(points: np.ndarray, position: np.ndarray, axes: np.ndarray, half_along: float, half_across: float,
               ahead: float, behind: float) -> np.ndarray:
    """(N,) bool: the points in the box about the nominal hand, ``ahead`` past its fingertips to ``behind`` back."""
    local = (points - position) @ axes.T
    return (np.abs(local[:, 0]) <= half_along) & (np.abs(local[:, 1]) <= half_across) & (local[:, 2] <= ahead) \
        & (local[:, 2] >= -behind)


def _in_hand(points: np.ndarray, positions: np.ndarray, hand_axes: np.ndarray) -> np.ndarray:
    """(K, N, 3): points in each perturbed hand's frame (along the closing axis, across it, ahead
    along the approach; the fingertips at ahead 0, the palm behind at negative ahead)."""
    return np.einsum("knj,kij->kni", points[None, :, :] - positions[:, None, :], hand_axes)


def _hand_meets(local: np.ndarray, width: float, clearance: float) -> np.ndarray:
    """(K,) whether each hand (its boxes grown by ``clearance``), swept in along its approach, meets one of the points."""
    along, across, behind = np.abs(local[..., 0]), np.abs(local[..., 1]), -local[..., 2]
    swept = behind >= -clearance
    palm = swept & (behind >= FINGER_LENGTH_M - clearance) & (along <= PALM_HALF_LENGTH_M + clearance) \
        & (across <= PALM_HALF_WIDTH_M + clearance)
    fingers = swept & (across <= FINGER_PAD_WIDTH_M / 2 + clearance) & (along >= width / 2 - clearance) \
        & (along <= width / 2 + FINGER_THICKNESS_M + clearance)
    return (palm | fingers).any(axis=1)


def _fingertips_above(table: TablePlane, positions: np.ndarray, hand_axes: np.ndarray, width: float,
                      clearance: float) -> np.ndarray:
    """(K,) whether every fingertip corner stays ``clearance`` above the table plane."""
    corners = np.array([[sx * (width / 2 + ox), sy * FINGER_PAD_WIDTH_M / 2, 0.0]
                        for sx in (-1, 1) for ox in (0.0, FINGER_THICKNESS_M) for sy in (-1, 1)])
    world = positions[:, None, :] + np.einsum("ci,kij->kcj", corners, hand_axes)
    return (world @ table.normal + table.offset > clearance).all(axis=1)
