"""Detector agile: Darboux frames, the antipodal test and collision-free hands, on synthetic geometry."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from synthetic import SMALL_BOX, TABLE_HEIGHT, TALL_BOX, Box, segment_scene

from grasp_daemon.types import DetectionInput, GripperLimits
from grasp_daemon_plugins.agile import AgileDetector, AgileParams
from grasp_daemon_plugins.agile.antipodal import antipodal_counts, is_antipodal
from grasp_daemon_plugins.agile.darboux import local_frames

PARAMS = AgileParams()
GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_darboux_axis_of_a_cylinder_lies_along_it_and_the_normal_faces_the_camera():
    axis = unit([1.0, 0.5, 0.3])
    u = unit(np.cross(axis, [0.0, 0.0, 1.0]))
    v = np.cross(axis, u)
    angles, heights = np.meshgrid(np.linspace(0, 2 * np.pi, 90, endpoint=False), np.linspace(-0.06, 0.06, 40))
    radial = np.cos(angles.ravel())[:, None] * u + np.sin(angles.ravel())[:, None] * v
    centre = np.array([0.5, 0.0, 0.8])
    points = centre + 0.03 * radial + heights.ravel()[:, None] * axis
    camera = np.array([0.0, 0.0, 1.5])
    samples = points[::97]
    frames = local_frames(samples, cKDTree(points), radial, 0.02, camera)

    assert frames.valid.all()
    assert np.all(np.abs(frames.axes @ axis) > np.cos(np.radians(5)))
    # The normal is radial (perpendicular to the axis), turned towards the camera.
    sample_radial = (samples - centre) - np.outer((samples - centre) @ axis, axis)
    sample_radial /= np.linalg.norm(sample_radial, axis=1, keepdims=True)
    facing = np.sign((camera - samples) @ sample_radial.T).diagonal()
    assert np.all(np.einsum("ij,ij->i", frames.normals, sample_radial) * facing > np.cos(np.radians(5)))


def box_surface(size, spacing=0.003):
    """Points and outward normals on every face of a box centred at the origin."""
    points, normals = [], []
    half = np.asarray(size) / 2
    for dim in range(3):
        others = [d for d in range(3) if d != dim]
        a, b = np.meshgrid(*(np.arange(-half[d], half[d] + 1e-9, spacing) for d in others))
        for sign in (-1, 1):
            face = np.zeros((a.size, 3))
            face[:, others[0]], face[:, others[1]] = a.ravel(), b.ravel()
            face[:, dim] = sign * half[dim]
            normal = np.zeros(3)
            normal[dim] = sign
            points.append(face)
            normals.append(np.tile(normal, (a.size, 1)))
    return np.concatenate(points), np.concatenate(normals)


def closing_region(points, normals, centre, approach, closing):
    """The box's points between fully open fingers of the default hand, in the hand frame."""
    rotation = np.column_stack([closing, np.cross(approach, closing), approach])
    local, local_normals = (points - centre) @ rotation, normals @ rotation
    inside = (
        (np.abs(local[:, 0]) <= GRIPPER.max_opening / 2)
        & (np.abs(local[:, 1]) <= PARAMS.hand_height / 2)
        & (local[:, 2] <= 0)
        & (local[:, 2] >= -PARAMS.hand_depth)
    )
    return local[inside], local_normals[inside]


