"""Height grids: a synthetic box's heights, its unseen shadow, and a tilted approach's view of a box."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.ndimage
from synthetic import CAMERA_POSITION, TABLE_HEIGHT, Box, segment_scene

from grasp_daemon.types import TablePlane
from grasp_daemon_plugins.haf.grid import ApproachFrame, base_grid, fill_unknown, grid_cloud, roll_grid
from grasp_daemon_plugins.haf.search import SearchParams, SegmentSearch

DOWN = np.array([0.0, 0.0, -1.0])
BOX = Box(center_xy=(0.62, 0.10), size=(0.07, 0.05, 0.09))  # the camera is at x = 0.3, looking towards +x


@pytest.fixture(scope="module")
def vertical_grid():
    _, _, segmentation = segment_scene([BOX], width=640, height=480)
    (segment,) = segmentation.segments
    search = SegmentSearch(segment, grid_cloud(segmentation, SearchParams.cell), segmentation.table, [DOWN], SearchParams())
    grid = search.grids[0][0]  # roll 0: rows along base y, columns along base x
    size = grid.heights.shape[0]
    rows, columns = np.mgrid[0:size, 0:size]
    across = grid.cell_centres(rows.ravel(), columns.ravel())
    xy = search.frames[0].to_base(np.column_stack([across, np.zeros(len(across))]))[:, :2]
    return search, grid, xy.reshape(size, size, 2)


def _inside(xy: np.ndarray, margin: float) -> np.ndarray:
    local = np.abs(xy - BOX.center[:2])
    return np.all(local < np.array(BOX.size[:2]) / 2 - margin, axis=-1)


def test_box_cells_have_the_box_height_and_free_table_cells_zero(vertical_grid):
    _, grid, xy = vertical_grid
    on_box = _inside(xy, margin=0.01)
    assert on_box.sum() >= 8
    np.testing.assert_allclose(grid.heights[on_box], BOX.size[2], atol=0.004)
    assert grid.occupied[on_box].all()

    in_front = (xy[..., 0] < BOX.center[0] - BOX.size[0] / 2 - 0.02) & (np.abs(xy[..., 1] - BOX.center[1]) < 0.15)
    assert np.isfinite(grid.heights[in_front]).all()  # the camera sees the table there: known, not unknown
    np.testing.assert_allclose(grid.heights[in_front], 0.0, atol=0.004)
    assert not grid.occupied[in_front].any()


def test_cells_in_the_boxs_shadow_are_unknown_and_filled_as_the_table_they_continue(vertical_grid):
    search, grid, xy = vertical_grid
    # Camera at x = 0.3, 0.7 m above the table: the 9 cm box hides about 5 cm of table behind it.
    behind = (
        (xy[..., 0] > BOX.center[0] + BOX.size[0] / 2 + 0.005)
        & (xy[..., 0] < BOX.center[0] + BOX.size[0] / 2 + 0.03)
        & (np.abs(xy[..., 1] - BOX.center[1]) < BOX.size[1] / 2 - 0.01)
    )
    assert behind.sum() >= 4
    assert np.isnan(grid.heights[behind]).all()
    filled = search.filled[0][0]
    np.testing.assert_allclose(filled[behind], 0.0, atol=0.004)  # the lower surface continued, not the box
    assert not np.isnan(filled).any()


def test_every_roll_knows_every_table_cell_the_camera_sees_around_the_box():
    # 320 x 240: the scene cloud's ~6 mm stride there leaves up to 13 seen cells of a roll unknown.
    _, _, segmentation = segment_scene([BOX])
    (segment,) = segmentation.segments
    search = SegmentSearch(segment, grid_cloud(segmentation, SearchParams.cell), segmentation.table, [DOWN], SearchParams())
    camera = np.array(CAMERA_POSITION)
    for grid in search.grids[0]:
        size = grid.heights.shape[0]
        rows, columns = np.mgrid[0:size, 0:size]
        across = grid.cell_centres(rows.ravel(), columns.ravel())
        on_table = search.frames[0].to_base(np.column_stack([across, np.zeros(len(across))]))
        near = np.linalg.norm(on_table[:, :2] - BOX.center[:2], axis=1) < 0.15
        seen = np.ones(len(on_table), dtype=bool)  # all four corners of the cell visible past the box
        for corner in ((-1, -1), (-1, 1), (1, -1), (1, 1)):
            corner_points = on_table + 0.007 * np.array([*corner, 0.0])
            seen &= np.isinf(BOX.ray_hits(camera, corner_points - camera))
        assert (near & seen).sum() >= 500
        assert np.isfinite(grid.heights.ravel()[near & seen]).all(), f"roll {math.degrees(grid.roll):.0f} deg"


def test_a_dropout_inside_a_top_face_is_filled_as_the_top_not_as_a_hole():
    heights = np.zeros((20, 20), dtype=np.float32)
    heights[5:15, 5:15] = 0.04  # an object's top face
    heights[9:11, 9:11] = np.nan  # no depth there (a shiny spot)
    heights[0:2, 0:2] = np.nan  # nothing seen at the edge of the table
    filled = fill_unknown(heights, radius=2)
    np.testing.assert_allclose(filled[9:11, 9:11], 0.04)
    np.testing.assert_allclose(filled[0:2, 0:2], 0.0)
    assert not np.isnan(filled).any()


def _box_surface_and_table(box: Box, spacing: float = 0.0015) -> np.ndarray:
    """Points on every face of the box except the bottom, and on the table around it."""
    half = np.array(box.size) / 2
    faces = []
    for axis in range(3):
        for sign in ((1.0,) if axis == 2 else (-1.0, 1.0)):
            others = [k for k in range(3) if k != axis]
            a = np.arange(-half[others[0]], half[others[0]] + 1e-9, spacing)
            b = np.arange(-half[others[1]], half[others[1]] + 1e-9, spacing)
            grid_a, grid_b = np.meshgrid(a, b)
            local = np.zeros((grid_a.size, 3))
            local[:, others[0]], local[:, others[1]] = grid_a.ravel(), grid_b.ravel()
            local[:, axis] = sign * half[axis]
            faces.append(local @ box.rotation.T + box.center)
    table_xy = np.stack(np.meshgrid(np.arange(-0.35, 0.35, 0.004), np.arange(-0.35, 0.35, 0.004)), -1).reshape(-1, 2)
    table_xy = table_xy + box.center[:2]
    table = np.column_stack([table_xy, np.full(len(table_xy), TABLE_HEIGHT)])
    return np.vstack(faces + [table[~box.contains(table, tolerance=0.001)]])


def test_a_tilted_approach_sees_a_box_at_30_degrees_as_ray_casting_does():
    box = Box(center_xy=(0.6, 0.0), size=(0.06, 0.04, 0.05), yaw_deg=15.0)
    tilt = math.radians(30)
    approach = np.array([math.sin(tilt), 0.0, -math.cos(tilt)])
    table = TablePlane(normal=np.array([0.0, 0.0, 1.0]), offset=-TABLE_HEIGHT, hull=np.zeros((0, 2)))
    origin = box.center + approach * (box.size[2] / 2 / math.cos(tilt))  # where the line through the centre meets the table
    frame = ApproachFrame.make(approach, origin)
    points = _box_surface_and_table(box)
    base = base_grid(frame.to_frame(points), frame.to_frame(points[box.contains(points, 1e-6)]), 0.01, 56)
    grid = roll_grid(base, 0.0, 0.01, 56)

    # Expected: for each cell, the highest first hit (along up) of rays cast along the approach through it.
    offsets = (np.arange(4) - 1.5) * 0.0025
    rows, columns = np.mgrid[0:56, 0:56]
    centres = grid.cell_centres(rows.ravel(), columns.ravel())
    sub = (centres[:, None, None, :] + offsets[None, :, None, None] * grid.closing + offsets[None, None, :, None] * grid.side).reshape(-1, 2)
    start = frame.to_base(np.column_stack([sub, np.ones(len(sub))]))  # 1 m up the approach frame
    t = box.ray_hits(start, np.tile(approach, (len(sub), 1)))
    expected = (1.0 - t).reshape(56 * 56, 16)
    all_hit = np.isfinite(expected).all(axis=1)
    assert all_hit.sum() >= 15

    measured = grid.heights.ravel()[all_hit]
    np.testing.assert_allclose(measured, expected[all_hit].max(axis=1), atol=0.004)
    assert grid.occupied.ravel()[all_hit].all()
    # The table, seen along a 30 deg approach, is a slope in the grid; the grid follows it.
    any_hit = np.isfinite(expected).any(axis=1).reshape(56, 56)
    near_box = scipy.ndimage.binary_dilation(any_hit, iterations=1).ravel()  # cells the box's edge may reach into
    on_table = ~near_box & (np.linalg.norm(centres, axis=1) < 0.2)
    slope_heights = frame.table_height(table, centres[on_table])
    np.testing.assert_allclose(grid.heights.ravel()[on_table], slope_heights, atol=0.01 * math.tan(tilt) / 2 + 0.002)
    assert np.ptp(slope_heights) > 0.15  # really sloped: about tan(30 deg) x 0.4 m
