"""Detector ``pca``: the honest baseline, one top-down grasp per segment.

The fingers close along the minor principal axis of the segment's points
(those above the fingertips) projected on the base xy plane, so a box is
grasped across its short side.  Nothing here checks collisions with other
objects; round or square footprints have no preferred axis and score lower.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from grasp_daemon.geometry import DOWN
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import Detector, StageParams, StageSpec
from grasp_daemon.types import DetectionInput, GraspPose, Segment, TablePlane

MIN_SEGMENT_POINTS = 3  # PCA of fewer points has no defined axes
TOP_PERCENTILE = 98  # the top of a segment, robust to a few stray points above it


class PcaParams(StageParams):
    margin: float = Field(default=0.01, ge=0, description="added to the object's width for the opening, m")
    table_clearance: float = Field(
        default=0.01, ge=0, description="min height of the fingertips above the table (or the segment's bottom), m"
    )


class PcaDetector(Detector):
    name = "pca"

    def __init__(self, params: PcaParams):
        self.params = params

    def detect(self, inputs: DetectionInput) -> list[GraspPose]:
        poses = [pose for segment in inputs.segments if (pose := self._grasp(segment, inputs)) is not None]
        return sorted(poses, key=lambda pose: pose.score, reverse=True)

    def _grasp(self, segment: Segment, inputs: DetectionInput) -> GraspPose | None:
        points = segment.points
        if len(points) < MIN_SEGMENT_POINTS:
            return None
        top = float(np.percentile(points[:, 2], TOP_PERCENTILE))
        bottom = self._table_height_under(segment, inputs.segmentation.table)
        # The grasp point is between the fingertips, and the palm sits finger_depth above it.
        # Half a finger below the top gives the fingers contact area on the sides while the
        # palm stays half a finger clear of the top; short objects are grasped as low as
        # the table allows, and never above their top.
        z = min(max(top - 0.5 * inputs.gripper.finger_depth, bottom + self.params.table_clearance), top)

        # Only what is above the fingertips must fit between the fingers, so the axes and
        # the width come from that slab.  It is also mostly the top face, which the camera
        # sees evenly; the sides, seen at a slant, would skew the axes towards them.
        gripped_xy = points[points[:, 2] >= z, :2]
        if len(gripped_xy) < MIN_SEGMENT_POINTS:
            return None
        mean_xy = gripped_xy.mean(axis=0)
        # eigh sorts eigenvalues ascending: column 0 is the minor axis, column 1 the major.
        variances, axes = np.linalg.eigh(np.cov(gripped_xy - mean_xy, rowvar=False))
        minor_axis = axes[:, 0] if axes[0, 0] >= 0 else -axes[:, 0]  # fixed sign: same frame, same pose
        projected = (gripped_xy - mean_xy) @ axes
        low, high = projected.min(axis=0), projected.max(axis=0)
        # Full extent rather than a percentile: over-estimating the width only opens the
        # gripper a little more, under-estimating it lands a finger on the object.
        extent_minor, extent_major = high - low
        width = float(extent_minor + self.params.margin)
        max_opening = inputs.gripper.max_opening
        if width > max_opening:
            return None
        # Centre of the extent, not the mean of the points: the fingers must clear both
        # sides equally, and the mean leans towards the sides the camera sees.
        center_xy = mean_xy + axes @ ((low + high) / 2)

        # Score in [0, 1]: the opening left to spare (room for position error), halved
        # for a footprint with no preferred axis (elongation 0: round or square).
        elongation = 1.0 - float(np.sqrt(max(variances[0], 0.0) / max(variances[1], 1e-12)))
        score = (1.0 - width / max_opening) * (0.5 + 0.5 * elongation)
        return GraspPose.from_axes(
            np.array([center_xy[0], center_xy[1], z]),
            DOWN,
            np.array([minor_axis[0], minor_axis[1], 0.0]),
            width=width,
            score=score,
            detector=self.name,
            frame_id=inputs.frame.header.frame_id,
            stamp_ns=inputs.frame.header.stamp_ns,
            segment_id=segment.segment_id,
            extras={
                "extent_minor": float(extent_minor),
                "extent_major": float(extent_major),
                "elongation": elongation,
                "top_z": top,
                "gripped_points": len(gripped_xy),
            },
        )

    @staticmethod
    def _table_height_under(segment: Segment, table: TablePlane | None) -> float:
        """Height of the table under the segment's centroid; its lowest point without a table."""
        if table is None or abs(table.normal[2]) < 1e-6:
            return float(segment.points[:, 2].min())
        return table.z_at(segment.centroid)


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="detector",
            name="pca",
            params=PcaParams,
            factory=PcaDetector,
            summary="baseline: one top-down grasp per segment, closing across its minor principal axis",
        )
    ]
