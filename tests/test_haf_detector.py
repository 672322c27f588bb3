"""Detector haf with the shipped model on synthetic boxes: poses on the objects, never too wide."""

from __future__ import annotations

import math

import numpy as np
import pytest
from synthetic import SMALL_BOX, TABLE_HEIGHT, TALL_BOX, WIDE_BOX, Box, box_of, segment_scene

from grasp_daemon.config import load_config, resolve
from grasp_daemon.pipeline import Pipeline
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.types import DetectionInput, GripperLimits
from grasp_daemon_plugins.haf.detector import HafDetector, HafParams

GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)


@pytest.fixture(scope="module")
def scene():
    frame, foreground, segmentation = segment_scene([SMALL_BOX, TALL_BOX, WIDE_BOX])
    return DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)


def test_grasps_land_on_the_graspable_boxes_across_their_short_side(scene):
    poses = HafDetector(HafParams()).detect(scene)
    assert [pose.score for pose in poses] == sorted((pose.score for pose in poses), reverse=True)
    by_box = {}
    for pose in poses:
        box = box_of(scene.segmentation.segments[pose.segment_id], [SMALL_BOX, TALL_BOX, WIDE_BOX])
        assert pose.detector == "haf" and pose.frame_id == scene.frame.header.frame_id
        assert pose.width <= GRIPPER.max_opening
        np.testing.assert_allclose(pose.approach, [0, 0, -1], atol=1e-9)
        assert pose.position[2] >= TABLE_HEIGHT + 0.01 - 1e-9
        by_box.setdefault(box, []).append(pose)
    for box in (SMALL_BOX, TALL_BOX):
        best = by_box[box][0]
        assert box.contains(np.array([best.position]), tolerance=0.01)[0]
        # The 8 cm opening only fits across the short side.
        assert abs(np.dot(best.closing_axis[:2], box.short_axis[:2])) > math.cos(math.radians(20))
    # The wide box is 12 cm across its short side: the opening never reaches around it.
    for pose in by_box.get(WIDE_BOX, []):
        assert pose.width <= GRIPPER.max_opening


# An upright 18 cm box like the judge's standing shapes, taller than almost every training object of the old model.
STANDING_BOX = Box(center_xy=(0.58, 0.02), size=(0.045, 0.06, 0.18), yaw_deg=15.0, color=(200, 160, 40))


def test_a_tall_standing_box_is_grasped_at_its_middle_below_its_top():
    """Heights relative to the local top: the model knows an 18 cm box's top from a low box's (with
    absolute heights every candidate on it scored negative and the best sat on its edge)."""
    frame, foreground, segmentation = segment_scene([STANDING_BOX])
    poses = HafDetector(HafParams()).detect(DetectionInput(frame=frame, foreground=foreground,
                                                           segmentation=segmentation, gripper=GRIPPER))
    best = poses[0]
    assert best.score > 0  # a positive region, not the least bad negative
    assert np.linalg.norm(best.position[:2] - np.asarray(STANDING_BOX.center_xy)) < 0.012
    assert STANDING_BOX.top - GRIPPER.finger_depth <= best.position[2] < STANDING_BOX.top
    assert abs(np.dot(best.closing_axis[:2], STANDING_BOX.short_axis[:2])) > math.cos(math.radians(20))


def test_tilted_approaches_each_add_a_grid_and_stay_within_their_tilt(scene):
    poses = HafDetector(HafParams(tilted_approaches=4, tilt_deg=20.0, poses_per_segment=10)).detect(scene)
    tilts = {round(math.degrees(math.acos(-pose.approach[2]))) for pose in poses}
    assert tilts <= {0, 20}
    assert {pose.extras["approach_index"] for pose in poses} - {0}  # some tilted poses compete and win a place


def test_the_haf_config_builds_a_pipeline():
    config = load_config("config/haf.yaml")
    pipeline = Pipeline.build(resolve(config, registered_stages(make_plugin_manager()), "config/haf.yaml"))
    assert isinstance(pipeline.detector, HafDetector)
    pipeline.close()
