"""Background stage mog2: learns the empty table, then marks what stands on it."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest
from pydantic import ValidationError
from synthetic import SMALL_BOX, TABLE_COLOR, TALL_BOX, Box, render

from grasp_daemon_plugins.background_mog2 import Mog2Background, Mog2Params

OBJECTS = [SMALL_BOX, TALL_BOX]


def object_pixels(background_frame, object_frame) -> np.ndarray:
    """Pixels where an object hides the table: the ground truth of the foreground."""
    return np.abs(object_frame.depth - background_frame.depth) > 0.002


def far_from(pixels: np.ndarray, distance_px: int) -> np.ndarray:
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * distance_px + 1, 2 * distance_px + 1))
    return ~cv2.dilate(pixels.astype(np.uint8), kernel).astype(bool)


def test_before_any_background_everything_is_foreground():
    model = Mog2Background(Mog2Params())

    result = model.apply(render(OBJECTS, frame_id=1))

    assert not result.learned
    assert result.mask.all()
    assert result.depth.dtype == np.float32 and np.all(result.depth > 0)


def test_after_a_background_frame_the_boxes_are_marked_and_the_table_is_not():
    params = Mog2Params()
    model = Mog2Background(params)
    background = render(background=True, depth_noise_m=0.001, seed=1)
    scene = render(OBJECTS, frame_id=1, depth_noise_m=0.001, seed=2)

    learnt = model.apply(background)
    result = model.apply(scene)

    assert learnt.learned and not learnt.mask.any()
    assert result.learned
    truth = object_pixels(render(), render(OBJECTS))  # noise-free renders
    assert result.mask[truth].mean() > 0.99
    table = far_from(truth, params.dilate_px + 3)
    assert result.mask[table].mean() < 0.01


def test_a_box_coloured_like_the_table_is_found_by_its_depth():
    model = Mog2Background(Mog2Params())
    camouflaged = Box(center_xy=(0.55, 0.0), size=(0.05, 0.08, 0.05), color=TABLE_COLOR)
    background = render(background=True)
    scene = render([camouflaged], frame_id=1)

    model.apply(background)
    result = model.apply(scene)

    assert result.mask[object_pixels(background, scene)].mean() > 0.99


def test_the_first_learn_frames_are_learnt_without_the_background_flag():
    model = Mog2Background(Mog2Params(learn_frames=2))
    background = render()

    first, second = model.apply(background), model.apply(render(frame_id=1, seed=1))
    scene = render(OBJECTS, frame_id=2)
    result = model.apply(scene)

    assert not first.mask.any() and not second.mask.any()
    assert result.learned
    assert result.mask[object_pixels(background, scene)].mean() > 0.99
    assert result.mask[far_from(object_pixels(background, scene), 10)].mean() < 0.01


def test_a_new_resolution_resets_the_model(caplog):
    model = Mog2Background(Mog2Params())
    model.apply(render(background=True))

    with caplog.at_level(logging.WARNING):
        result = model.apply(render(OBJECTS, width=160, height=120, frame_id=1))

    assert not result.learned and result.mask.all()
    assert "reset" in caplog.text


def test_misspelt_params_are_rejected():
    with pytest.raises(ValidationError):
        Mog2Params(dilate=3)


@pytest.mark.parametrize("downsample", [1, 2])
@pytest.mark.parametrize("size", [(320, 240), (321, 239)], ids=["even", "odd"])
def test_a_flat_patch_of_another_colour_is_found_by_the_colour_model(downsample, size):
    # Same depth as the table, so only the colour model (on 2x2 blocks by default) can see it.
    width, height = size
    model = Mog2Background(Mog2Params(color_downsample=downsample))
    model.apply(render(background=True, width=width, height=height))
    frame = render(frame_id=1, seed=1, width=width, height=height)
    patch = np.zeros(frame.depth.shape, dtype=bool)
    patch[100:130, 150:190] = True
    frame.color[patch] = (30, 30, 200)

    foreground = model.apply(frame)

    assert foreground.mask.shape == frame.depth.shape
    assert foreground.mask[patch].all()
    assert not foreground.mask[far_from(patch, 10)].any()
