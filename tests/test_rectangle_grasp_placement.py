"""Detector rectangle, placing the grasp: the bite as deep as the hand fits, and a second try
against the visible points for an object its hidden walls leave without a grasp."""

from __future__ import annotations

import numpy as np
from synthetic import TABLE_HEIGHT, Box, box_of, segment_scene

from grasp_daemon.types import DetectionInput, GripperLimits
from grasp_daemon_plugins.rectangle.detector import RectangleDetector, RectangleParams

GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)


def _poses_of(boxes, target, **params):
    frame, foreground, segmentation = segment_scene(boxes)
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    poses = RectangleDetector(RectangleParams(**params)).detect(inputs)
    segment_of = {segment.segment_id: box_of(segment, boxes) for segment in segmentation.segments}
    return [pose for pose in poses if segment_of[pose.segment_id] is target]


def test_the_fingertips_bite_as_deep_as_the_hand_fits_up_to_the_deepest_bite():
    """A 4.5 cm wide box 10 cm tall: fingertips 2 cm below its top by default (half the finger
    depth), 3.5 cm with deepest_bite_m 0.035; a box 2.5 cm tall keeps them 1 cm off the table
    either way (1.5 cm below its top)."""
    tall = Box(center_xy=(0.55, 0.0), size=(0.045, 0.07, 0.10), color=(200, 40, 40))
    for bite, expected in ((None, 0.02), (0.035, 0.035)):
        poses = _poses_of([tall], tall, deepest_bite_m=bite)
        assert poses
        assert all(abs(tall.top - pose.position[2] - expected) < 0.004 for pose in poses), \
            [round(tall.top - pose.position[2], 4) for pose in poses]
    low = Box(center_xy=(0.55, 0.0), size=(0.045, 0.07, 0.025), color=(40, 40, 200))
    poses = _poses_of([low], low, deepest_bite_m=0.035)
    assert poses and all(abs(pose.position[2] - (TABLE_HEIGHT + 0.01)) < 0.004 for pose in poses)


def test_an_object_whose_every_grasp_meets_its_walls_is_tried_against_the_visible_points():
    """A 4.5 cm box whose segment also holds four stray points on the table 6 cm out at its
    corners (as a segmentation bleeding onto the table leaves): its hidden walls then stand
    12 cm apart, wider than the gripper, so no grasp fits; with fallback_visible_only the
    detector tries again without the walls and grasps the box itself."""
    from dataclasses import replace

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
    assert RectangleDetector(RectangleParams()).detect(inputs) == []
    poses = RectangleDetector(RectangleParams(fallback_visible_only=True)).detect(inputs)
    assert poses and all(pose.extras.get("visible_only") for pose in poses)
    assert all(box.contains(np.asarray(pose.position)[None], 0.005)[0] for pose in poses)
    assert all(pose.extras["opening_from_points"] < 0.075 for pose in poses)  # the box's own points, not the walls
