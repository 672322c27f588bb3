"""Detector rectangle, placing the grasp: a second try against the visible points for an object
its hidden walls leave without a grasp."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from synthetic import TABLE_HEIGHT, Box, segment_scene

from grasp_daemon.types import DetectionInput, GripperLimits
from grasp_daemon_plugins.rectangle.detector import RectangleDetector, RectangleParams

GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)


def test_an_object_whose_every_grasp_meets_its_walls_is_tried_against_the_visible_points():
    """A 4.5 cm box whose segment also holds four stray points on the table 6 cm out at its
    corners (as a segmentation bleeding onto the table leaves): its hidden walls then stand
    12 cm apart, wider than the gripper, so no grasp fits; with fallback_visible_only (the
    default) the detector tries again without the walls and grasps the box itself."""
    box = Box(center_xy=(0.55, 0.0), size=(0.045, 0.07, 0.05), color=(200, 40, 40))
    frame, foreground, segmentation = segment_scene([box])
    (segment,) = segmentation.segments
    stray = np.array([[0.55 + dx, dy, TABLE_HEIGHT + 0.001] for dx in (-0.06, 0.06) for dy in (-0.06, 0.06)])
    bled = replace(segment, points=np.concatenate([segment.points, stray]),
                   normals=np.concatenate([segment.normals, np.tile([0.0, 0.0, 1.0], (4, 1))]),
                   colors=np.concatenate([segment.colors, np.zeros((4, 3), np.uint8)]),
                   pixels=np.concatenate([segment.pixels, segment.pixels[:4]]))
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=replace(segmentation, segments=(bled,)),
                            gripper=GRIPPER)
    assert RectangleDetector(RectangleParams(fallback_visible_only=False)).detect(inputs) == []
    poses = RectangleDetector(RectangleParams()).detect(inputs)  # on by default
    assert poses and all(pose.extras.get("visible_only") for pose in poses)
    assert all(box.contains(np.asarray(pose.position)[None], 0.005)[0] for pose in poses)
    assert all(pose.extras["opening_from_points"] < 0.075 for pose in poses)  # the box's own points, not the walls
