"""The grasp filter: workspace, opening and approach-angle checks on every detector's poses."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from grasp_daemon.grasp_filter import GraspFilterConfig, filter_grasps
from grasp_daemon.types import GraspPose

CONFIG = GraspFilterConfig()
MAX_OPENING = 0.08


def pose(position=(0.5, 0.0, 0.66), approach=(0.0, 0.0, -1.0), width=0.05, segment_id=0) -> GraspPose:
    approach = np.asarray(approach, dtype=float)
    # Any closing axis perpendicular to the approach will do.
    closing = np.cross(approach, [0.0, 1.0, 0.0]) if abs(approach[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    return GraspPose.from_axes(
        np.asarray(position, dtype=float),
        approach,
        closing,
        width=width,
        score=1.0,
        detector="test",
        frame_id=1,
        stamp_ns=2,
        segment_id=segment_id,
    )


def tilted(angle_deg: float) -> tuple[float, float, float]:
    angle = np.radians(angle_deg)
    return (float(np.sin(angle)), 0.0, float(-np.cos(angle)))


def test_good_poses_are_all_kept_in_order():
    poses = [pose(segment_id=i, position=(0.4 + 0.05 * i, 0.1, 0.7)) for i in range(4)]

    kept, dropped = filter_grasps(poses, CONFIG, MAX_OPENING)

    assert kept == poses
    assert dropped == {"outside_workspace": 0, "too_wide": 0, "approach_angle": 0}


def test_each_check_drops_its_poses_and_counts_them():
    poses = [
        pose(segment_id=0),
        pose(segment_id=1, position=(0.1, 0.0, 0.7)),  # behind the workspace
        pose(segment_id=2, position=(0.5, 0.0, 0.5)),  # below the table top
        pose(segment_id=3, width=0.09),
        pose(segment_id=4, approach=tilted(45)),
        pose(segment_id=5, approach=tilted(20)),
        pose(segment_id=6, approach=(0.0, 0.0, 1.0)),  # from below the table
    ]

    kept, dropped = filter_grasps(poses, CONFIG, MAX_OPENING)

    assert [p.segment_id for p in kept] == [0, 5]
    assert dropped == {"outside_workspace": 2, "too_wide": 1, "approach_angle": 2}


def test_a_pose_failing_several_checks_counts_once_under_the_first():
    kept, dropped = filter_grasps([pose(position=(2.0, 0.0, 0.7), width=0.2, approach=tilted(80))], CONFIG, MAX_OPENING)

    assert kept == []
    assert dropped == {"outside_workspace": 1, "too_wide": 0, "approach_angle": 0}


def test_limits_come_from_the_config():
    loose = GraspFilterConfig(
        workspace_min=[-1, -1, 0], workspace_max=[3, 1, 2], max_approach_angle_deg=90
    )
    poses = [pose(position=(2.0, 0.0, 0.7), width=0.2, approach=tilted(80))]

    assert filter_grasps(poses, loose, max_opening=0.3) == (poses, {"outside_workspace": 0, "too_wide": 0, "approach_angle": 0})


def test_the_defaults_cover_the_simulated_tabletop():
    corners = [(x, y, 0.63) for x in (0.35, 0.75) for y in (-0.25, 0.25)]

    kept, _ = filter_grasps([pose(position=corner) for corner in corners], CONFIG, MAX_OPENING)

    assert len(kept) == 4


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"workspace_min": [0, 0, 1], "workspace_max": [1, 1, 1]},
         r"workspace_min \[0\.0, 0\.0, 1\.0\] must be below workspace_max \[1\.0, 1\.0, 1\.0\] on every axis"),
        ({"workspace_min": [0, 0]}, r"workspace_min\n  List should have at least 3 items"),
        # the opening is the gripper's (gripper.max_opening), not the filter's
        ({"max_opening": 0.08}, r"max_opening\n  Extra inputs are not permitted"),
        ({"max_approach_angle_deg": 181}, r"max_approach_angle_deg\n  Input should be less than or equal to 180"),
        ({"max_width": 0.1}, r"max_width\n  Extra inputs are not permitted"),
    ],
)
def test_bad_configs_are_rejected_with_the_field_and_the_problem(fields, message):
    with pytest.raises(ValidationError, match=message):
        GraspFilterConfig(**fields)
