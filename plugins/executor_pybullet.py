"""Executor ``pybullet``: execute the best grasp(s) with a simulated Panda hand (``grasp_daemon.sim.gripper``).

The world is the frame's scene description when it has one (sim-camera
frames: ground truth), otherwise one built from the segments: convex hulls
extruded down to the table, which is fitted to the frame's points outside the
segments.  A described world is kept while the description stays the same and
updated when objects leave it (a lifted object); a segments world is built per
frame.  Each frame executes the best pose, or up to ``max_attempts_per_frame``
poses in order, stopping at the first success; every attempt starts from the
same state of the world, so a failed attempt does not disturb the next.
"""

from __future__ import annotations

import logging
from typing import Literal

import numpy as np
from pydantic import Field

from grasp_daemon.geometry import backproject, transform_points
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.sim.gripper import GraspSimParams, GraspSimulator, GripperParams, SimulationParams
from grasp_daemon.stages import ExecutionInput, Executor, StageParams, StageSpec
from grasp_daemon.types import ExecutionResult, Frame, Segment, TablePlane

log = logging.getLogger(__name__)

_TABLE_BIN = 0.005  # m: histogram bin of the table height fit
_TABLE_BAND = 0.01  # m: points this close to the fitted height refine it


class PybulletParams(StageParams):
    gripper: GripperParams = GripperParams()
    simulation: SimulationParams = SimulationParams()
    max_attempts_per_frame: int = Field(
        default=1, ge=1, le=100, description="poses tried per frame, best first, until one succeeds"
    )
    world: Literal["auto", "scene_description", "segments"] = Field(
        default="auto", description="auto: the frame's scene description when it has one, else the segments"
    )

    def sim_params(self) -> GraspSimParams:
        return GraspSimParams(gripper=self.gripper, simulation=self.simulation)


class PybulletExecutor(Executor):
    def __init__(self, params: PybulletParams):
        self.params = params
        self._simulator: GraspSimulator | None = None

    @property
    def simulator(self) -> GraspSimulator:
        if self._simulator is None:
            self._simulator = GraspSimulator(self.params.sim_params())
        return self._simulator

    def execute(self, inputs: ExecutionInput) -> list[ExecutionResult]:
        if not inputs.poses:
            return []
        if not self._load_world(inputs):
            return []
        results = []
        for pose in inputs.poses[: self.params.max_attempts_per_frame]:
            outcome = self.simulator.execute(pose)
            log.debug("frame %d: %s %s (%s)", inputs.frame.frame_id, outcome.reason, outcome.object_name, outcome.detail)
            results.append(outcome.execution_result(pose, executor="pybullet"))
            if outcome.success:
                break
        return results

    def _load_world(self, inputs: ExecutionInput) -> bool:
        """Make the simulator's world this frame's; False when there is nothing to build one from."""
        description = inputs.frame.header.scene
        world = self.params.world
        if world == "auto":
            world = "scene_description" if description is not None else "segments"
        if world == "scene_description":
            if description is None:
                raise ValueError("world is 'scene_description' but the frame carries no scene description")
            self.simulator.sync_scene(description)
            return True
        table = getattr(inputs, "table", None) or fit_table_plane(inputs.frame, inputs.segments)
        if table is None:
            log.warning("frame %d: no table found, nothing executed", inputs.frame.frame_id)
            return False
        self.simulator.load_segments(inputs.segments, table)
        return True

    def close(self) -> None:
        if self._simulator is not None:
            self._simulator.close()
            self._simulator = None


def fit_table_plane(frame: Frame, segments: tuple[Segment, ...]) -> TablePlane | None:
    """A horizontal table under the segments, from the frame's points outside them.

    The executor's input has no table plane, so it is fitted again: the most
    common height (5 mm bins) among the points no lower than 0.3 m under the
    segments' lowest point and not above it, refined by the median of the points
    within 1 cm.  Its hull spans those points' xy extent.
    """
    if not segments:
        return None
    mask = np.zeros(frame.depth.shape, dtype=bool)
    for segment in segments:
        mask |= segment.mask
    points, _ = backproject(frame.depth, frame.header.intrinsics, ~mask)
    if len(points) == 0:
        return None
    points = transform_points(frame.camera_to_base, points)
    lowest = min(float(segment.points[:, 2].min()) for segment in segments)
    below = points[(points[:, 2] <= lowest) & (points[:, 2] >= lowest - 0.3)]
    if len(below) < 10:
        return None
    edges = np.arange(lowest - 0.3, lowest + _TABLE_BIN, _TABLE_BIN)
    counts, edges = np.histogram(below[:, 2], bins=edges)
    guess = edges[int(np.argmax(counts))] + _TABLE_BIN / 2
    band = below[np.abs(below[:, 2] - guess) < _TABLE_BAND]
    height = float(np.median(band[:, 2]))
    low, high = band[:, :2].min(axis=0), band[:, :2].max(axis=0)
    hull = np.array([[low[0], low[1]], [high[0], low[1]], [high[0], high[1]], [low[0], high[1]]])
    return TablePlane(normal=np.array([0.0, 0.0, 1.0]), offset=-height, hull=hull)


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="executor",
            name="pybullet",
            params=PybulletParams,
            factory=PybulletExecutor,
            summary="executes the best grasp with a simulated Panda hand in PyBullet and reports whether it lifted",
        )
    ]
