"""Detector rectangle, from rectangles to grasps: which rectangle is tried first, the objects'
hidden sides."""

from __future__ import annotations

import math

import numpy as np
from synthetic import Box, box_of, segment_scene

from grasp_daemon.types import DetectionInput, GripperLimits, TablePlane
from grasp_daemon_plugins.rectangle.detector import RectangleDetector, RectangleParams, depth_below_widest, narrow_first
from grasp_daemon.grasping.hand import hidden_walls

GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)
TABLE = TablePlane(normal=np.array([0.0, 0.0, 1.0]), offset=-0.625,
                   hull=np.array([[0.3, -0.4], [1.1, -0.4], [1.1, 0.4], [0.3, 0.4]]))


def test_narrow_first_puts_the_rectangles_across_the_narrowest_footprint_first_in_their_order():
    """A 4 x 7 cm footprint: rectangles closing along y (4 cm) go first, in the order given;
    with a 2 cm tolerance so does the one 15 degrees off y (5.7 cm), not x (7 cm) or the diagonal."""
    grid = np.stack(np.meshgrid(np.linspace(0.465, 0.535, 15), np.linspace(-0.02, 0.02, 9)), axis=-1).reshape(-1, 2)
    along = [math.radians(a) for a in (0.0, 90.0, 45.0, 75.0, 90.0)]
    directions = np.array([[math.cos(a), math.sin(a)] for a in along])
    assert narrow_first(directions, grid, 0.005) == [1, 4, 0, 2, 3]
    assert narrow_first(directions, grid, 0.02) == [1, 3, 4, 0, 2]
    assert narrow_first(directions, grid, 1.0) == [0, 1, 2, 3, 4]  # everything within: the model's order


def test_the_best_grasp_of_a_box_that_fits_both_ways_closes_across_its_short_side():
    """A 4.5 x 6.5 cm box fits the 8 cm gripper both ways; its best pose closes across the
    4.5 cm side (within the 15 degree orientation step), where the object needs under 6 cm."""
    box = Box(center_xy=(0.55, 0.02), size=(0.065, 0.045, 0.04), yaw_deg=0.0, color=(60, 90, 200))
    frame, foreground, segmentation = segment_scene([box])
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    poses = RectangleDetector(RectangleParams()).detect(inputs)
    assert poses, "no pose for the box"
    best = poses[0]
    assert box_of(segmentation.segments[0], [box]) is box
    across = abs(float(np.dot(np.asarray(best.closing_axis)[:2], box.short_axis[:2])))
    assert across >= math.cos(math.radians(16)), f"closes {math.degrees(math.acos(min(across, 1))):.0f} deg off the short axis"
    assert best.extras["opening_from_points"] < 0.06


def test_hidden_walls_close_an_objects_footprint_from_the_table_to_its_top():
    """Seen are a 4 x 6 cm box's top (5 cm above the table) and its front; the walls stand on
    the whole outline, also its unseen back, from the table up to the top."""
    top = np.stack(np.meshgrid(np.linspace(0.48, 0.52, 9), np.linspace(-0.03, 0.03, 13), [0.675]), axis=-1).reshape(-1, 3)
    front = np.stack(np.meshgrid([0.48], np.linspace(-0.03, 0.03, 13), np.linspace(0.63, 0.675, 10)), axis=-1).reshape(-1, 3)
    walls = hidden_walls(np.concatenate([top, front]), TABLE, 0.005)
    assert walls[:, 2].min() == 0.625 and walls[:, 2].max() <= 0.675 + 1e-9 and walls[:, 2].max() > 0.67
    assert np.all((walls[:, 0] >= 0.48 - 1e-6) & (walls[:, 0] <= 0.52 + 1e-6))
    assert np.all(np.abs(walls[:, 1]) <= 0.03 + 1e-6)
    back_low = (np.abs(walls[:, 0] - 0.52) < 1e-6) & (walls[:, 2] < 0.64)
    assert back_low.sum() >= 10  # the back, low down, where the camera saw nothing
    # Every 5 mm along the outline (20 cm round): at least 40 columns of 11 levels.
    assert len(walls) >= 40 * 11
    assert len(hidden_walls(top[:2], TABLE, 0.005)) == 0  # two points have no outline


def test_the_fingertips_go_below_where_an_object_is_widest_between_them():
    """A lying cylinder (3 cm radius, axis along y): seen from its top, it is widest 3 cm down
    (within 2 mm of that from 2.3 cm down), so the fingertips go 2.5-3.5 cm down, deeper than
    the default 2 cm bite; an upright box is as wide at its top as lower down
    (one 5 mm level suffices); points outside the fingers' band do not count."""
    angles = np.linspace(0.0, 2 * np.pi, 73)
    ys = np.linspace(-0.05, 0.05, 11)
    ring = np.column_stack([0.03 * np.cos(angles), np.zeros_like(angles), 0.655 + 0.03 * np.sin(angles)])
    cylinder = np.concatenate([ring + [0.5, y, 0.0] for y in ys])
    surface, closing = np.array([0.5, 0.0, 0.685]), np.array([1.0, 0.0, 0.0])
    depth = depth_below_widest(cylinder, surface, closing, 0.03)
    assert 0.025 <= depth <= 0.035
    box = np.stack(np.meshgrid(np.linspace(0.48, 0.52, 9), np.linspace(-0.02, 0.02, 9), np.linspace(0.63, 0.675, 10)),
                   axis=-1).reshape(-1, 3)
    assert depth_below_widest(box, np.array([0.5, 0.0, 0.675]), closing, 0.03) == 0.005
    # A wide flange 4 cm down, but beside the band: the box's top level is still the widest.
    flange = np.column_stack([np.linspace(0.42, 0.58, 17), np.full(17, 0.03), np.full(17, 0.635)])
    assert depth_below_widest(np.concatenate([box, flange]), np.array([0.5, 0.0, 0.675]), closing, 0.03) == 0.005


def _poses_of(boxes, target, **params):
    frame, foreground, segmentation = segment_scene(boxes)
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    poses = RectangleDetector(RectangleParams(**params)).detect(inputs)
    segment_of = {segment.segment_id: box_of(segment, boxes) for segment in segmentation.segments}
    return [pose for pose in poses if segment_of[pose.segment_id] is target]


def test_the_gripper_opens_fully_where_the_scene_leaves_room_and_less_beside_a_neighbour():
    """A 4.5 cm wide box alone is grasped fully open (8 cm); with a neighbour 3 cm beside it
    along the closing axis, fully open fingers would land on the neighbour: they open halfway
    between the fitted width and 8 cm, still clear of it; without open_wide, the fitted width."""
    box = Box(center_xy=(0.55, 0.0), size=(0.045, 0.10, 0.04), yaw_deg=0.0, color=(200, 40, 40))
    alone = _poses_of([box], box)
    assert alone and all(pose.width == GRIPPER.max_opening for pose in alone)
    neighbour = Box(center_xy=(0.55 + 0.0225 + 0.03 + 0.02, 0.0), size=(0.04, 0.10, 0.05), color=(40, 180, 60))
    beside = _poses_of([box, neighbour], box)
    fitted = _poses_of([box, neighbour], box, open_wide=False)
    assert beside and fitted
    assert all(abs(pose.closing_axis[0]) > 0.95 for pose in beside)  # across the 4.5 cm side
    assert all(0.06 < pose.width < GRIPPER.max_opening for pose in beside)
    assert fitted[0].width < beside[0].width
