"""The robust ranking every detector's poses go through once past the safety gate and the grasp filter
(``ranking`` in the daemon config): each pose's opening widened for the cell's pose uncertainty, its robust quality
(:mod:`.robustness`) in ``extras["robust_quality"]``, and its score multiplied by that quality."""

from __future__ import annotations

import numpy as np

from grasp_daemon.grasping.robustness import RobustnessSettings, grip_features, perturbations, robust_quality, widened
from grasp_daemon.types import DetectionInput, GraspPose


def rank_robustly(poses: list[GraspPose], inputs: DetectionInput, settings: RobustnessSettings) -> list[GraspPose]:
    """``poses`` with widened openings and robust scores, in the detector's order (the daemon sorts).

    A pose without a segment (``segment_id`` -1, or one the segmentation does not have) keeps
    its score: nothing is known of what it grasps."""
    if not settings.enabled or not poses:
        return poses
    gripper = inputs.gripper
    uncertainty = gripper.pose_uncertainty
    exact = uncertainty.translation_m == 0 and uncertainty.rotation_deg == 0
    # A cell that knows its calibration has one hand to check: where the grasp was seen.
    rotations, translations = perturbations(uncertainty, 1 if exact else settings.samples)
    camera = inputs.frame.camera_to_base[:3, 3]
    segmentation = inputs.segmentation
    segments = {segment.segment_id: segment for segment in segmentation.segments}
    ranked = []
    for pose in poses:
        segment = segments.get(pose.segment_id)
        if segment is None or len(segment.points) == 0:
            ranked.append(pose)
            continue
        distance = float(np.linalg.norm(np.asarray(pose.position) - camera))
        width = widened(pose.width, gripper.clearance_for(distance), gripper.max_opening) if settings.widen_openings \
            else pose.width
        features = grip_features(pose, width, segment.points, segmentation.scene.points, segmentation.table,
                                 camera, rotations, translations, settings.clearance_m)
        quality = robust_quality(features)
        ranked.append(pose.model_copy(update={
            "width": width,
            "score": pose.score * quality ** settings.weight,
            "extras": {**pose.extras, "robust_quality": round(quality, 4), "detector_score": pose.score},
        }))
    return ranked
