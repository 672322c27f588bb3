"""Detector ``blind``: the floor every detector must beat.

One top-down grasp per segment at the centre of its top (the middle of its
points' horizontal extent), the gripper fully open, closing along a random
horizontal direction.  It looks at nothing but where the segment is, so what it
lifts is what any grasp at an object's centre lifts.  The direction is drawn
from ``seed``, the frame id and the segment id: the same frame gives the same poses.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from grasp_daemon.geometry import DOWN
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import Detector, StageParams, StageSpec
from grasp_daemon.types import DetectionInput, GraspPose, Segment

TOP_PERCENTILE = 98  # as pca: the top of a segment, robust to a few stray points above it


class BlindParams(StageParams):
    seed: int = Field(default=0, ge=0, description="the random closing directions' seed")
    table_clearance: float = Field(default=0.01, ge=0, description="min height of the fingertips above the segment's bottom, m")


class BlindDetector(Detector):
    name = "blind"

    def __init__(self, params: BlindParams):
        self.params = params

    def detect(self, inputs: DetectionInput) -> list[GraspPose]:
        return [pose for segment in inputs.segments if (pose := self._grasp(segment, inputs)) is not None]

    def _grasp(self, segment: Segment, inputs: DetectionInput) -> GraspPose | None:
        points = segment.points
        if len(points) == 0:
            return None
        top = float(np.percentile(points[:, 2], TOP_PERCENTILE))
        bottom = float(points[:, 2].min())
        # Half a finger below the top (the same height rule as pca), never below the table clearance.
        z = min(max(top - 0.5 * inputs.gripper.finger_depth, bottom + self.params.table_clearance), top)
        centre_xy = (points[:, :2].min(axis=0) + points[:, :2].max(axis=0)) / 2
        rng = np.random.default_rng([self.params.seed, inputs.frame.header.frame_id, segment.segment_id])
        angle = rng.uniform(0.0, np.pi)
        return GraspPose.from_axes(
            np.array([centre_xy[0], centre_xy[1], z]),
            DOWN,
            np.array([np.cos(angle), np.sin(angle), 0.0]),
            width=inputs.gripper.max_opening,
            score=float(rng.uniform()),
            detector=self.name,
            frame_id=inputs.frame.header.frame_id,
            stamp_ns=inputs.frame.header.stamp_ns,
            segment_id=segment.segment_id,
            extras={"closing_angle": float(angle)},
        )


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="detector",
            name="blind",
            params=BlindParams,
            factory=BlindDetector,
            summary="reference floor: top-down at each segment's centre, fully open, random closing direction",
        )
    ]
