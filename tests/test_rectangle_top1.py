"""Detector rectangle, top-1 evaluation: why a miss misses, dense grid labels, the physics top-1."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

from grasp_daemon.formats.cornell import rectangle_corners, rectangle_params
from grasp_daemon_plugins.rectangle import metric as M
from grasp_daemon_plugins.rectangle.grid_labels import GridSettings, grid_grasps


def _rect(center, angle_deg, opening=40.0, plate=20.0):
    a = math.radians(angle_deg)
    return rectangle_corners(np.array(center, dtype=float), np.array([math.cos(a), math.sin(a)]), opening, plate)


def test_a_miss_is_told_apart_as_a_labelled_failure_a_wrong_angle_a_too_big_plate_or_unlabelled():
    positive = np.stack([_rect((100, 100), 0)])
    negative = np.stack([_rect((300, 100), 0)])

    assert M.miss_kind(_rect((100, 100), 10), positive, negative) is None  # right
    assert M.miss_kind(_rect((300, 100), 0), positive, negative) == "negative"
    assert M.miss_kind(_rect((100, 100), 60), positive, negative) == "angle"  # place right, 60° off
    # Right place and angle, but the plate is 50 px across the label's 20: 40 % of it covered.
    assert M.miss_kind(_rect((100, 100), 0, plate=50), positive, negative) == "plate"
    assert M.miss_kind(_rect((100, 300), 0), positive, negative) == "unlabelled"
    # A labelled failure at the same place wins over the other explanations.
    assert M.miss_kind(_rect((100, 100), 60), positive, np.stack([_rect((100, 100), 60)])) == "negative"


def test_the_grid_covers_every_cell_of_a_box_at_every_angle_with_fitted_openings():
    # A 4 cm (x) by 6 cm (y) box, 3 cm high, on a table at z = 0.6: its top face's points.
    xs, ys = np.meshgrid(np.arange(0.0, 0.0401, 0.002), np.arange(0.0, 0.0601, 0.002))
    top = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.63)])
    settings = GridSettings(spacing_m=0.02, angles=2, max_grasps=1000)

    grasps = grid_grasps(top, 0.6, settings, 0.08, 0.045, 0.021, np.random.default_rng(0))

    cells = len(np.unique(np.floor(top[:, :2] / 0.02), axis=0))
    assert len(grasps.width) == cells * 2  # every cell, both closing axes
    np.testing.assert_allclose(grasps.position[:, 2], 0.61)  # 2 cm below the top
    along_x = np.abs(grasps.closing[:, 0]) > 0.99
    # Closing along x from a centre at x: the opening spans the box's farther edge twice, plus 1 cm.
    expected = np.minimum(2 * np.maximum(grasps.position[along_x, 0], 0.04 - grasps.position[along_x, 0]) + 0.01, 0.08)
    np.testing.assert_allclose(grasps.width[along_x], expected, atol=1e-9)
    assert (grasps.width[~along_x] <= 0.08).all() and (grasps.width[~along_x] > 0.06).all()  # 6 cm side, capped at 8
    thinned = grid_grasps(top, 0.6, GridSettings(spacing_m=0.02, angles=2, max_grasps=5), 0.08, 0.045, 0.021,
                          np.random.default_rng(0))
    assert len(thinned.width) == 5


def generate_dataset(data, objects: str, scenes: int, seed: int):
    """``grasp-daemon dataset generate`` of top-down grasps, 16 per object, at 320x240, into ``data``."""
    from grasp_daemon.cli import main

    result = CliRunner().invoke(main, ["dataset", "generate", "--objects", objects, "--scenes", str(scenes),
                                       "--grasps-per-object", "16", "--top-down-share", "1", "--seed", str(seed),
                                       "--width", "320", "--height", "240", "--out", str(data)])
    assert result.exit_code == 0, result.output
    return data


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    return generate_dataset(tmp_path_factory.mktemp("top1") / "data", "standing:0-39", 2, 3)


@pytest.mark.sim
def test_features_from_two_processes_are_those_of_one(generated):
    from grasp_daemon_plugins.rectangle import search as S
    from grasp_daemon_plugins.rectangle.grading import Perturbation, load_grades
    from grasp_daemon_plugins.rectangle.training import _extract_features

    graded = load_grades(generated, Perturbation(executions=0))
    one = _extract_features(generated, graded, S.SearchSettings())
    two = _extract_features(generated, graded, S.SearchSettings(), workers=2)

    assert len(np.unique(one.image)) == 2 and len(one.grades) == sum(len(g.grades) for g in graded.values())
    for name in ("strips", "fpfh", "grades", "image"):
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name))
    assert two.objects == one.objects


@pytest.mark.sim
def test_grid_labels_and_the_physics_top1_on_a_generated_image(generated):
    from grasp_daemon.sim.dataset import load_scene_grasps
    from grasp_daemon_plugins.rectangle.grid_labels import GRID_FOLDER, load_grid_labels, rectangle_grasp
    from grasp_daemon_plugins.rectangle.training import physics_top1, search_cases

    data = generated
    settings = GridSettings(spacing_m=0.015, angles=4, max_grasps=24)

    labels = load_grid_labels(data, [0], settings)
    rectangles, lifted = labels[0]
    assert len(rectangles) == 24 and lifted.any()  # a standing shape: some grid grasps lift it
    assert (rectangles >= 0).all() and (rectangles[..., 0] <= 319).all() and (rectangles[..., 1] <= 239).all()
    cached = (data / GRID_FOLDER / "pcd0000.npz").stat().st_mtime_ns
    again = load_grid_labels(data, [0], settings)
    assert (data / GRID_FOLDER / "pcd0000.npz").stat().st_mtime_ns == cached  # read back, not re-executed
    np.testing.assert_array_equal(again[0][1], lifted)

    # The image's positive rectangles executed again, as the detector makes a grasp of a
    # rectangle, mostly lift; a rectangle off the object makes no grasp.
    case = search_cases([data], [0])[0]
    assert len(case.positive)
    # A rectangle made of a recorded straight-down grasp turns back into that grasp: same
    # closing axis, same place across the table (the depth and opening are the detector's).
    recorded = load_scene_grasps(data / "grasps" / "pcd0000.npz")
    meta = recorded.metadata
    for row in np.flatnonzero(recorded.rectangle_label == 1):
        position, closing, _ = rectangle_grasp(recorded.rectangle[row], case.obj.xyz, case.obj.mask & case.obj.valid,
                                               meta["camera"], meta["table_height"], 0.08)
        assert abs(closing @ recorded.closing_axis[row]) > 0.98
        across = np.cross([0.0, 0.0, -1.0], closing)
        assert abs((position - recorded.position[row]) @ across) < 0.01  # the camera ray meets the surface, not the centre
    positives = physics_top1([data], [case] * len(case.positive), list(case.positive))
    assert positives["top1_lifted"] >= 0.6 and positives["no_grasp"] == 0, positives
    off = case.positive[0] + np.array([0.0, 200.0 if case.positive[0][:, 1].mean() < 120 else -200.0])
    assert physics_top1([data], [case], [off]) | {"per_image": None} == {
        "lifted": 0, "images": 1, "top1_lifted": 0.0, "wilson_95": [0.0, pytest.approx(0.7935, abs=1e-3)],
        "no_grasp": 1, "per_image": None}


def test_the_selection_chooses_among_the_commands_setting_the_grid_and_the_ablations_groups_once_each():
    from grasp_daemon_plugins.rectangle.training import ABLATIONS, SELECTION_GRID, TrainSettings, setting_choices

    command = TrainSettings(groups=("image", "cloud"))

    assert setting_choices(command, [], ablation=False) == [command]  # nothing to choose: no cross-validation
    choices = setting_choices(command, list(SELECTION_GRID), ablation=True)
    assert choices[0] == command  # first, so that it wins ties
    assert len(set(choices)) == len(choices)  # C 0.01 and the ablation's image+cloud are the command's setting
    assert {c.groups for c in choices} == set(ABLATIONS)
    assert {c.C for c in choices} == {0.001, 0.01, 0.1}


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    """12 single-object scenes: enough objects for an object-wise test part and 3 training folds."""
    return generate_dataset(tmp_path_factory.mktemp("select") / "data", "random:0-399,standing:0-39", 12, 5)


def _evaluate_watching_the_selection(data, monkeypatch, scramble_test_part: bool) -> tuple[dict, set[int], set[int]]:
    """``evaluate`` with the ablation and a C grid; the images cross-validation was handed, and
    the test images.  With ``scramble_test_part``, the test images' grades are reversed and their
    labelled successes and failures swapped before ``evaluate`` sees them."""
    from dataclasses import replace

    from grasp_daemon_plugins.rectangle import search as S
    from grasp_daemon_plugins.rectangle import training as T
    from grasp_daemon_plugins.rectangle.grading import Perturbation

    perturbation, settings = Perturbation(executions=0), S.SearchSettings()
    features = T.load_features([data], perturbation, settings)
    _, test_images = T.split(features, "object", test_share=0.3, seed=0)
    test = set(test_images.tolist())
    if scramble_test_part:
        on_test = np.isin(features.image, test_images)
        scrambled = replace(features, grades=np.where(on_test, 1.0 - features.grades, features.grades))
        monkeypatch.setattr(T, "load_features", lambda *args, **kwargs: scrambled)
        search_cases = T.search_cases

        def swapped_labels(directories, image_ids):
            return [replace(case, positive=case.negative, negative=case.positive)
                    if case.image_id in test and len(case.negative) else case
                    for case in search_cases(directories, image_ids)]

        monkeypatch.setattr(T, "search_cases", swapped_labels)
    seen: set[int] = set()
    cross_validate = T.cross_validate

    def watched(training, cases, *args, **kwargs):
        seen.update(training.image.tolist())
        seen.update(case.image_id for case in cases)
        return cross_validate(training, cases, *args, **kwargs)

    monkeypatch.setattr(T, "cross_validate", watched)
    report = T.evaluate([data], "object", perturbation, T.TrainSettings(groups=("image", "cloud")), settings,
                        ablation=True, test_share=0.3, candidates=[{"C": 0.001}, {"C": 1.0}])
    monkeypatch.undo()
    return report, seen, test


@pytest.mark.sim
def test_the_setting_is_chosen_on_the_training_objects_and_the_test_part_is_scored_once(objects, monkeypatch):
    from grasp_daemon_plugins.rectangle.training import ABLATIONS

    report, seen, test = _evaluate_watching_the_selection(objects, monkeypatch, scramble_test_part=False)

    assert test and seen and not seen & test  # cross-validation never saw a test image
    assert report["train_images"] == len(seen)
    assert sum(r["chosen"] for r in report["cross_validation"]) == 1
    chosen = next(r for r in report["cross_validation"] if r["chosen"])
    assert report["groups"] == list(chosen["groups"]) and report["train"]["C"] == chosen["C"]
    # The ablation's figures are the validation figures of each group set; the test's only the chosen one's.
    assert set(report["ablation"]) == {"+".join(groups) for groups in ABLATIONS}
    assert all(figures["images"] == chosen["images"] for figures in report["ablation"].values())

    scrambled, seen_scrambled, _ = _evaluate_watching_the_selection(objects, monkeypatch, scramble_test_part=True)

    assert seen_scrambled == seen
    assert scrambled["train"] == report["train"]
    assert scrambled["cross_validation"] == [r | {"cpu_s": s["cpu_s"]}
                                             for r, s in zip(report["cross_validation"], scrambled["cross_validation"])]
    assert (scrambled["right"], scrambled["misses"]) != (report["right"], report["misses"])  # the test part did change
