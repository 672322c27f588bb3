"""The depth filter chain (grasp_daemon/perception/depth_filter.py): what each filter does to depth,
and that a filled hole never becomes foreground or a segment point in the pipeline."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from conftest import DEFAULT_CONFIG
from grasp_daemon.config import DaemonConfig, resolve
from grasp_daemon.perception.depth_filter import (
    DepthFilterChain,
    DepthFilterSettings,
    HoleFillingSettings,
    SpatialFilter,
    SpatialFilterSettings,
    TemporalFilter,
    TemporalFilterSettings,
    fill_holes,
)
from grasp_daemon.pipeline import Pipeline, only_measured
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from synthetic import TABLE_HEIGHT, TALL_BOX, render

SHAPE = (120, 160)
STEP = 0.03  # m: the step edge the spatial filter must keep sharp
NOISE = 0.003  # m


def noisy_step(seed: int = 0, holes: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat surface at 0.8 m whose right half is 3 cm nearer, with 3 mm noise; (noisy, truth)."""
    truth = np.full(SHAPE, 0.8, dtype=np.float32)
    truth[:, SHAPE[1] // 2:] -= STEP
    rng = np.random.default_rng(seed)
    noisy = (truth + rng.normal(0, NOISE, SHAPE)).astype(np.float32)
    noisy[rng.random(SHAPE) < holes] = 0
    return noisy, truth


def recursive_reference(depth: np.ndarray, alpha: float, delta: float, iterations: int) -> np.ndarray:
    """The spatial filter written as the per-pixel recursion: y, then x passes, then x, then y, ..."""
    image = np.where(depth > 0, depth, -1e6).astype(np.float64)

    def down(a: np.ndarray) -> np.ndarray:
        out = a.copy()
        for i in range(1, a.shape[0]):
            connected = np.abs(a[i] - a[i - 1]) <= delta
            out[i] = np.where(connected, alpha * a[i] + (1 - alpha) * out[i - 1], a[i])
        return out

    def both(a: np.ndarray) -> np.ndarray:
        return down(down(a)[::-1])[::-1]

    for iteration in range(iterations):
        if iteration % 2 == 0:
            image = both(both(image).T).T
        else:
            image = both(both(image.T).T)
    return np.where(depth > 0, image, 0)


def test_spatial_filter_is_the_edge_stopped_recursion():
    noisy, _ = noisy_step(holes=0.05)
    for iterations in (1, 2):
        settings = SpatialFilterSettings(alpha=0.5, delta=0.02, iterations=iterations)
        assert np.abs(SpatialFilter(settings).apply(noisy) - recursive_reference(noisy, 0.5, 0.02, iterations)).max() < 1e-4


def test_spatial_filter_smooths_a_noisy_plane_and_keeps_a_3cm_step_sharp():
    noisy, truth = noisy_step()
    filtered = SpatialFilter(SpatialFilterSettings()).apply(noisy)
    inner = np.zeros(SHAPE, dtype=bool)
    inner[10:-10, 10:SHAPE[1] // 2 - 10] = inner[10:-10, SHAPE[1] // 2 + 10:-10] = True
    before = np.sqrt(np.mean((noisy - truth)[inner] ** 2))
    after = np.sqrt(np.mean((filtered - truth)[inner] ** 2))
    assert after < before / 5  # measured: 3.0 mm -> 0.34 mm
    # The two columns either side of the step keep their own side's depth: nothing blended across.
    edge = slice(SHAPE[1] // 2 - 2, SHAPE[1] // 2 + 2)
    assert np.abs(filtered[:, edge] - truth[:, edge]).max() < 3 * NOISE
    # A filter that smoothed across it would pull them ~STEP / 3 towards the other side:
    blended = SpatialFilter(SpatialFilterSettings(delta=0.05)).apply(noisy)
    assert np.abs(blended[:, edge] - truth[:, edge]).max() > STEP / 4


def test_spatial_filter_leaves_holes_holes_and_alpha_1_unchanged():
    noisy, _ = noisy_step(holes=0.1)
    filtered = SpatialFilter(SpatialFilterSettings()).apply(noisy)
    assert np.array_equal(filtered == 0, noisy == 0)
    assert filtered[noisy > 0].min() > 0.7  # no hole dragged a neighbour towards 0
    assert np.array_equal(SpatialFilter(SpatialFilterSettings(alpha=1.0)).apply(noisy), noisy)


def frame_with(depth: np.ndarray, frame_id: int, stamp_s: float | None = None):
    frame = render(width=SHAPE[1], height=SHAPE[0], frame_id=frame_id)
    header = frame.header if stamp_s is None else frame.header.model_copy(update={"stamp_ns": int(stamp_s * 1e9)})
    return type(frame)(header=header, color=frame.color, depth=depth)


def test_temporal_filter_averages_a_static_scene_over_frames():
    temporal = TemporalFilter(TemporalFilterSettings(alpha=0.4))
    truth = noisy_step()[1]
    errors = []
    for index in range(12):
        noisy = noisy_step(seed=index)[0]
        errors.append(np.sqrt(np.mean((temporal.apply(frame_with(noisy, index), noisy) - truth) ** 2)))
    # An exponential average with weight a keeps sqrt(a / (2 - a)) of the noise: 0.5 at a = 0.4.
    assert errors[0] == pytest.approx(NOISE, rel=0.05)
    assert errors[-1] < 0.6 * errors[0]


def test_temporal_filter_restarts_at_motion_and_fills_holes_by_persistence():
    settings = TemporalFilterSettings(alpha=0.4, delta=0.02, persistence_valid=2, persistence_frames=4)
    temporal = TemporalFilter(settings)
    depth = np.full(SHAPE, 0.8, dtype=np.float32)
    for index in range(2):
        temporal.apply(frame_with(depth, index), depth)
    moved = depth.copy()
    moved[:, :10] = 0.7  # an object came in: 10 cm, not noise
    moved[:, 10:20] = 0.81  # noise-sized: averaged
    moved[5, 50] = 0  # a hole where the pixel was valid in the last frames
    out = temporal.apply(frame_with(moved, 2), moved)
    assert np.all(out[:, :10] == np.float32(0.7))
    assert np.allclose(out[:, 10:20], 0.4 * 0.81 + 0.6 * 0.8)
    assert out[5, 50] == pytest.approx(0.8)  # valid in 2 of the last 4 frames: keeps its last value
    # A pixel valid in only one of the last four frames stays a hole.
    fresh = TemporalFilter(settings)
    first = np.zeros(SHAPE, dtype=np.float32)
    first[0, 0] = 0.8
    fresh.apply(frame_with(first, 0), first)
    for index in (1, 2):
        hole = np.zeros(SHAPE, dtype=np.float32)
        assert fresh.apply(frame_with(hole, index), hole)[0, 0] == 0


@pytest.mark.parametrize("change", ["id back", "gap", "size"])
def test_temporal_history_starts_afresh_when_the_stream_restarts(change):
    temporal = TemporalFilter(TemporalFilterSettings(reset_gap_s=1.0))
    depth = np.full(SHAPE, 0.8, dtype=np.float32)
    temporal.apply(frame_with(depth, 5, stamp_s=100.0), depth)
    later = np.full(SHAPE, 0.81, dtype=np.float32)
    if change == "id back":
        frame = frame_with(later, 0, stamp_s=100.03)
    elif change == "gap":
        frame = frame_with(later, 6, stamp_s=101.5)
    else:
        later = np.full((SHAPE[0] // 2, SHAPE[1] // 2), 0.81, dtype=np.float32)
        frame = frame_with(later, 6, stamp_s=100.03)
    assert np.array_equal(temporal.apply(frame, later), later)  # no average with the old stream's 0.8
    assert temporal.resets == 1
    continued = np.full(later.shape, 0.82, dtype=np.float32)
    header = frame.header.model_copy(update={"frame_id": frame.frame_id + 1, "stamp_ns": frame.header.stamp_ns + 33_000_000})
    assert np.allclose(temporal.apply(type(frame)(header=header, color=frame.color, depth=continued), continued),
                       0.4 * 0.82 + 0.6 * 0.81)


def test_hole_filling_modes():
    depth = np.full((5, 8), 0.8, dtype=np.float32)
    depth[:, 4:] = 0.7
    depth[2, 3:5] = 0  # one hole on the step: rim 0.8 on the left, 0.7 on the right
    depth[0, 0] = 0  # one at the border
    nearest = fill_holes(depth, HoleFillingSettings(mode="nearest"))
    farthest = fill_holes(depth, HoleFillingSettings(mode="farthest"))
    left = fill_holes(depth, HoleFillingSettings(mode="left"))
    assert np.allclose(nearest[2, 3:5], 0.7) and np.allclose(farthest[2, 3:5], 0.8)
    assert np.allclose(left[2, 3:5], 0.8)
    assert nearest[0, 0] == farthest[0, 0] == np.float32(0.8)
    assert left[0, 0] == 0  # nothing to its left
    assert fill_holes(depth, HoleFillingSettings(max_hole_pixels=1))[2, 3] == 0  # a 2-pixel hole is too large
    assert np.array_equal(fill_holes(np.zeros((4, 4), np.float32), HoleFillingSettings()), np.zeros((4, 4)))


def test_chain_reports_measured_pixels():
    noisy, _ = noisy_step(holes=0.05)
    filtered = DepthFilterChain(DepthFilterSettings(enabled=True)).apply(frame_with(noisy, 0))
    assert np.array_equal(filtered.measured, noisy > 0)
    assert (filtered.depth > 0).all()  # every hole filled (they all have a rim)


# --- in the pipeline --------------------------------------------------------------------------

def pipeline(**depth_filter) -> Pipeline:
    config = yaml.safe_load(DEFAULT_CONFIG.read_text())
    if depth_filter:
        config["depth_filter"] = depth_filter
    return Pipeline.build(resolve(DaemonConfig.model_validate(config), registered_stages(make_plugin_manager()), "test"))


def box_frames(hole: bool):
    """The empty table, then TALL_BOX on it; with ``hole``, the box's frame loses the depth of a
    patch straddling its edge (box top and table both on the patch's rim)."""
    background = render(background=True, depth_noise_m=0.001, frame_id=0)
    frame = render((TALL_BOX,), frame_id=1, depth_noise_m=0.001, seed=1)
    patch = np.zeros(frame.depth.shape, dtype=bool)
    if hole:
        box = frame.depth < background.depth - 0.02
        v, u = np.nonzero(box)
        row, left = int(np.median(v)), int(u[v == int(np.median(v))].max())  # the box's right edge on its middle row
        patch[row - 6: row + 6, left - 8: left + 8] = True
        depth = frame.depth.copy()
        depth[patch] = 0
        frame = type(frame)(header=frame.header, color=frame.color, depth=depth)
    return background, frame, patch


def test_filled_holes_are_never_foreground_nor_segment_points_but_stay_obstacles():
    background, frame, patch = box_frames(hole=True)
    pipe = pipeline(enabled=True)  # hole filling: nearest
    pipe.perceive(background)
    result = pipe.perceive(frame)
    (segment,) = result.segmentation.segments
    pixels = segment.pixels
    assert not patch[pixels[:, 1], pixels[:, 0]].any()
    assert not (segment.mask & patch).any()
    filtered = pipe.depth_filter.apply(frame)
    assert not only_measured(pipe.background.apply(filtered), filtered).mask[patch].any()
    # The hole's pixels are in the scene cloud at the box top's depth: occupied, not free table
    # (but for its outer 2 px, which the background stage's 5x5 median mixes with the table).
    scene = result.segmentation.scene
    inner = np.zeros_like(patch)
    inner[2:-2, 2:-2] = patch[:-4, :-4] & patch[4:, 4:] & patch[:-4, 4:] & patch[4:, :-4]
    in_patch = inner[scene.pixels[:, 1], scene.pixels[:, 0]]
    assert in_patch.sum() >= 3
    heights = result.segmentation.table.height_of(scene.points[in_patch])
    assert heights.min() > TALL_BOX.size[2] - 0.01


def test_without_the_measured_mask_the_filled_hole_would_be_foreground():
    """The test above has teeth: the filled patch differs from the background's depth."""
    background, frame, patch = box_frames(hole=True)
    pipe = pipeline(enabled=True)
    pipe.perceive(background)
    filtered = pipe.depth_filter.apply(frame)
    assert pipe.background.apply(filtered).mask[patch].mean() > 0.5


def test_filter_off_gives_the_same_poses_as_no_filter_section():
    background, frame, _ = box_frames(hole=False)
    answers = []
    for pipe in (pipeline(), pipeline(enabled=False, spatial={"iterations": 3})):
        assert pipe.depth_filter is None
        pipe.perceive(background)
        message = pipe.perceive(frame).message
        assert "depth_filter" not in message.latency_ms
        answers.append([pose.model_dump_json() for pose in message.poses])
    assert answers[0] and answers[0] == answers[1]


def test_filter_on_still_finds_the_box_and_times_itself():
    background, frame, _ = box_frames(hole=False)
    pipe = pipeline(enabled=True)
    pipe.perceive(background)
    message = pipe.perceive(frame).message
    assert message.poses and "depth_filter" in message.latency_ms
    assert TABLE_HEIGHT < message.poses[0].position[2] < TABLE_HEIGHT + TALL_BOX.size[2] + 0.05


# --- on the simulator's sensor models -------------------------------------------------------

@pytest.fixture(scope="module")
def box_scene():
    """tests/test_sensors.py's 12 cm box on the table, seen straight down from 0.6 m."""
    from grasp_daemon.sim.scene import TabletopScene
    from test_sensors import box_scene_spec

    with TabletopScene(box_scene_spec()) as scene:
        yield scene


def sensed_frames(scene, sensor, count: int):
    from grasp_daemon.types import Frame, FrameHeader

    renderings = [scene.render(sensor, np.random.default_rng(index)) for index in range(count)]
    frames = [Frame(header=FrameHeader(frame_id=index, stamp_ns=index * 33_000_000, **rendering.header_fields),
                    color=rendering.color, depth=rendering.depth) for index, rendering in enumerate(renderings)]
    return renderings, frames


def open_table(rendering) -> np.ndarray:
    """Table pixels at least 20 px from the box and away from the border and the stereo left band."""
    import cv2

    near_box = cv2.dilate((rendering.labels == 0).astype(np.uint8), np.ones((41, 41), np.uint8)) > 0
    table = (rendering.labels == -1) & ~near_box
    table[:10], table[-10:], table[:, :60], table[:, -10:] = False, False, False, False
    return table


@pytest.mark.sim
@pytest.mark.parametrize("sensor_name, spatial_factor, chain_factor", [("stereo", 1.5, 2.0), ("kinect", 4.0, 6.0)])
def test_the_chain_lowers_the_depth_error_of_a_sensor_model_on_the_table(box_scene, sensor_name, spatial_factor,
                                                                         chain_factor):
    """Measured (RMS against PyBullet's exact depth on the open table, mm): stereo 1.28 raw, 0.68 after the
    spatial filter, 0.53 after spatial + temporal over 8 frames; kinect 1.31, 0.16, 0.10."""
    from grasp_daemon.sim.sensors import sensor_spec
    from test_sensors import STEREO_SMALL

    sensor = sensor_spec(sensor_name).model_copy(update={"optics": STEREO_SMALL})
    truth = box_scene.render_view(sensor.camera(box_scene.spec.camera)).depth
    renderings, frames = sensed_frames(box_scene, sensor, 8)
    table = open_table(renderings[0])

    def rms(depth):
        return float(np.sqrt(np.mean((depth - truth)[table & (depth > 0)] ** 2)))

    raw = rms(frames[0].depth)
    assert rms(SpatialFilter(SpatialFilterSettings()).apply(frames[0].depth)) < raw / spatial_factor
    chain = DepthFilterChain(DepthFilterSettings(enabled=True, hole_filling=HoleFillingSettings(enabled=False)))
    for frame in frames:
        filtered = chain.apply(frame)
    assert rms(filtered.depth) < raw / chain_factor


@pytest.mark.sim
def test_stereo_holes_next_to_the_box_never_become_segment_points(box_scene):
    from grasp_daemon.sim.sensors import sensor_spec
    from test_sensors import STEREO_SMALL

    sensor = sensor_spec("stereo").model_copy(update={"optics": STEREO_SMALL})
    background = box_scene.render_background(sensor, np.random.default_rng(10))
    renderings, frames = sensed_frames(box_scene, sensor, 3)
    pipe = pipeline(enabled=True)
    from grasp_daemon.types import Frame, FrameHeader

    pipe.perceive(Frame(header=FrameHeader(frame_id=0, stamp_ns=0, background=True, **background.header_fields),
                        color=background.color, depth=background.depth))
    for index, frame in enumerate(frames):
        frame = type(frame)(header=frame.header.model_copy(update={"frame_id": index + 1, "stamp_ns": (index + 1) * 33_000_000}),
                            color=frame.color, depth=frame.depth)
        segments = pipe.perceive(frame).segmentation.segments
        holes = frame.depth == 0
        assert segments, "the box is found"
        box_band = np.zeros_like(holes)
        for segment in segments:
            assert not holes[segment.pixels[:, 1], segment.pixels[:, 0]].any()
            u0, v0, u1, v1 = segment.bbox
            box_band[max(0, v0 - 10): v1 + 10, max(0, u0 - 10): u1 + 10] = True
        assert (holes & box_band).sum() > 50  # the occlusion band beside the box: holes the chain filled
