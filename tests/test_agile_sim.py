"""Detector agile in the simulator: a standing cylinder is grasped from the side and lifted."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from grasp_daemon.config import DaemonConfig, resolve
from grasp_daemon.pipeline import Pipeline
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.camera import frame_payload
from grasp_daemon.sim.gripper import GraspSimulator
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene

AGILE_CONFIG = Path(__file__).resolve().parents[1] / "config" / "agile.yaml"
RADIUS, HEIGHT = 0.025, 0.16  # a bottle-sized cylinder: 5 cm across, 16 cm tall
CYLINDER_URDF = f"""<?xml version="1.0"?>
<robot name="cylinder">
  <link name="cylinder">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><mass value="0.2"/><inertia ixx="5e-4" ixy="0" ixz="0" iyy="5e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><cylinder radius="{RADIUS}" length="{HEIGHT}"/></geometry></visual>
    <collision><geometry><cylinder radius="{RADIUS}" length="{HEIGHT}"/></geometry></collision>
  </link>
</robot>
"""
SIDE_TILT_DEG = 60  # an approach at least this far from straight down is a side grasp
LEVEL_CLOSING_DEG = 5  # and one closing within this of horizontal closes across a standing cylinder


def frame_of(rendering, frame_id: int, scene: TabletopScene | None, background: bool = False):
    description = scene.scene_description() if scene is not None else None
    return decode_frame(frame_payload(rendering, frame_id, frame_id, "32FC1", background, description))


@pytest.fixture(scope="module")
def standing_cylinder_grasps(tmp_path_factory):
    urdf = tmp_path_factory.mktemp("cylinder") / "cylinder.urdf"
    urdf.write_text(CYLINDER_URDF)
    config = yaml.safe_load(AGILE_CONFIG.read_text())
    pipe = Pipeline.build(resolve(DaemonConfig.model_validate(config), registered_stages(make_plugin_manager()), "test"))
    spec = SceneSpec(seed=3, objects=(str(urdf),), global_scaling=1.0, camera=CameraSpec(width=320, height=240))
    try:
        with TabletopScene(spec) as scene:
            for frame_id in range(2):
                pipe.perceive(frame_of(scene.render_background(), frame_id, None, background=True))
            perceived = pipe.perceive(frame_of(scene.render(), 2, scene))
    finally:
        pipe.close()
    return perceived


def test_a_side_grasp_on_a_standing_cylinder_lifts_it(standing_cylinder_grasps):
    perceived = standing_cylinder_grasps
    description = perceived.frame.header.scene  # ground truth, for the simulator only
    (cylinder,) = description.objects
    assert cylinder.aabb_max[2] - cylinder.aabb_min[2] == pytest.approx(HEIGHT, abs=0.01)  # it stands
    tilts = [np.degrees(np.arccos(-pose.approach[2])) for pose in perceived.message.poses]
    # From the side and closing level: such a hand meets the cylinder across its diameter.
    side = [pose for pose, tilt in zip(perceived.message.poses, tilts)
            if tilt >= SIDE_TILT_DEG and abs(pose.closing_axis[2]) <= np.sin(np.radians(LEVEL_CLOSING_DEG))]
    assert side, f"no side grasp among approaches tilted {np.round(tilts)} deg"

    with GraspSimulator.from_scene_description(description) as simulator:
        outcome = simulator.execute(side[0])
    assert outcome.success, outcome.detail
    assert outcome.object_name == cylinder.name
    # It closed on the cylinder's diameter, from the side: the fingers at the side of the axis.
    assert outcome.final_opening == pytest.approx(2 * RADIUS, abs=0.006)
