"""The robust ranking every detector's poses go through: widths grown by the cell's pose uncertainty,
and grasps that only work where they were seen ranked down (grasp_daemon/grasping)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp_daemon.config import ConfigError, load_config
from grasp_daemon.grasping.ranking import rank_robustly
from grasp_daemon.grasping.robustness import RobustnessSettings
from grasp_daemon.types import DetectionInput, GraspPose, GripperLimits, PoseUncertainty
from synthetic import Box, segment_scene

BOX = Box(center_xy=(0.50, -0.10), size=(0.04, 0.07, 0.06))
# 37 mm past the box's +x face: room for a finger opened wide, but not for a finger that is also off
# by a centimetre or two.
NEIGHBOUR = Box(center_xy=(0.50 + 0.02 + 0.037 + 0.02, -0.10), size=(0.04, 0.07, 0.06), color=(40, 180, 60))
LONE = Box(center_xy=(0.62, 0.12), size=(0.04, 0.07, 0.06), color=(40, 60, 200))
QUICK_CALIBRATION = PoseUncertainty(translation_m=0.005, rotation_deg=1.0)


@pytest.fixture(scope="module")
def scene():
    frame, foreground, segmentation = segment_scene([BOX, NEIGHBOUR, LONE])
    return frame, foreground, segmentation


def segment_of(segmentation, box: Box) -> int:
    return min(segmentation.segments, key=lambda s: np.linalg.norm(s.centroid[:2] - box.center_xy)).segment_id


def top_down_across(box: Box, segment_id: int, width: float) -> GraspPose:
    """Straight down over the box's middle, closing across its 4 cm side, fingertips 2 cm down."""
    return GraspPose.from_axes(np.array([*box.center_xy, box.top - 0.02]), np.array([0.0, 0.0, -1.0]),
                               np.array([1.0, 0.0, 0.0]), width=width, score=0.9, detector="test", frame_id=1,
                               stamp_ns=0, segment_id=segment_id)


def ranked(scene, poses, uncertainty: PoseUncertainty):
    frame, foreground, segmentation = scene
    inputs = DetectionInput(frame, foreground, segmentation, GripperLimits(pose_uncertainty=uncertainty))
    return rank_robustly(poses, inputs, RobustnessSettings(samples=24)), inputs


def test_a_grasp_beside_a_neighbour_loses_its_rank_when_the_calibration_is_uncertain(scene):
    segmentation = scene[2]
    crowded = top_down_across(BOX, segment_of(segmentation, BOX), width=0.05)
    lone = top_down_across(LONE, segment_of(segmentation, LONE), width=0.05).model_copy(update={"score": 0.8})

    exact, _ = ranked(scene, [crowded, lone], PoseUncertainty())
    assert [p.extras["robust_quality"] for p in exact] == [1.0, 1.0]
    assert [p.score for p in exact] == [0.9, 0.8]  # a known calibration keeps the detector's order
    assert [p.width for p in exact] == [0.05, 0.05]

    doubtful, inputs = ranked(scene, [crowded, lone], QUICK_CALIBRATION)
    crowded_ranked, lone_ranked = doubtful
    assert lone_ranked.extras["robust_quality"] == 1.0
    # Opened to 8 cm, the finger clears the neighbour by 3 mm where the grasp was seen: some of the
    # perturbed hands (up to 18 mm off) come down on it; the lone box's grasp clears them all.
    assert 0.5 < crowded_ranked.extras["robust_quality"] < 0.9
    assert crowded_ranked.score < lone_ranked.score
    assert crowded_ranked.extras["detector_score"] == 0.9


def test_openings_grow_by_the_uncertainty_at_the_grasps_distance_from_the_camera(scene):
    segmentation = scene[2]
    lone = top_down_across(LONE, segment_of(segmentation, LONE), width=0.045)
    (grown,), inputs = ranked(scene, [lone], PoseUncertainty(translation_m=0.002, rotation_deg=0.5))
    camera = inputs.frame.camera_to_base[:3, 3]
    distance = float(np.linalg.norm(np.asarray(lone.position) - camera))
    assert distance == pytest.approx(0.72, abs=0.05)
    slack = 0.002 + math.radians(0.5) * distance  # ~8 mm each side
    assert grown.width == pytest.approx(0.045 + 2 * slack, abs=1e-9)
    (capped,), _ = ranked(scene, [lone.model_copy(update={"width": 0.075})], QUICK_CALIBRATION)
    assert capped.width == 0.08  # never past the gripper's opening
    (too_wide,), _ = ranked(scene, [lone.model_copy(update={"width": 0.09})], QUICK_CALIBRATION)
    assert too_wide.width == 0.09  # nor narrower than asked: the grasp filter drops it


def test_ranking_off_publishes_the_detectors_poses_unchanged(scene):
    frame, foreground, segmentation = scene
    pose = top_down_across(BOX, segment_of(segmentation, BOX), width=0.05)
    inputs = DetectionInput(frame, foreground, segmentation, GripperLimits(pose_uncertainty=QUICK_CALIBRATION))
    assert rank_robustly([pose], inputs, RobustnessSettings(enabled=False)) == [pose]


def test_a_negative_uncertainty_is_a_config_error_naming_the_field(tmp_path):
    text = open("config/agile.yaml").read().replace("    translation_m: 0.0", "    translation_m: -0.003", 1)
    path = tmp_path / "agile.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_config(path)
    assert "gripper.pose_uncertainty.translation_m" in str(error.value)
