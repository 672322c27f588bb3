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
from grasp_daemon.sim.gripper import GraspSimulator
from grasp_daemon.sim.scene import TABLE_HEIGHT, CameraSpec, SceneSpec, TabletopScene
from grasp_daemon.types import (
    DetectionInput,
    ExecutionResult,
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

    assert outcome.reason in {"lifted", "collision_on_approach", "closed_on_nothing", "slipped_during_lift"}
    assert outcome.world == "scene_description"
    if outcome.reason != "collision_on_approach":
        assert outcome.object_name in tabletop.object_names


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

    for result in (*executed.executions, *again.executions):
        assert isinstance(result, ExecutionResult)
        assert result.executor == "pybullet" and result.world == "scene_description"
        assert result.sim_time_s >= 0 and result.wall_time_s > 0
    assert len(executed.executions) == 1
    assert executed.executions[0].pose == first.message.poses[0]
    assert executed.executions[0].reason == again.executions[0].reason


def test_executor_builds_a_segments_world_without_a_description(tabletop):
    pipe = pipeline({"world": "auto", "max_attempts_per_frame": 2})
    try:
        for frame_id in range(2):
            pipe.perceive(frame_of(tabletop.render_background(), frame_id, None, background=True))
        perceived = pipe.perceive(frame_of(tabletop.render(), 2, None))
        executed = pipe.execute(perceived)
    finally:
        pipe.close()

    assert 1 <= len(executed.executions) <= 2
    assert all(result.world == "segments" for result in executed.executions)
    assert all(not result.success for result in executed.executions[:-1])  # stops at the first success
