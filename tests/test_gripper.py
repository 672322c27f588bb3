"""The PyBullet grasp simulator and the ``pybullet`` executor, with real PyBullet."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from synthetic import Box, segment_scene

from grasp_daemon.config import DaemonConfig, resolve
from grasp_daemon.pipeline import Pipeline
from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.camera import frame_payload
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.sim.gripper import GraspSimParams, GraspSimulator, GripperParams, SimulationParams
from grasp_daemon.sim.scene import TABLE_HEIGHT, CameraSpec, SceneSpec, TabletopScene
from grasp_daemon.types import (
    DetectionInput,
    Frame,
    GraspPose,
    GripperLimits,
    SceneDescription,
    SceneObject,
)
from grasp_daemon_plugins.detector_pca import PcaDetector, PcaParams

from conftest import DEFAULT_CONFIG

BOX_SIZE = (0.05, 0.03, 0.08)  # x, y, height: the short side is along base y
BOX_XY = (0.55, 0.0)
BOX_TOP = TABLE_HEIGHT + BOX_SIZE[2]
BOX_URDF = """<?xml version="1.0"?>
<robot name="box">
  <link name="box">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <collision><geometry><box size="{0} {1} {2}"/></geometry></collision>
  </link>
</robot>
""".format(*BOX_SIZE)
SMALL_CAMERA = CameraSpec(width=320, height=240)
DOWN = np.array([0.0, 0.0, -1.0])


def grasp(position, closing_axis=(0.0, 1.0, 0.0), approach=DOWN, width: float = BOX_SIZE[1]) -> GraspPose:
    return GraspPose.from_axes(
        np.asarray(position, dtype=float),
        np.asarray(approach, dtype=float),
        np.asarray(closing_axis, dtype=float),
        width=width,
        score=1.0,
        detector="test",
        frame_id=0,
        stamp_ns=0,
        segment_id=-1,
    )


CENTRED = grasp([*BOX_XY, BOX_TOP - 0.02])


@pytest.fixture(scope="module")
def box_description(tmp_path_factory) -> SceneDescription:
    urdf = tmp_path_factory.mktemp("box") / "box.urdf"
    urdf.write_text(BOX_URDF)
    half = np.array(BOX_SIZE) / 2
    centre = np.array([*BOX_XY, TABLE_HEIGHT + half[2]])
    box = SceneObject(
        name="box",
        urdf=str(urdf),
        position=centre.tolist(),
        orientation=[0.0, 0.0, 0.0, 1.0],
        aabb_min=(centre - half).tolist(),
        aabb_max=(centre + half).tolist(),
    )
    return SceneDescription(table_height=TABLE_HEIGHT, objects=[box])


@pytest.fixture(scope="module")
def box_sim(box_description):
    with GraspSimulator.from_scene_description(box_description) as simulator:
        yield simulator


def test_centred_top_grasp_across_the_short_side_lifts_the_box(box_sim):
    outcome = box_sim.execute(CENTRED)

    assert outcome.success and outcome.reason == "lifted", outcome.detail
    assert outcome.object_name == "box" and outcome.world == "scene_description"
    assert outcome.lift_height >= 0.10
    assert outcome.final_opening == pytest.approx(BOX_SIZE[1], abs=0.003)  # closed on the short side
    assert outcome.sim_time_s > box_sim.params.simulation.hold_time
    assert 0 < outcome.cpu_time_s < 1.0 and outcome.wall_time_s > 0


def test_grasp_beside_the_box_closes_on_nothing(box_sim):
    outcome = box_sim.execute(grasp([BOX_XY[0], BOX_XY[1] + 0.08, BOX_TOP - 0.02]))

    assert not outcome.success
    assert outcome.reason == "closed_on_nothing", outcome.detail
    assert outcome.object_name is None
    assert outcome.final_opening < 0.002


def test_grasp_through_the_table_collides_on_the_approach(box_sim):
    outcome = box_sim.execute(grasp([BOX_XY[0], BOX_XY[1] + 0.15, TABLE_HEIGHT - 0.03]))

    assert not outcome.success
    assert outcome.reason == "collision_on_approach"
    assert outcome.object_name is None and "table" in outcome.detail
    assert outcome.sim_time_s == 0.0  # the approach is checked kinematically


def test_fingers_landing_on_the_box_collide_on_the_approach(box_sim):
    # Closing along the long side with the opening of the short side: a finger comes down on top.
    outcome = box_sim.execute(grasp([*BOX_XY, BOX_TOP - 0.02], closing_axis=(1.0, 0.0, 0.0), width=BOX_SIZE[1]))

    assert outcome.reason == "collision_on_approach"
    assert outcome.object_name == "box"


def test_far_away_and_under_the_table_are_out_of_reach(box_sim):
    assert box_sim.execute(grasp([1.2, 0.6, 0.7])).reason == "out_of_reach"
    assert box_sim.execute(grasp([*BOX_XY, TABLE_HEIGHT - 0.2])).reason == "out_of_reach"


def lifted_with(description: SceneDescription, pose: GraspPose = CENTRED, **changes):
    """The outcome of ``pose`` with some gripper or simulation parameters changed."""
    gripper = {k: v for k, v in changes.items() if k in GripperParams.model_fields}
    simulation = {k: v for k, v in changes.items() if k in SimulationParams.model_fields}
    assert len(gripper) + len(simulation) == len(changes), f"unknown parameter in {changes}"
    params = GraspSimParams(gripper=GripperParams(**gripper), simulation=SimulationParams(**simulation))
    with GraspSimulator.from_scene_description(description, params) as simulator:
        return simulator.execute(pose)


def test_a_five_centimetre_lift_is_a_failure_and_twelve_a_success(box_description):
    """Success means the object rose at least success_height (10 cm), held by both fingers."""
    low = lifted_with(box_description, lift_height=0.05)
    high = lifted_with(box_description, lift_height=0.12)

    assert (low.success, low.reason, low.object_name) == (False, "slipped_during_lift", "box")
    assert low.lift_height == pytest.approx(0.05, abs=0.003)
    assert low.detail == "only 5.0 cm up"
    assert (high.success, high.reason, high.detail) == (True, "lifted", "lifted 12.0 cm")
    assert high.lift_height == pytest.approx(0.12, abs=0.003)


def test_the_success_height_comes_from_the_parameters(box_description):
    outcome = lifted_with(box_description, success_height=0.16)  # the hand lifts 15 cm

    assert (outcome.success, outcome.reason, outcome.detail) == (False, "slipped_during_lift", "only 15.0 cm up")
    assert outcome.lift_height == pytest.approx(0.15, abs=0.003)


def test_a_hand_too_weak_to_rise_does_not_lift(box_description):
    # An arm force below the hand's weight (~1 kg): the fingers hold the box but nothing rises.
    outcome = lifted_with(box_description, arm_force=8.0)

    assert (outcome.success, outcome.reason, outcome.detail) == (False, "slipped_during_lift", "only 0.0 cm up")
    assert abs(outcome.lift_height) < 0.002


def test_a_grip_too_weak_for_a_fast_lift_loses_the_box_on_the_way_up(box_description):
    # 1.6 N of squeeze holds the 0.1 kg box at rest, but not when the hand jerks up at 2 m/s.
    outcome = lifted_with(box_description, closing_force=1.6, lift_speed=2.0)

    assert (outcome.success, outcome.reason, outcome.object_name) == (False, "slipped_during_lift", "box")
    assert outcome.detail == "lost contact during the lift, 5.7 cm up"
    assert outcome.lift_height == pytest.approx(0.057, abs=0.001)
    assert outcome.final_opening == pytest.approx(0.0261, abs=0.001)  # closing past where the box was
    # Stopped when the loss was seen (contacts are checked every 25 ms), not after the lift and hold.
    assert outcome.sim_time_s == pytest.approx(0.125, abs=1e-9)


def test_a_box_dropped_after_a_jerk_up_is_lost_while_held(box_description):
    # The 5 cm lift at 5 m/s takes 3 steps, less than one contact check: the loss shows in the hold.
    outcome = lifted_with(box_description, closing_force=1.0, lift_height=0.05, lift_speed=5.0)

    assert (outcome.success, outcome.reason, outcome.object_name) == (False, "slipped_during_lift", "box")
    assert outcome.detail == "lost contact while held, 1.4 cm up"
    assert outcome.lift_height == pytest.approx(0.014, abs=0.001)
    assert outcome.final_opening == pytest.approx(0.0256, abs=0.001)
    assert outcome.sim_time_s == pytest.approx(0.1125, abs=1e-9)  # the first check of the hold


def test_a_box_lost_after_the_last_check_of_a_lift_without_hold_is_reported_untouched(box_description):
    # No hold: the 12 cm lift at 2 m/s takes 15 steps, contacts checked at the 6th and 12th; the box goes in the last 3.
    outcome = lifted_with(box_description, closing_force=1.6, lift_height=0.12, lift_speed=2.0, hold_time=0.0)

    assert (outcome.success, outcome.reason, outcome.object_name) == (False, "slipped_during_lift", "box")
    assert outcome.detail == "touched by 0 of 2 fingers at the end, 4.4 cm up"
    assert outcome.lift_height == pytest.approx(0.0445, abs=0.001)
    assert outcome.sim_time_s == pytest.approx(0.1125, abs=1e-9)  # closing takes 12 steps, the lift 15


def test_lift_and_hold_take_the_simulated_time_their_parameters_say(box_description):
    default = lifted_with(box_description)  # lift 0.15 m at 0.3 m/s, hold 1 s
    longer_lift = lifted_with(box_description, lift_height=0.30)
    shorter_hold = lifted_with(box_description, hold_time=0.51)  # 122.4 steps: the last check comes early

    assert all(o.reason == "lifted" for o in (default, longer_lift, shorter_hold))
    assert default.sim_time_s == pytest.approx(0.1 + 0.15 / 0.3 + 1.0, abs=1e-9)  # closing on this box takes 0.1 s
    assert longer_lift.lift_height == pytest.approx(0.30, abs=0.003)
    assert longer_lift.sim_time_s - default.sim_time_s == pytest.approx(0.15 / 0.3, abs=1e-9)
    assert default.sim_time_s - shorter_hold.sim_time_s == pytest.approx((240 - 123) / 240, abs=1e-9)
    assert default.final_opening == pytest.approx(BOX_SIZE[1], abs=0.003)  # still closed on the box


def test_a_lift_shorter_than_one_time_step_takes_one_step(box_description):
    outcome = lifted_with(box_description, lift_height=0.001)  # 0.8 of a 1/240 s step at 0.3 m/s

    assert (outcome.success, outcome.detail) == (False, "only 0.1 cm up")
    assert outcome.sim_time_s == pytest.approx(0.1 + 1 / 240 + 1.0, abs=1e-9)


def test_every_grasp_starts_from_the_same_state(box_sim):
    first = box_sim.execute(CENTRED)
    box_sim.execute(grasp([BOX_XY[0] + 0.012, BOX_XY[1], BOX_TOP - 0.03], closing_axis=(0.3, 1.0, 0.0), width=0.05))
    again = box_sim.execute(CENTRED)

    assert (again.reason, again.sim_time_s, again.lift_height, again.final_opening) == (
        first.reason,
        first.sim_time_s,
        first.lift_height,
        first.final_opening,
    )


def test_removed_object_is_gone_from_the_world(box_description):
    with GraspSimulator.from_scene_description(box_description) as simulator:
        simulator.remove_object("box")
        assert simulator.object_names == ()
        assert simulator.execute(CENTRED).reason == "closed_on_nothing"
        with pytest.raises(KeyError, match="box"):
            simulator.remove_object("box")


def test_sync_scene_removes_what_left_and_rebuilds_what_moved(box_description):
    with GraspSimulator.from_scene_description(box_description) as simulator:
        assert simulator.sync_scene(box_description) == "unchanged"
        moved_box = box_description.objects[0].model_copy(update={"position": [0.6, 0.05, TABLE_HEIGHT + 0.04]})
        assert simulator.sync_scene(box_description.model_copy(update={"objects": [moved_box]})) == "rebuilt"
        assert simulator.sync_scene(box_description.model_copy(update={"objects": []})) == "removed"
        assert simulator.object_names == ()


def test_removing_a_lifted_object_keeps_the_others_start_state(box_description):
    """After a lift, the world without that object must be the described one, not the one the
    grasp left behind (hand in the air, neighbours nudged)."""
    box = box_description.objects[0]
    shift = np.array([0.0, 0.15, 0.0])
    neighbour = box.model_copy(update={
        "name": "neighbour", "position": (np.array(box.position) + shift).tolist(),
        "aabb_min": (np.array(box.aabb_min) + shift).tolist(), "aabb_max": (np.array(box.aabb_max) + shift).tolist(),
    })
    both = box_description.model_copy(update={"objects": [box, neighbour]})
    only_neighbour = box_description.model_copy(update={"objects": [neighbour]})
    on_neighbour = grasp([BOX_XY[0], BOX_XY[1] + 0.15, BOX_TOP - 0.02])
    with GraspSimulator.from_scene_description(both) as simulator, \
            GraspSimulator.from_scene_description(only_neighbour) as fresh:
        before = simulator.start_position("neighbour")
        assert simulator.execute(CENTRED).success
        assert simulator.sync_scene(only_neighbour) == "removed"
        assert np.allclose(simulator.start_position("neighbour"), before, atol=1e-6)
        assert simulator.execute(on_neighbour).reason == fresh.execute(on_neighbour).reason == "lifted"


def test_segments_world_lifts_a_box_from_its_hull():
    box = Box(center_xy=BOX_XY, size=BOX_SIZE)
    frame, foreground, segmentation = segment_scene([box])
    inputs = DetectionInput(frame, foreground, segmentation, GripperLimits())
    (pose,) = PcaDetector(PcaParams()).detect(inputs)

    with GraspSimulator.from_segments(segmentation.segments, segmentation.table) as simulator:
        assert simulator.object_names == ("segment_0",)
        outcome = simulator.execute(pose)

    assert outcome.world == "segments"
    assert outcome.reason == "lifted", outcome.detail
    assert outcome.object_name == "segment_0"


# -- the real pipeline on a rendered tabletop ------------------------------------------


def pipeline(executor_params: dict | None = None) -> Pipeline:
    config = yaml.safe_load(DEFAULT_CONFIG.read_text())
    config["executor"] = "pybullet"
    config.setdefault("params", {}).setdefault("executor", {})["pybullet"] = executor_params or {}
    return Pipeline.build(resolve(DaemonConfig.model_validate(config), registered_stages(make_plugin_manager()), "test"))


def frame_of(rendering, frame_id: int, description: SceneDescription | None, background: bool = False) -> Frame:
    """The frame sim-camera would send for this rendering, as the daemon decodes it."""
    return decode_frame(frame_payload(rendering, frame_id, frame_id, "32FC1", background, description))


@pytest.fixture(scope="module")
def tabletop():
    """Two tuning objects (random_urdfs 000-399 only) on the table."""
    with TabletopScene(SceneSpec.from_object_spec("random:0-399", 2, seed=5, camera=SMALL_CAMERA)) as scene:
        yield scene


def perceive(pipe: Pipeline, scene: TabletopScene, frames: int = 1):
    for frame_id in range(2):
        pipe.perceive(frame_of(scene.render_background(), frame_id, None, background=True))
    return [pipe.perceive(frame_of(scene.render(), 2 + index, scene.scene_description())) for index in range(frames)]


def test_pca_grasp_on_a_random_urdf_is_executed_with_a_reason(tabletop):
    pipe = pipeline()
    try:
        (perceived,) = perceive(pipe, tabletop)
    finally:
        pipe.close()
    assert perceived.message.poses, "pca found no grasp"
    best = perceived.message.poses[0]

    with GraspSimulator.from_scene_description(perceived.frame.header.scene) as simulator:
        outcome = simulator.execute(best)

    # Scene seed 5 holds random_urdfs 052 and 309; pca's best grasp picks up 309.
    assert tabletop.object_names == ("random_urdfs/052", "random_urdfs/309")
    assert (outcome.success, outcome.reason, outcome.object_name) == (True, "lifted", "random_urdfs/309"), outcome.detail
    assert outcome.world == "scene_description"
    assert outcome.lift_height >= 0.10


def test_executor_returns_results_for_a_described_frame_and_follows_the_scene():
    pipe = pipeline({"max_attempts_per_frame": 1})
    tabletop = TabletopScene(SceneSpec.from_object_spec("random:0-399", 2, seed=5, camera=SMALL_CAMERA))
    try:
        first, second = perceive(pipe, tabletop, frames=2)
        executed = pipe.execute(first)
        simulator = pipe.executor.simulator
        state = simulator._state_id
        again = pipe.execute(second)  # the same description: the world is kept
        assert simulator._state_id == state

        tabletop.remove_object(tabletop.object_names[0])
        third = pipe.perceive(frame_of(tabletop.render(), 10, tabletop.scene_description()))
        pipe.execute(third)
        assert set(simulator.object_names) == set(tabletop.object_names)
    finally:
        pipe.close()
        tabletop.close()

    (result,) = executed.executions
    assert result.pose == first.message.poses[0]
    assert (result.success, result.reason, result.object_name) == (True, "lifted", "random_urdfs/309")
    assert result.executor == "pybullet" and result.world == "scene_description"
    assert result.sim_time_s > 1.0  # closing, a 0.5 s lift and a 1 s hold
    (repeat,) = again.executions
    assert (repeat.success, repeat.object_name) == (True, "random_urdfs/309")  # the same world, the same grasp


def test_executor_builds_a_segments_world_without_a_description(tabletop):
    pipe = pipeline({"world": "auto", "max_attempts_per_frame": 2})
    try:
        for frame_id in range(2):
            pipe.perceive(frame_of(tabletop.render_background(), frame_id, None, background=True))
        perceived = pipe.perceive(frame_of(tabletop.render(), 2, None))
        executed = pipe.execute(perceived)
    finally:
        pipe.close()

    # The best pose lifts its object (segment_0's hull), so the second attempt is never made.
    (result,) = executed.executions
    assert (result.success, result.reason, result.object_name, result.world) == (True, "lifted", "segment_0", "segments")
    assert result.pose == perceived.message.poses[0]
