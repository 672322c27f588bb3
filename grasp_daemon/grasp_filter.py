"""The grasp filter that always runs after the detector, whichever detector it is.

It enforces what the robot can do regardless of what a detector proposes:
the grasp centre inside the reachable workspace, an opening the gripper has,
and an approach close enough to vertical (paper 003 §4.1, ``agile_grasp_filter``,
keeps only grasps nearly perpendicular to the table because those are the
ones the robot performs easily).  Defaults fit the simulated tabletop: table
top at z ≈ 0.625 m, objects at x 0.35–0.75 m, y ±0.25 m in the base frame.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from grasp_daemon.geometry import angle_from_vertical
from grasp_daemon.types import GraspPose

DropReason = Literal["outside_workspace", "too_wide", "approach_angle"]
DROP_REASONS: tuple[DropReason, ...] = ("outside_workspace", "too_wide", "approach_angle")


class GraspFilterConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    workspace_min: list[float] = Field(
        default=[0.2, -0.5, 0.55], min_length=3, max_length=3, description="reachable box, lower corner, base frame, m"
    )
    workspace_max: list[float] = Field(
        default=[1.0, 0.5, 1.2], min_length=3, max_length=3, description="reachable box, upper corner, base frame, m"
    )
    max_approach_angle_deg: float = Field(
        default=30.0, ge=0, le=180, description="max angle between a grasp's approach and straight down"
    )

    @model_validator(mode="after")
    def _check_workspace(self) -> "GraspFilterConfig":
        corners = self.workspace_min + self.workspace_max
        if not all(math.isfinite(v) for v in corners):
            raise ValueError("workspace corners must be finite numbers")
        if not all(low < high for low, high in zip(self.workspace_min, self.workspace_max)):
            raise ValueError(
                f"workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max} on every axis"
            )
        return self


def drop_reason(pose: GraspPose, config: GraspFilterConfig, max_opening: float) -> DropReason | None:
    """Why ``pose`` is dropped (the first failing check, in ``DROP_REASONS`` order), or None to keep it.

    ``max_opening`` is the gripper's (``gripper.max_opening`` in the daemon config): one
    number for the detectors and the filter, so neither can disagree with the hand.
    """
    position = np.asarray(pose.position)
    if np.any(position < config.workspace_min) or np.any(position > config.workspace_max):
        return "outside_workspace"
    if pose.width > max_opening:
        return "too_wide"
    if math.degrees(angle_from_vertical(np.asarray(pose.approach))) > config.max_approach_angle_deg:
        return "approach_angle"
    return None


def filter_grasps(
    poses: list[GraspPose], config: GraspFilterConfig, max_opening: float
) -> tuple[list[GraspPose], dict[str, int]]:
    """The poses that pass, in their original order, and how many each check dropped.

    Every reason appears in the counts, zero included; a pose failing several
    checks counts once, under the first.
    """
    kept = []
    dropped = dict.fromkeys(DROP_REASONS, 0)
    for pose in poses:
        reason = drop_reason(pose, config, max_opening)
        if reason is None:
            kept.append(pose)
        else:
            dropped[reason] += 1
    return kept, dropped
