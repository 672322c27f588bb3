"""Detector rectangle in the pipeline: the shipped model on rendered boxes, the config, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from synthetic import Box, box_of, segment_scene

from grasp_daemon.types import DetectionInput, GripperLimits
from grasp_daemon_plugins.rectangle.detector import RectangleDetector, RectangleParams

GRIPPER = GripperLimits(max_opening=0.08, finger_depth=0.04)
# Flat boxes, like the tuning objects (1.4-3 cm tall); each fits the 8 cm gripper across its short side only.
BOXES = [Box(center_xy=(0.50, -0.10), size=(0.04, 0.10, 0.025), yaw_deg=30.0, color=(200, 40, 40)),
         Box(center_xy=(0.62, 0.10), size=(0.05, 0.11, 0.03), yaw_deg=-20.0, color=(40, 180, 60))]


@pytest.fixture(scope="module")
def detected():
    frame, foreground, segmentation = segment_scene(BOXES)
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    return segmentation, RectangleDetector(RectangleParams()).detect(inputs)


@pytest.mark.sim
def test_best_grasp_of_each_object_lifts_most_tuning_objects_in_simulation():
    """The first four benchmark scenes (3 random_urdfs 000-399 each, 320x240): the pipeline's
    best rectangle per segment, executed by the PyBullet gripper, lifts most objects."""
    import time

    from conftest import REPO

    from grasp_daemon.config import load_config, resolve
    from grasp_daemon.pipeline import Pipeline
    from grasp_daemon.plugins import make_plugin_manager, registered_stages
    from grasp_daemon.protocol import decode_frame
    from grasp_daemon.sim.benchmark import scene_seeds
    from grasp_daemon.sim.camera import frame_payload
    from grasp_daemon.sim.gripper import GraspSimulator
    from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene

    path = REPO / "config" / "rectangle.yaml"
    resolved = resolve(load_config(path), registered_stages(make_plugin_manager()), str(path))
    lifted = tried = 0
    for seed in scene_seeds(0, 4):
        pipeline = Pipeline.build(resolved)
        spec = SceneSpec.from_object_spec("random:0-399", 3, seed, camera=CameraSpec(width=320, height=240))
        with TabletopScene(spec) as scene:
            background = decode_frame(frame_payload(scene.render_background(), 0, time.time_ns(), "16UC1", True, None))
            frame = decode_frame(frame_payload(scene.render(), 1, time.time_ns(), "16UC1", False, None))
            description = scene.scene_description()
        pipeline.perceive(background)
        poses = pipeline.perceive(frame).message.poses
        pipeline.close()
        best = {}
        for pose in poses:  # best first
            best.setdefault(pose.segment_id, pose)
        simulator = GraspSimulator.from_scene_description(description)
        try:
            for pose in best.values():
                tried += 1
                lifted += simulator.execute(pose).success
        finally:
            simulator.close()

    assert tried >= 10  # nearly every one of the 12 objects got a grasp
    # A guard against breakage, not the rate (the judge's 300 sparse objects measure that, in
    # docs/benchmarks.md): with the shipped config 7 of these 11 lift (95 % Wilson [39 %, 85 %]).
    assert lifted >= 0.6 * tried


def test_every_pose_keeps_its_rectangle_and_fits_the_gripper(detected):
    _, poses = detected
    for pose in poses:
        assert pose.detector == "rectangle"
        assert pose.width <= GRIPPER.max_opening
        rect = pose.extras["rectangle"]
        assert set(rect) == {"center_px", "angle_deg", "opening_px", "plate_px"}
        assert 0 <= rect["angle_deg"] < 180 and rect["opening_px"] > 0
        assert pose.extras["candidates"] >= pose.extras["reranked"] > 0


def test_rectangle_config_is_complete_and_selects_the_detector():
    from conftest import REPO

    from grasp_daemon.config import load_and_resolve
    from grasp_daemon.plugins import make_plugin_manager, registered_stages

    resolved = load_and_resolve(REPO / "config" / "rectangle.yaml", registered_stages(make_plugin_manager()))
    assert resolved.stages["detector"].spec.name == "rectangle"
    default_keys = (REPO / "config" / "default.yaml").read_text().count("\n")
    assert (REPO / "config" / "rectangle.yaml").read_text().count("\n") > default_keys  # a full copy, plus params


@pytest.mark.sim
def test_train_and_evaluate_commands_run_on_a_generated_dataset(tmp_path):
    from grasp_daemon.cli import main

    runner = CliRunner()
    data = tmp_path / "data"
    result = runner.invoke(main, ["dataset", "generate", "--objects", "random:0-399", "--scenes", "4",
                                  "--grasps-per-object", "16", "--width", "320", "--height", "240", "--out", str(data)])
    assert result.exit_code == 0, result.output
    model = tmp_path / "model" / "rect"
    result = runner.invoke(main, ["train", "rectangle", "--data", str(data), "--out", str(model), "--perturbations", "0",
                                  "--groups", "image,cloud"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "model" / "rect.npz").is_file() and (tmp_path / "model" / "rect.json").is_file()
    meta = json.loads((tmp_path / "model" / "rect.json").read_text())
    assert meta["groups"] == ["image", "cloud"] and meta["images"] >= 3

    report = tmp_path / "eval.json"
    result = runner.invoke(main, ["evaluate", "rectangle", "--data", str(data), "--split", "image", "--perturbations", "0",
                                  "--groups", "image,cloud", "--no-ablation", "--json", str(report)])
    assert result.exit_code == 0, result.output
    figures = json.loads(report.read_text())
    assert 0 <= figures["top1_accuracy_jaccard"] <= 1 and 0 <= figures["top1_accuracy"] <= 1
    assert figures["split"] == "image" and figures["groups"] == ["image", "cloud"]

    detector = RectangleDetector(RectangleParams(model=str(model)))
    assert detector.model.groups.names == ("image", "cloud")


def test_the_hand_check_sees_neighbours_under_the_fingers_and_the_palm_but_not_the_grasped_object():
    """A 4 cm wide object grasped from above with a 6 cm opening: its own points lie between
    the fingers; a neighbour where a finger comes down, or tall enough to meet the palm, collides."""
    from grasp_daemon.grasping.hand import hand_collides

    down, closing = np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])
    position = np.array([0.5, 0.0, 0.64])  # between the fingertips, 2 cm below the object's top at 0.66
    grid = np.stack(np.meshgrid(np.linspace(-0.02, 0.02, 9), np.linspace(-0.03, 0.03, 9), np.linspace(0.62, 0.66, 5)),
                    axis=-1).reshape(-1, 3)
    target = grid + [0.5, 0.0, 0.0]
    table = np.stack(np.meshgrid(np.linspace(0.3, 0.7, 41), np.linspace(-0.2, 0.2, 41), [0.62]), axis=-1).reshape(-1, 3)

    def collides(*parts):
        return hand_collides(np.concatenate(parts), position, down, closing, 0.06, 0.003)

    assert not collides(target, table)
    finger_neighbour = np.array([[0.5 + 0.036, 0.0, 0.65]])  # 3 cm tall, where the right finger comes down
    assert collides(target, table, finger_neighbour)
    assert not collides(target, table, finger_neighbour + [0.0, 0.04, 0.0])  # beside the finger pad: clear
    assert not collides(target, table, finger_neighbour - [0.0, 0.0, 0.02])  # 1 cm tall: below the fingertips
    palm_neighbour = np.array([[0.5 - 0.09, 0.0, 0.70]])  # 9 cm aside, 6 cm above the fingertips: the palm's reach
    assert collides(target, table, palm_neighbour)
    assert not collides(target, table, palm_neighbour - [0.0, 0.0, 0.03])  # lower than the palm's face


def test_the_points_filled_in_per_segment_give_each_crop_what_the_whole_windows_points_give():
    """The detector computes the window's base-frame points only where a segment's crop reads
    them: each crop (all 12 views' channels) must be what it is with every pixel's point."""
    from grasp_daemon.perception.camera import points_image
    from grasp_daemon_plugins.rectangle import features as F
    from grasp_daemon_plugins.rectangle import search as S
    from grasp_daemon_plugins.rectangle.detector import _Window

    frame, foreground, segmentation = segment_scene(BOXES)
    inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GRIPPER)
    detector = RectangleDetector(RectangleParams())
    depth, intrinsics, table = foreground.depth, frame.header.intrinsics, segmentation.table
    window = _Window(40, 30, depth.shape[1] - 20, depth.shape[0] - 10)  # offset, as the detector's is
    depth_w = depth[window.rows, window.cols]
    valid = depth_w > 0
    shifted = intrinsics.model_copy(update={"cx": intrinsics.cx - window.u_lo, "cy": intrinsics.cy - window.v_lo})
    every_point = points_image(depth_w, shifted, frame.camera_to_base)
    every_height = np.where(valid, table.height_of(every_point), 0.0)
    color = frame.color[window.rows, window.cols]
    groups = F.FeatureGroups.from_names(["image", "cloud"])
    assert len(segmentation.segments) == 2
    for segment in segmentation.segments:
        mask = segment.mask[window.rows, window.cols]
        depth_m = float(np.median(depth_w[mask & valid]))
        xyz, height = np.zeros_like(every_point), np.zeros_like(every_height)
        filled = S.ObjectImage(color, xyz, valid, height, mask, intrinsics.fx, depth_m)
        detector._fill_points(filled, window, inputs, xyz, height)
        assert 0 < np.count_nonzero(height) < np.count_nonzero(every_height)  # some, not all, of the window
        whole = S.ObjectImage(color, every_point, valid, every_height, mask, intrinsics.fx, depth_m)
        for a, b in zip(S.build_crop(filled, detector.settings, groups).views,
                        S.build_crop(whole, detector.settings, groups).views, strict=True):
            assert np.array_equal(a.channels, b.channels)
