"""Sensor models of the simulated camera, with real PyBullet on small images."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_daemon.sim.scene import TABLE_CENTER_XY, TABLE_HEIGHT, CameraSpec, ObjectSpec, SceneSpec, TabletopScene
from grasp_daemon.sim.sensors import SENSORS, IdealSpec, KinectSpec, Optics, StereoSpec, sensor_spec

SMALL = Optics(width=160, height=120, fov_deg=45.0)
STEREO_SMALL = Optics(width=424, height=240, fov_deg=58.0)  # D435's field of view at half its resolution
BOX_HEIGHT = 0.12  # m: cube.urdf is 1 m


def looking_down(distance_m: float, optics: Optics = SMALL) -> CameraSpec:
    return CameraSpec(eye=(*TABLE_CENTER_XY, TABLE_HEIGHT + distance_m), target=(*TABLE_CENTER_XY, TABLE_HEIGHT),
                      up=(1.0, 0.0, 0.0), **optics.model_dump())


def box_scene_spec() -> SceneSpec:
    """A 12 cm box on the table, seen straight down from 0.6 m."""
    return SceneSpec(seed=1, objects=(ObjectSpec(urdf="cube.urdf", scale=BOX_HEIGHT),), placement_half_extent=(0.05, 0.05),
                     camera=looking_down(0.6, STEREO_SMALL))


@pytest.fixture(scope="module")
def box_scene():
    with TabletopScene(box_scene_spec()) as scene:
        yield scene


def test_a_view_through_another_camera_is_that_cameras_full_render_bit_for_bit():
    # render_view lays the objects' view over a cached view of the table; the scene built with that
    # camera (the same seed places the same objects) renders everything at once.
    other = CameraSpec(width=320, height=240, fov_deg=58.0, eye=(0.30, 0.05, TABLE_HEIGHT + 0.7))
    with TabletopScene(SceneSpec.from_object_spec("random:0-399", 6, 2, camera=CameraSpec(width=160, height=120))) as scene, \
            TabletopScene(SceneSpec.from_object_spec("random:0-399", 6, 2, camera=other)) as seen_from_other:
        first = scene.render()
        for _ in range(2):  # the second time the table's view comes from the cache
            composed, full = scene.render_view(other), seen_from_other.render()
            assert np.array_equal(composed.depth, full.depth) and np.array_equal(composed.color, full.color)
            assert np.array_equal(composed.labels, full.labels) and (composed.labels >= 0).sum() > 100
        assert np.array_equal(scene.render().color, first.color)  # the table is visible again


def test_ideal_is_the_exact_render_bit_for_bit():
    spec = SceneSpec.from_object_spec("random:0-399", 3, 5, camera=CameraSpec(width=160, height=120))
    with TabletopScene(spec) as scene:
        exact = scene.render()
        for sensed in (scene.render(IdealSpec()), scene.render(sensor_spec("ideal")), scene.render_view(spec.camera)):
            assert np.array_equal(sensed.depth, exact.depth) and sensed.depth.dtype == exact.depth.dtype
            assert np.array_equal(sensed.color, exact.color)
            assert np.array_equal(sensed.labels, exact.labels)
            assert np.array_equal(sensed.camera_to_base, exact.camera_to_base)
            assert sensed.intrinsics == exact.intrinsics and sensed.object_names == exact.object_names
        assert scene.render_background(IdealSpec()).depth.tobytes() == scene.render_background().depth.tobytes()


def test_kinect_noise_on_a_facing_plane_follows_nguyen():
    kinect = KinectSpec()
    distance = 0.7
    with TabletopScene(SceneSpec(camera=looking_down(distance))) as scene:
        truth = scene.render().depth
        sensed = scene.render(kinect, np.random.default_rng(0))
        again = scene.render(kinect, np.random.default_rng(0))
    assert np.array_equal(sensed.depth, again.depth), "the same rng gives the same noise"
    table = np.abs(truth - distance) < 0.005
    valid = table & (sensed.depth > 0)
    assert valid.sum() > 0.95 * table.sum()
    expected = np.hypot(kinect.axial_noise(distance), kinect.quantisation_m / np.sqrt(12))
    assert np.std((sensed.depth - truth)[valid]) == pytest.approx(expected, rel=0.1)
    assert np.all(np.isclose(sensed.depth[valid] / kinect.quantisation_m, np.rint(sensed.depth[valid] / kinect.quantisation_m), atol=1e-3))


def _band_beside(mask: np.ndarray, width: int, side: int, skip: int = 0) -> np.ndarray:
    """Pixels ``skip`` + 1 to ``width`` columns from ``mask`` on its left (side -1) or right (+1), outside it.
    Skipping the first columns leaves out the ring every edge has (jitter, grazing normals)."""
    band = np.zeros_like(mask)
    for step in range(1, width + 1):
        band |= np.roll(mask, side * step, axis=1)
    near = np.zeros_like(mask)
    for step in range(1, skip + 1):
        near |= np.roll(mask, side * step, axis=1)
    return band & ~near & ~mask


def test_kinect_shadow_falls_on_the_side_away_from_the_projector(box_scene):
    kinect = KinectSpec(optics=STEREO_SMALL)  # projector at +x: right of the camera
    sensed = box_scene.render(kinect, np.random.default_rng(0))
    box = sensed.labels == 0
    focal_baseline = sensed.intrinsics.fx * kinect.projector_baseline_m
    shadow_px = int(focal_baseline / (0.6 - BOX_HEIGHT) - focal_baseline / 0.6)  # disparity step at the edge
    assert shadow_px >= 4
    left = _band_beside(box, shadow_px - 1, -1, skip=2)
    right = _band_beside(box, shadow_px - 1, +1, skip=2)
    assert np.mean(sensed.depth[left] == 0) > 0.8
    assert np.mean(sensed.depth[right] == 0) < 0.2


def test_stereo_invalid_beside_the_box_away_from_the_right_imager_and_valid_on_the_open_table(box_scene):
    stereo = StereoSpec(optics=STEREO_SMALL)
    sensed = box_scene.render(stereo, np.random.default_rng(0))
    truth = box_scene.render_view(stereo.camera(box_scene.spec.camera)).depth
    box = sensed.labels == 0
    focal_baseline = sensed.intrinsics.fx * stereo.baseline_m
    occluded_px = int(focal_baseline / (0.6 - BOX_HEIGHT) - focal_baseline / 0.6)
    assert occluded_px >= 4
    # The right imager cannot see the table just left of the box: matching fails there.
    # Some of it is taken by the box's depth instead (edge fattening, as on the real sensor).
    left = _band_beside(box, occluded_px, -1)
    right = _band_beside(box, occluded_px, +1)
    assert np.mean(sensed.depth[left] == 0) > 0.5
    assert np.mean(sensed.depth[right] == 0) < 0.1
    # Open table: beyond the left band the right imager cannot see, away from the box.
    open_table = (sensed.labels == -1) & ~_band_beside(box, 3 * occluded_px, -1) & ~_band_beside(box, 3 * occluded_px, +1)
    open_table[:, : int(focal_baseline / 0.6) + stereo.block_size] = False
    valid = open_table & (sensed.depth > 0)
    assert valid.sum() > 0.95 * open_table.sum()
    errors = np.abs(sensed.depth - truth)[valid]
    assert np.median(errors) < 3 * stereo.depth_rms_formula(0.6, sensed.intrinsics.fx)
    assert np.mean(errors < 0.01) > 0.99


def test_background_through_a_sensor_is_the_empty_table_seen_by_it(box_scene):
    kinect = KinectSpec(optics=STEREO_SMALL)
    background = box_scene.render_background(kinect, np.random.default_rng(0))
    assert background.object_names == () and np.all(background.labels == -1)
    assert background.depth.shape == (STEREO_SMALL.height, STEREO_SMALL.width)
    exact = box_scene.render_view(kinect.camera(box_scene.spec.camera))
    assert not np.array_equal(background.depth, exact.depth)


def test_unknown_sensor_names_the_choices():
    assert set(SENSORS) == {"ideal", "kinect", "stereo"}
    with pytest.raises(ValueError, match="unknown sensor 'lidar'.*ideal, kinect, stereo"):
        sensor_spec("lidar")
