"""Detector pca: one top-down grasp per box, closing across its short side."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import SMALL_BOX, TABLE_HEIGHT, TALL_BOX, WIDE_BOX, Box, box_of, segment_scene

from grasp_daemon.types import DetectionInput, GripperLimits
from grasp_daemon_plugins.detector_pca import PcaDetector, PcaParams

GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)


def detect(boxes, params: PcaParams | None = None, gripper: GripperLimits = GRIPPER):
    frame, foreground, segmentation = segment_scene(boxes)
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=gripper)
    return frame, segmentation, PcaDetector(params or PcaParams()).detect(inputs)


@pytest.fixture(scope="module")
def two_boxes():
    return detect([SMALL_BOX, TALL_BOX])


def test_one_grasp_per_box_best_first(two_boxes):
    frame, segmentation, poses = two_boxes

    assert sorted(pose.segment_id for pose in poses) == [s.segment_id for s in segmentation.segments] == [0, 1]
    assert [pose.score for pose in poses] == sorted((pose.score for pose in poses), reverse=True)
    for pose in poses:
        assert pose.detector == "pca"
        assert (pose.frame_id, pose.stamp_ns) == (frame.header.frame_id, frame.header.stamp_ns)
        assert 0 < pose.score <= 1


def test_grasps_come_from_above_and_close_across_the_short_side(two_boxes):
    _, segmentation, poses = two_boxes
    for pose in poses:
        box = box_of(segmentation.segments[pose.segment_id], [SMALL_BOX, TALL_BOX])
        np.testing.assert_allclose(pose.approach, [0, 0, -1], atol=1e-9)
        assert abs(np.dot(pose.closing_axis[:2], box.short_axis[:2])) > np.cos(np.radians(5))
        # The opening covers the short side plus the margin, not much more.
        assert box.short_side + 0.01 <= pose.width + 0.002
        assert pose.width <= box.short_side + 0.01 + 0.008


def test_grasp_centre_is_inside_the_box_between_table_and_top(two_boxes):
    _, segmentation, poses = two_boxes
    for pose in poses:
        box = box_of(segmentation.segments[pose.segment_id], [SMALL_BOX, TALL_BOX])
        position = np.array(pose.position)
        assert box.contains(position[None])[0]
        assert position[2] == pytest.approx(box.top - GRIPPER.finger_depth / 2, abs=0.005)
        assert position[2] > TABLE_HEIGHT + 0.01 - 1e-6


def test_a_short_box_is_grasped_low_but_clear_of_the_table():
    flat = Box(center_xy=(0.55, 0.0), size=(0.03, 0.09, 0.025))
    _, _, (pose,) = detect([flat])

    assert pose.position[2] == pytest.approx(TABLE_HEIGHT + 0.01, abs=0.003)


def test_a_box_wider_than_the_gripper_gets_no_grasp():
    _, segmentation, poses = detect([SMALL_BOX, WIDE_BOX])

    assert len(segmentation.segments) == 2
    assert len(poses) == 1
    grasped = box_of(segmentation.segments[poses[0].segment_id], [SMALL_BOX, WIDE_BOX])
    assert grasped is SMALL_BOX


def test_a_wider_gripper_takes_the_wide_box():
    wide_gripper = GripperLimits(max_opening=0.2, finger_depth=0.04)
    _, _, poses = detect([WIDE_BOX], gripper=wide_gripper)

    (pose,) = poses
    assert pose.width == pytest.approx(WIDE_BOX.short_side + 0.01, abs=0.008)


def test_the_margin_is_added_to_the_width(two_boxes):
    _, _, poses = two_boxes
    _, _, wider = detect([SMALL_BOX, TALL_BOX], PcaParams(margin=0.02))

    by_segment = {pose.segment_id: pose.width for pose in poses}
    for pose in wider:
        assert pose.width == pytest.approx(by_segment[pose.segment_id] + 0.01, abs=1e-9)
