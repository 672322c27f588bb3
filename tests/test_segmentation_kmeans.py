"""Segmentation stage kmeans (paper 002): windows around edges split by 2-means find boxes apart."""

from __future__ import annotations

import pytest
from synthetic import SMALL_BOX, TALL_BOX, box_of, segment_scene

from grasp_daemon_plugins.segmentation_kmeans import KmeansParams, KmeansSegmenter

OBJECTS = [SMALL_BOX, TALL_BOX]


@pytest.mark.parametrize("size", [(320, 240), (640, 480)], ids=["320x240", "640x480"])
def test_finds_each_box_apart_as_one_segment(size):
    width, height = size
    frame, foreground, by_tabletop = segment_scene(OBJECTS, width=width, height=height)

    # The table's outline holds most edges of this frame; the paper's 10 % of them is more
    # than the smaller box's outline has, so ask for 5 %.
    segmentation = KmeansSegmenter(KmeansParams(edge_fraction=0.05)).segment(frame, foreground)

    assert len(segmentation.segments) == len(OBJECTS)
    assert {box_of(segment, OBJECTS) for segment in segmentation.segments} == set(OBJECTS)
    for segment in segmentation.segments:
        assert box_of(segment, OBJECTS).contains(segment.points, tolerance=0.005).all()
        # Most of what tabletop finds of the box, not a sliver of it.
        (same_box,) = [s for s in by_tabletop.segments if box_of(s, OBJECTS) == box_of(segment, OBJECTS)]
        assert (segment.mask & same_box.mask).sum() > 0.8 * same_box.mask.sum()


def test_windows_without_enough_edges_find_nothing():
    frame, foreground, _ = segment_scene(OBJECTS)

    # Every window would need all the edge pixels of the image: none qualifies.
    segmentation = KmeansSegmenter(KmeansParams(edge_fraction=1.0)).segment(frame, foreground)

    assert segmentation.table is not None and segmentation.segments == ()
