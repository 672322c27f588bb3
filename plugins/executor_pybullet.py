"""Executor ``pybullet``: execute the best grasp(s) with a simulated Panda hand (``grasp_daemon.sim.gripper``).

The world is the frame's scene description when it has one (sim-camera
frames: ground truth), otherwise one built from the segments: convex hulls
extruded down to the segmentation's table plane.  A described world is kept while the description stays the same and
updated when objects leave it (a lifted object); a segments world is built per
frame.  Each frame executes the best pose, or up to ``max_attempts_per_frame``
poses in order, stopping at the first success; every attempt starts from the
same state of the world, so a failed attempt does not disturb the next.

With ``bins`` (config/sorting.yaml), a lifted object is carried to the bin that takes its pose's
``object_class`` (the classifier stage's label) and released; ``ExecutionResult.placed_in`` names
the bin it landed in.  A pose without a class, or of a class no bin takes, is only lifted.
"""

from __future__ import annotations

import logging
from typing import Literal

from pydantic import Field, field_validator

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.sim.gripper import BinSpec, GraspSimParams, GraspSimulator, GripperParams, SimulationParams, check_bins
from grasp_daemon.stages import ExecutionInput, Executor, StageParams, StageSpec
from grasp_daemon.types import ExecutionResult

log = logging.getLogger(__name__)


class PybulletParams(StageParams):
    gripper: GripperParams = GripperParams()
    simulation: SimulationParams = SimulationParams()
    max_attempts_per_frame: int = Field(
        default=1, ge=1, le=100, description="poses tried per frame, best first, until one succeeds"
    )
    world: Literal["auto", "scene_description", "segments"] = Field(
        default="auto", description="auto: the frame's scene description when it has one, else the segments"
    )
    bins: tuple[BinSpec, ...] = Field(
        default=(), description="after a lift the object is carried to the bin taking the pose's object_class and released"
    )

    @field_validator("bins")
    @classmethod
    def _bins(cls, value: tuple[BinSpec, ...]) -> tuple[BinSpec, ...]:
        return check_bins(value)

    def sim_params(self) -> GraspSimParams:
        return GraspSimParams(gripper=self.gripper, simulation=self.simulation, bins=self.bins)


class PybulletExecutor(Executor):
    def __init__(self, params: PybulletParams):
        self.params = params
        self._simulator: GraspSimulator | None = None
        self._failed: set[tuple] = set()  # grasp keys that failed in the current world

    @property
    def simulator(self) -> GraspSimulator:
        if self._simulator is None:
            self._simulator = GraspSimulator(self.params.sim_params())
        return self._simulator

    def execute(self, inputs: ExecutionInput) -> list[ExecutionResult]:
        if not inputs.poses or not self._load_world(inputs):
            return []
        # Every attempt starts from the same world state, so a grasp that failed fails again:
        # like a robot, try the next-best grasp instead of repeating one that failed.
        untried = [pose for pose in inputs.poses if pose.grasp_key() not in self._failed]
        results = []
        for pose in untried[: self.params.max_attempts_per_frame]:
            outcome = self.simulator.execute(pose)
            log.debug("frame %d: %s %s (%s)", inputs.frame.frame_id, outcome.reason, outcome.object_name, outcome.detail)
            results.append(outcome.execution_result(pose, executor="pybullet"))
            if outcome.success:
                break
            self._failed.add(pose.grasp_key())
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
            if self.simulator.sync_scene(description) == "rebuilt":
                self._failed.clear()  # another scene: earlier failures say nothing about it
            return True
        if inputs.table is None:
            log.warning("frame %d: the segmentation found no table, nothing executed", inputs.frame.frame_id)
            return False
        self.simulator.load_segments(inputs.segments, inputs.table)
        self._failed.clear()  # a new world every frame
        return True

    def close(self) -> None:
        if self._simulator is not None:
            self._simulator.close()
            self._simulator = None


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
