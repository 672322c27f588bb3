"""HAF search: the neighbourhood score and the pose geometry of a candidate."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import Box, segment_scene

from grasp_daemon.types import GripperLimits
from grasp_daemon_plugins.haf.search import MAX_SCORE, SearchParams, SegmentSearch, integrated_scores

GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)
BOX = Box(center_xy=(0.58, 0.02), size=(0.04, 0.09, 0.05), yaw_deg=0.0)  # short side along base x


def test_the_centre_of_a_positive_region_beats_an_isolated_positive():
    positive = np.zeros((30, 30), dtype=bool)
    positive[5:12, 5:18] = True  # a good region, 7 x 13 cells
    positive[22, 22] = True  # one positive alone
    scores = integrated_scores(positive)

    assert scores[8, 11] == MAX_SCORE == 123  # the mask fits inside the region
    assert scores[22, 22] == 55 - (MAX_SCORE - 55)  # its neighbours all vote against it
    assert scores[8, 11] > scores[5, 5] > scores[22, 22]  # a corner of the region is in between


def test_search_scores_rank_the_middle_of_the_object_first():
    _, _, segmentation = segment_scene([BOX])
    (segment,) = segmentation.segments
    search = SegmentSearch(segment, segmentation.scene.points, segmentation.table, [np.array([0.0, 0.0, -1.0])], SearchParams())
    candidates = search.candidates(GRIPPER)
    assert len(candidates) > 100  # every object cell, 12 rolls
    # The classifier says yes to every centre of roll 0 (closing along base x, across the 4 cm side).
    decision = np.where(candidates.roll == 0, 1.0, -1.0)
    scores = search.scores(candidates, decision)
    best = int(np.argmax(scores))
    geometry = search.geometry(candidates, best)
    assert candidates.roll[best] == 0
    assert abs(geometry.position[0] - BOX.center[0]) < 0.006  # centred across the closing line
    assert abs(geometry.position[1] - BOX.center[1]) < BOX.size[1] / 2 - 0.015
    edge = np.flatnonzero((candidates.roll == 0) & (candidates.column == candidates.column[best] + 1)
                          & (candidates.row == candidates.row[best]))
    assert scores[edge[0]] < scores[best]  # off-centre along the closing axis scores less
    # A negative candidate ranks below every positive one, whatever its neighbours.
    lowest_positive = scores[decision > 0].min()
    decision[best] = -1.0
    rescored = search.scores(candidates, decision)
    assert rescored[best] < lowest_positive and rescored[best] < -MAX_SCORE  # below the lowest a positive can score


def test_grasp_geometry_from_the_local_height_profile():
    _, _, segmentation = segment_scene([BOX])
    (segment,) = segmentation.segments
    search = SegmentSearch(segment, segmentation.scene.points, segmentation.table, [np.array([0.0, 0.0, -1.0])], SearchParams())
    candidates = search.candidates(GRIPPER)
    across_short = candidates.roll == 0  # roll 0 closes along base x: across the 4 cm side
    offsets = [np.linalg.norm(search.geometry(candidates, int(i)).position[:2] - BOX.center[:2]) for i in np.flatnonzero(across_short)]
    geometry = search.geometry(candidates, int(np.flatnonzero(across_short)[np.argmin(offsets)]))
    assert np.linalg.norm(geometry.position[:2] - BOX.center[:2]) < 0.008

    np.testing.assert_allclose(geometry.closing_axis, [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(geometry.approach, [0, 0, -1], atol=1e-9)
    assert BOX.size[0] + 0.01 <= geometry.width + 1e-9 <= BOX.size[0] + 0.01 + 0.011  # 1 cm cells
    assert geometry.position[2] == pytest.approx(BOX.top - GRIPPER.finger_depth / 2, abs=0.005)
    # Closing along the 9 cm side needs more than the 8 cm opening: no candidates there.
    assert not np.any(candidates.roll == 6)
    assert candidates.width.max() <= GRIPPER.max_opening
    assert candidates.grasp_height.min() >= 0.01 - 1e-6  # fingertips clear of the table