def test_a_hand_across_a_box_is_antipodal_and_one_over_its_edge_is_not():
    size = (0.04, 0.06, 0.06)
    points, normals = box_surface(size)

    across = closing_region(points, normals, np.array([0.0, 0.0, 0.01]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    counts = antipodal_counts(*across, PARAMS.friction_deg, PARAMS.extremal)
    assert is_antipodal(counts, PARAMS.min_antipodal_points)

    # Fingertips past the edge between the top and the +x face, the hand at 45° to both.
    edge = np.array([size[0] / 2, 0.0, size[2] / 2])
    approach, closing = unit([-1.0, 0.0, -1.0]), unit([1.0, 0.0, -1.0])
    over_edge = closing_region(points, normals, edge + 0.015 * approach, approach, closing)
    assert len(over_edge[0]) > 20  # the fingers do hold points: it fails on their normals
    counts = antipodal_counts(*over_edge, PARAMS.friction_deg, PARAMS.extremal)
    assert not is_antipodal(counts, PARAMS.min_antipodal_points)


@pytest.fixture(scope="module")
def two_boxes():
    boxes = [SMALL_BOX, TALL_BOX]
    frame, foreground, segmentation = segment_scene(boxes)
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    return boxes, segmentation, AgileDetector(PARAMS).detect(inputs)


def hand_boxes(position, approach, closing, width, tolerance):
    """Centres, axes and half-sizes of both fingers and the palm of a hand (shrunk by ``tolerance``)."""
    closing, approach = np.asarray(closing), np.asarray(approach)
    rotation = np.column_stack([closing, np.cross(approach, closing), approach])
    half_opening = width / 2
    finger_x = half_opening + PARAMS.finger_width / 2
    local = [
        ([-finger_x, 0, -PARAMS.hand_depth / 2], [PARAMS.finger_width / 2, PARAMS.hand_height / 2, PARAMS.hand_depth / 2]),
        ([finger_x, 0, -PARAMS.hand_depth / 2], [PARAMS.finger_width / 2, PARAMS.hand_height / 2, PARAMS.hand_depth / 2]),
        ([0, 0, -PARAMS.hand_depth - 0.03], [PARAMS.palm_length / 2, PARAMS.palm_height / 2, 0.03]),
    ]
    return [(np.asarray(position) + rotation @ np.asarray(c), rotation, np.asarray(h) - tolerance) for c, h in local]


def test_grasps_are_found_on_both_boxes_and_scored_best_first(two_boxes):
    _, segmentation, poses = two_boxes
    assert {pose.segment_id for pose in poses} == {s.segment_id for s in segmentation.segments}
    assert [pose.score for pose in poses] == sorted((pose.score for pose in poses), reverse=True)
    for pose in poses:
        assert pose.detector == "agile"
        assert 0 < pose.score <= 1
        assert 0 < pose.width <= GRIPPER.max_opening


def test_no_returned_hand_intersects_the_cloud_the_boxes_or_the_table(two_boxes):
    boxes, segmentation, poses = two_boxes
    cloud = np.concatenate([segmentation.scene.points, *[s.points for s in segmentation.segments]])
    assert poses
    for pose in poses:
        for centre, rotation, half in hand_boxes(pose.position, pose.approach, pose.closing_axis, pose.width, 0.002):
            local = (cloud - centre) @ rotation
            assert not np.any(np.all(np.abs(local) <= half, axis=1)), f"hand part at {centre} holds scene points"
            # The true boxes and the table, where the camera saw nothing: sample the part's volume.
            grid = np.stack(np.meshgrid(*(np.linspace(-h, h, 5) for h in half)), axis=-1).reshape(-1, 3)
            volume = centre + grid @ rotation.T
            assert volume[:, 2].min() > TABLE_HEIGHT
            for box in boxes:
                assert not box.contains(volume).any()


def test_every_hand_the_search_finds_has_fingers_and_palm_clear_of_the_cloud():
    """The hand search itself (before the swept-volume check of the returned hands) keeps only
    placements whose fingers and palm hold no scene point."""
    frame, foreground, segmentation = segment_scene([SMALL_BOX, TALL_BOX])
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    hands = AgileDetector(PARAMS).hands(inputs)
    cloud = np.concatenate([segmentation.scene.points, *[s.points for s in segmentation.segments]])
    assert len(hands) > 20
    for hand in hands:
        for centre, rotation, half in hand_boxes(hand.position, hand.approach, hand.closing, hand.width, 0.002):
            local = (cloud - centre) @ rotation
            assert not np.any(np.all(np.abs(local) <= half, axis=1)), f"a hand part at {centre} holds scene points"


def test_a_tall_standing_box_gets_side_grasps_closing_horizontally_across_it():
    tall = Box(center_xy=(0.55, 0.0), size=(0.05, 0.05, 0.16), yaw_deg=0.0)
    frame, foreground, segmentation = segment_scene([tall])
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    poses = AgileDetector(PARAMS).detect(inputs)
    side = [pose for pose in poses if abs(pose.approach[2]) < np.cos(np.radians(60))]
    assert side, [pose.approach for pose in poses]
    for pose in side:
        assert abs(pose.closing_axis[2]) < np.sin(np.radians(30))
        assert tall.contains(np.asarray(pose.position)[None], tolerance=0.01)[0]
        assert pose.position[2] > TABLE_HEIGHT + 0.02


def test_no_hand_closes_on_two_neighbouring_objects_at_once():
    # Two thin boxes 2.5 cm apart: the pair (6.5 cm across) fits the 8 cm opening, but a hand
    # round both lifts either; every hand must hold points of its own object only.
    left = Box(center_xy=(0.55, -0.0225), size=(0.06, 0.02, 0.05), yaw_deg=0.0)
    right = Box(center_xy=(0.55, 0.0225), size=(0.06, 0.02, 0.05), yaw_deg=0.0, color=(40, 180, 60))
    frame, foreground, segmentation = segment_scene([left, right])
    assert len(segmentation.segments) == 2
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    poses = AgileDetector(PARAMS).detect(inputs)
    owners = {s.segment_id: box for s in segmentation.segments
              for box in (left, right) if box.contains(s.points, tolerance=0.003).mean() > 0.5}
    assert len(owners) == 2 and {pose.segment_id for pose in poses} == set(owners)
    for pose in poses:
        other = right if owners[pose.segment_id] is left else left
        closing, approach = np.asarray(pose.closing_axis), np.asarray(pose.approach)
        rotation = np.column_stack([closing, np.cross(approach, closing), approach])
        half = np.array([pose.width / 2, PARAMS.hand_height / 2, PARAMS.hand_depth / 2])
        grid = np.stack(np.meshgrid(*(np.linspace(-h, h, 7) for h in half)), axis=-1).reshape(-1, 3)
        between_fingers = np.asarray(pose.position) + (grid - [0, 0, half[2]]) @ rotation.T
        assert not other.contains(between_fingers).any(), f"a hand on one box closes on the other too: {pose}"


def way_in(pose, distance, steps=(7, 5, 9)):
    """Points filling the palm's sweep from ``distance`` back along the approach to the pose."""
    closing, approach = np.asarray(pose.closing_axis), np.asarray(pose.approach)
    rotation = np.column_stack([closing, np.cross(approach, closing), approach])
    back = PARAMS.hand_depth + 0.066 + distance
    grid = np.stack(np.meshgrid(np.linspace(-PARAMS.palm_length / 2, PARAMS.palm_length / 2, steps[0]),
                                np.linspace(-PARAMS.palm_height / 2, PARAMS.palm_height / 2, steps[1]),
                                np.linspace(-back, -PARAMS.hand_depth - 0.005, steps[2])), axis=-1).reshape(-1, 3)
    return np.asarray(pose.position) + grid @ rotation.T


def test_the_hand_comes_in_from_the_pre_grasp_point_without_going_through_a_neighbour():
    # Two tall boxes 18 cm apart: a tilted hand on the low one comes in from above the tall one,
    # which lies beyond the hand search's reach from the samples but where the palm starts.
    tall = Box(center_xy=(0.6, 0.0), size=(0.05, 0.05, 0.16), yaw_deg=0.0)
    low = Box(center_xy=(0.42, 0.0), size=(0.04, 0.14, 0.10), yaw_deg=0.0, color=(40, 180, 60))
    frame, foreground, segmentation = segment_scene([tall, low])
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    distance = 0.10

    def through_a_box(poses):
        return [pose for pose in poses if any(box.contains(way_in(pose, distance)).any() for box in (tall, low))]

    unchecked = AgileDetector(PARAMS.model_copy(update={"approach_distance": 0.0})).detect(inputs)
    assert through_a_box(unchecked), "the scene must have a hand whose way in is blocked"
    checked = AgileDetector(PARAMS.model_copy(update={"approach_distance": distance})).detect(inputs)
    assert len(checked) >= 5
    assert not through_a_box(checked)


def test_a_hand_from_the_top_of_a_long_box_closes_across_it_at_its_middle():
    # A flat lid's normals are all alike, so its Darboux axis is noise; top frames take the
    # footprint's axes instead: straight-down hands close across the short side, centred.
    bar = Box(center_xy=(0.55, 0.02), size=(0.14, 0.04, 0.04), yaw_deg=30.0)
    frame, foreground, segmentation = segment_scene([bar])
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    poses = AgileDetector(PARAMS.model_copy(update={"top_normal_deg": 25.0})).detect(inputs)
    down = [pose for pose in poses if pose.approach[2] < -np.cos(np.radians(5))]
    assert down, [pose.approach for pose in poses]
    long_axis = bar.rotation[:, 0]
    for pose in down:
        assert abs(np.asarray(pose.closing_axis) @ long_axis) < np.sin(np.radians(10))
        assert abs((np.asarray(pose.position) - bar.center) @ long_axis) < 0.01


def test_the_score_prefers_top_grasps_marks_down_oblique_ones_and_prefers_deep_bites():
    # Standing boxes and cylinders slipped out of hands tilted half-way and of shallow bites.
    from grasp_daemon_plugins.agile.score import hand_scores

    tilts = np.radians([0.0, 90.0, 45.0, 30.0])
    approaches = np.column_stack([np.sin(tilts), np.zeros(4), -np.cos(tilts)])
    same = dict(antipodal=np.ones(4), handle_sizes=np.full(4, 5), handle_full=5, params=PARAMS)
    top, side, oblique, thirty = hand_scores(approaches=approaches, bites=np.full(4, PARAMS.max_bite), **same)
    assert top == pytest.approx(1.0)
    assert side == pytest.approx(PARAMS.side_tilt_factor)
    blend = PARAMS.side_tilt_factor + (1 - PARAMS.side_tilt_factor) * np.cos(np.radians(45))
    assert oblique == pytest.approx(blend * (1 - PARAMS.oblique_penalty))
    assert top > oblique and top > side
    blend = PARAMS.side_tilt_factor + (1 - PARAMS.side_tilt_factor) * np.cos(np.radians(30))
    assert thirty == pytest.approx(blend * (1 - PARAMS.oblique_penalty * np.sin(np.radians(60)) ** 2))
    deep, shallow = hand_scores(approaches=approaches[[0, 0]], bites=np.array([PARAMS.max_bite, PARAMS.init_bite]),
                                **{**same, "antipodal": np.ones(2), "handle_sizes": np.full(2, 5)})
    assert shallow == pytest.approx(PARAMS.shallow_bite_factor + (1 - PARAMS.shallow_bite_factor) * PARAMS.init_bite / PARAMS.max_bite)
    assert deep > shallow
