"""The grasp filter at its edges: every face of the workspace box, the approach cone's rim and the
gripper's opening, each just inside (kept) and just outside (dropped).  A pose exactly on a limit
is kept: the limits are inclusive."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from grasp_daemon.grasp_filter import GraspFilterConfig, drop_reason, filter_grasps
from grasp_daemon.types import GraspPose

CONFIG = GraspFilterConfig()  # workspace [0.2, -0.5, 0.55] .. [1.0, 0.5, 1.2], cone 30°
MAX_OPENING = 0.08
INSIDE = (0.5, 0.0, 0.66)
STEP = 0.001  # m: one millimetre past a face
NOTHING_DROPPED = {"outside_workspace": 0, "too_wide": 0, "approach_angle": 0}


def pose(position=INSIDE, approach=(0.0, 0.0, -1.0), width=0.05) -> GraspPose:
    approach = np.asarray(approach, dtype=float)
    closing = np.cross(approach, [0.0, 1.0, 0.0]) if abs(approach[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    return GraspPose.from_axes(
        np.asarray(position, dtype=float), approach, closing,
        width=width, score=1.0, detector="test", frame_id=1, stamp_ns=2, segment_id=0,
    )


def at(axis: int, value: float) -> tuple[float, float, float]:
    position = list(INSIDE)
    position[axis] = value
    return tuple(position)


def tilted(angle_deg: float, azimuth_deg: float) -> tuple[float, float, float]:
    """Straight down turned ``angle_deg`` away from vertical, towards azimuth ``azimuth_deg`` in the x-y plane."""
    tilt, azimuth = math.radians(angle_deg), math.radians(azimuth_deg)
    return (math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), -math.cos(tilt))


FACES = [
    pytest.param(axis, side, id=f"{'xyz'[axis]}_{side}")
    for axis in range(3)
    for side in ("min", "max")
]


@pytest.mark.parametrize("axis, side", FACES)
def test_every_face_of_the_workspace_keeps_its_surface_and_drops_a_millimetre_beyond(axis, side):
    face = (CONFIG.workspace_min if side == "min" else CONFIG.workspace_max)[axis]
    outward = -STEP if side == "min" else STEP
    on_face, inside, beyond = pose(at(axis, face)), pose(at(axis, face - outward)), pose(at(axis, face + outward))

    kept, dropped = filter_grasps([on_face, inside, beyond], CONFIG, MAX_OPENING)

    assert kept == [on_face, inside]
    assert dropped == {**NOTHING_DROPPED, "outside_workspace": 1}


def test_a_corner_of_the_box_is_inside_and_each_step_out_of_it_is_not():
    low, high = CONFIG.workspace_min, CONFIG.workspace_max
    corners = [pose((x, y, z)) for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])]
    just_out = [pose((high[0], high[1] + STEP, high[2])), pose((low[0], low[1], low[2] - STEP))]

    kept, dropped = filter_grasps(corners + just_out, CONFIG, MAX_OPENING)

    assert kept == corners
    assert dropped["outside_workspace"] == 2


@pytest.mark.parametrize("azimuth_deg", [0, 90, 180, 270, 45])
def test_the_approach_cone_keeps_its_rim_and_drops_a_tenth_of_a_degree_past_it(azimuth_deg):
    inside = pose(approach=tilted(29.9, azimuth_deg))
    outside = pose(approach=tilted(30.1, azimuth_deg))

    kept, dropped = filter_grasps([inside, outside], CONFIG, MAX_OPENING)

    assert kept == [inside]
    assert dropped == {**NOTHING_DROPPED, "approach_angle": 1}


def test_the_cone_is_measured_from_straight_down_not_straight_up():
    assert drop_reason(pose(approach=tilted(10, 0)), CONFIG, MAX_OPENING) is None
    assert drop_reason(pose(approach=tilted(170, 0)), CONFIG, MAX_OPENING) == "approach_angle"  # from below
    assert drop_reason(pose(approach=(1.0, 0.0, 0.0)), CONFIG, MAX_OPENING) == "approach_angle"  # sideways


def test_the_cone_angle_comes_from_the_config():
    wide = GraspFilterConfig(max_approach_angle_deg=60)

    assert drop_reason(pose(approach=tilted(59.9, 30)), wide, MAX_OPENING) is None
    assert drop_reason(pose(approach=tilted(60.1, 30)), wide, MAX_OPENING) == "approach_angle"
    # Angles that are exact in floating point: a pose right on the rim is kept.
    straight_down_only = GraspFilterConfig(max_approach_angle_deg=0)
    assert drop_reason(pose(approach=(0.0, 0.0, -1.0)), straight_down_only, MAX_OPENING) is None
    assert drop_reason(pose(approach=tilted(0.1, 0)), straight_down_only, MAX_OPENING) == "approach_angle"
    assert drop_reason(pose(approach=(0.0, 1.0, 0.0)), GraspFilterConfig(max_approach_angle_deg=90), MAX_OPENING) is None


@pytest.mark.parametrize(
    "width, reason",
    [(MAX_OPENING - 1e-6, None), (MAX_OPENING, None), (MAX_OPENING + 1e-6, "too_wide"), (0.0, None)],
)
def test_width_at_the_opening_is_kept_and_a_micrometre_wider_is_dropped(width, reason):
    assert drop_reason(pose(width=width), CONFIG, MAX_OPENING) == reason


def test_the_opening_is_the_one_passed_in():
    assert drop_reason(pose(width=0.05), CONFIG, max_opening=0.05) is None
    assert drop_reason(pose(width=0.05), CONFIG, max_opening=0.049) == "too_wide"


def test_checks_run_in_order_workspace_then_width_then_angle():
    too_wide_and_tilted = pose(width=0.2, approach=tilted(80, 0))

    assert drop_reason(too_wide_and_tilted, CONFIG, MAX_OPENING) == "too_wide"
    assert filter_grasps([too_wide_and_tilted] * 3, CONFIG, MAX_OPENING) == ([], {**NOTHING_DROPPED, "too_wide": 3})


def test_counts_add_up_per_reason_and_kept_poses_keep_their_order():
    poses = [
        pose(at(1, 0.6)),  # outside on y
        pose(at(2, 1.3)),  # above z max
        pose(width=0.1),
        pose(at(0, 0.3)),
        pose(approach=tilted(45, 90)),
        pose(at(0, 0.4)),
    ]

    kept, dropped = filter_grasps(poses, CONFIG, MAX_OPENING)

    assert kept == [poses[3], poses[5]]
    assert dropped == {"outside_workspace": 2, "too_wide": 1, "approach_angle": 1}
    assert filter_grasps([], CONFIG, MAX_OPENING) == ([], NOTHING_DROPPED)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"workspace_min": [0.2, float("nan"), 0.55]}, "workspace corners must be finite numbers"),
        ({"workspace_max": [1.0, 0.5, float("inf")]}, "workspace corners must be finite numbers"),
        ({"workspace_min": [0.2, 0.5, 0.55]}, "must be below workspace_max"),  # equal on y: an empty box
        ({"workspace_max": [1.0, 0.5, 0.5]}, "must be below workspace_max"),  # below the minimum on z
    ],
)
def test_a_workspace_that_is_not_a_box_is_refused_with_why(fields, message):
    with pytest.raises(ValidationError, match=message):
        GraspFilterConfig(**fields)


def test_a_thin_workspace_is_a_valid_box():
    thin = GraspFilterConfig(workspace_min=[0.5, -0.1, 0.6], workspace_max=[0.5001, 0.1, 0.7])

    assert drop_reason(pose((0.5, 0.0, 0.65)), thin, MAX_OPENING) is None
