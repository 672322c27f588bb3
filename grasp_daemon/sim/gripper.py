"""A simulated parallel-jaw gripper: does a grasp pose lift the object?

The hand is a free-floating Franka Panda hand.  The palm is the Panda hand's
collision mesh from pybullet_data (``franka_panda/meshes/collision/hand.obj``,
used as its convex hull), so the palm hits neighbours and the table where the
real one would; the fingers are boxes the size of the Panda's finger pads on
two prismatic joints, coupled by a gear constraint as the Panda's fingers are
coupled by their mechanism, and closed by position motors whose force is
bounded (the squeeze force).  A fixed constraint with a bounded force
(``arm_force``) moves the hand, standing in for an arm whose kinematics are not
simulated: only the hand touches the world, so a grasp fails for what the hand
does, not for an arm's inverse kinematics, and one grasp is a few hundred steps
of a three-link body.

One grasp (:meth:`GraspSimulator.execute`):

1. ``out_of_reach`` when the grasp point is farther than ``max_reach`` from the
   robot base (the world origin) or deeper than ``below_table_limit`` under
   the table top.
2. The hand, opened to the pose's width (plus ``opening_margin``, at most
   ``max_opening``), is placed at the pre-grasp point ``pregrasp_distance``
   back along the approach and swept to the pose in ``approach_step`` steps,
   kinematically: any penetration of the palm or a finger into the table or an
   object on the way, or at the pose, is ``collision_on_approach`` (nothing is
   pushed aside; the sweep takes no simulated time).
3. From there on it is dynamics: the fingers close with the bounded force until
   they stall.  If no object then touches both fingers, ``closed_on_nothing``.
4. The hand lifts ``lift_height`` straight up and holds ``hold_time`` of
   simulated time.  Success (``lifted``) when the grasped object ends at least
   ``success_height`` above where it started and still touches both fingers;
   otherwise ``slipped_during_lift`` (also as soon as no finger touches it).

5. For a described world, ``GraspOutcome.world_after`` is the world as the grasp
   left it once it rests (the hand gone, a lifted object carried away, pushed or
   toppled objects where they came to rest, objects knocked off the table gone):
   the camera's next scene, so a grasp has consequences.

Every grasp starts from the same saved state of the world (``saveState`` /
``restoreState``, plus dropping PyBullet's contact caches: see ``_restore``),
so grasps do not disturb one another and the same pose gives the same outcome
whatever was executed before.  Each simulator owns a PyBullet DIRECT client and
names it on every call; several simulators can live in one process.

The world is either the ground truth of a :class:`~grasp_daemon.types.SceneDescription`
(the table and the same URDFs at the same poses, loaded by the helpers of
``grasp_daemon.sim.scene``) or one built from segments: each segment's convex
hull, extruded down to the table plane, standing on a box whose top is that plane.

Physics settings: 240 Hz with up to 400 solver iterations (Bullet stops early
once the residual is below 1e-5).  Outcomes on random_urdfs 000-399 agree with
960 Hz on ~96 % of sampled grasps; fewer iterations let the finger gear slip, so
that a finger blocked by the object no longer stops the other one.

Conventions are the grasp pose's (``grasp_daemon.types``): gripper z = approach,
x = closing axis, the position is the centre between the fingertips.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pybullet
from pydantic import BaseModel, ConfigDict, Field, field_validator
from scipy.spatial import ConvexHull, QhullError

from grasp_daemon.geometry import gripper_rotation, perpendicular_basis, quaternion_from_matrix, unit
from grasp_daemon.sim.client import GRAVITY, PybulletClient
from grasp_daemon.sim.scene import (
    PYBULLET_DATA,
    TABLE_CENTER_XY,
    TABLE_HALF_EXTENT_XY,
    TABLE_HEIGHT,
    load_scene_objects,
    load_table,
    urdf_frame_pose,
)
from grasp_daemon.types import (
    ExecutionReason,
    ExecutionResult,
    GraspPose,
    SceneDescription,
    SceneObject,
    Segment,
    TablePlane,
)

World = Literal["scene_description", "segments"]

PANDA_HAND_MESH = PYBULLET_DATA / "franka_panda" / "meshes" / "collision" / "hand.obj"
PANDA_HAND_MASS = 0.81  # kg, panda.urdf
# The hand mesh's fingers open along its y axis; ours along x (the closing axis): turn it -90° about z.
_PANDA_MESH_ORIENTATION = (0.0, 0.0, -math.sqrt(0.5), math.sqrt(0.5))
PANDA_PALM_Z = 0.066  # m, the finger side of hand.obj (its largest z) in the hand frame

_PARK_POSITION = (0.0, 0.0, 3.0)  # where the hand waits between grasps, far from everything
_LEFT, _RIGHT = 0, 1  # finger link indices
_FINGER_LINKS = (_LEFT, _RIGHT)
_CHECK_INTERVAL = 0.025  # s of simulated time between checks of the fingers while closing and lifting
_STALLED_OPENING_CHANGE = 2e-4  # m per check: the fingers have stopped
_SHUT = 1e-4  # m: an opening this small is fully closed
_GEAR_ERP = 0.5
_GEAR_FORCE_FACTOR = 20.0
_TABLE_NAME = "table"
_CARRIED_AWAY = (5.0, 5.0, 3.0)  # where a lifted object goes while the rest settle after the grasp
_AFTER_SETTLE_STEPS = 360  # at most 1.5 s of simulated time for the world to rest after a grasp
_REST_CHECK_STEPS = 12
_REST_SPEED = 5e-3  # m/s and rad/s together
_CARRY_CLEARANCE = 0.03  # m the carried object's bottom keeps above the tallest thing on the table (and bin rims)
_RELEASE_GAP = 0.02  # m between the carried object's bottom and the bin's rim when it is let go
_RELEASE_TIME = 0.75  # s of simulated time for a released object to fall in and come to rest
_DYNAMIC_FILTER = (1, -1)  # Bullet's collision filter group and mask of dynamic bodies (DefaultFilter, AllFilter)


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GripperParams(_Params):
    """The hand.  Defaults are the Franka Panda hand's: 8 cm stroke, 70 N continuous force."""

    max_opening: float = Field(default=0.08, gt=0, le=0.3, description="largest distance between the finger pads, m")
    finger_length: float = Field(
        default=0.046, gt=0.005, le=0.2, description="how far the fingertips reach past the palm, m (Panda: 0.046)"
    )
    finger_width: float = Field(default=0.021, gt=0.002, le=0.1, description="finger pad size across the closing axis, m")
    finger_thickness: float = Field(default=0.014, gt=0.002, le=0.05, description="finger size along the closing axis, m")
    finger_mass: float = Field(default=0.1, gt=0, description="kg, each")
    closing_force: float = Field(default=40.0, gt=0, le=500, description="squeeze force, N (Panda: 70 N continuous)")
    closing_speed: float = Field(default=0.1, gt=0, le=1.0, description="per finger, m/s")
    friction: float = Field(
        default=1.0, ge=0, description="finger pads' lateral friction (Bullet multiplies it by the object's)"
    )
    spinning_friction: float = Field(default=0.1, ge=0, description="finger pads' torsional friction")
    opening_margin: float = Field(
        default=0.0, ge=0, description="the hand opens to the pose's width plus this (at most max_opening), m"
    )
    arm_force: float = Field(
        default=50.0, gt=0, description="bound on the force that moves and holds the hand (it weighs ~1 kg), N"
    )


class SimulationParams(_Params):
    """The motion of one grasp and the physics settings."""

    pregrasp_distance: float = Field(default=0.10, ge=0, description="start this far back along the approach, m")
    approach_step: float = Field(default=0.005, gt=0, le=0.05, description="collision check spacing on the approach, m")
    collision_tolerance: float = Field(
        default=0.0002, ge=0, description="penetration the approach check ignores (numerical noise), m"
    )
    close_timeout: float = Field(default=0.6, gt=0, description="the fingers get this long to close, s")
    lift_height: float = Field(default=0.15, gt=0, description="m, straight up")
    lift_speed: float = Field(default=0.3, gt=0, description="m/s")
    hold_time: float = Field(default=1.0, ge=0, description="held in the air after the lift, s")
    success_height: float = Field(default=0.10, gt=0, description="the object must end this much higher, m")
    max_reach: float = Field(default=1.15, gt=0, description="farthest grasp point from the robot base (the origin), m")
    below_table_limit: float = Field(
        default=0.05, ge=0, description="grasp points deeper than this under the table top are out of reach, m"
    )
    time_step: float = Field(default=1.0 / 240.0, gt=0, le=0.02, description="s")
    solver_iterations: int = Field(
        default=400, ge=1, le=2000, description="Bullet stops early once converged; fewer let the finger gear slip"
    )
    solver_residual_threshold: float = Field(default=1e-5, gt=0, description="Bullet's early-exit residual")
    settle_time: float = Field(default=0.1, ge=0, description="the world is simulated this long before it is saved, s")
    segment_density: float = Field(default=250.0, gt=0, description="kg/m³ of objects built from segments")
    segment_friction: float = Field(default=1.0, ge=0, description="lateral friction of objects built from segments")


class BinSpec(_Params):
    """A bin beside the table: an open box standing on the table top; objects of its classes go in it."""

    name: str = Field(min_length=1, description="what ExecutionResult.placed_in says")
    position: tuple[float, float] = Field(description="centre of the bin's floor, base frame x, y, m")
    size: tuple[float, float, float] = Field(default=(0.2, 0.2, 0.08), description="inside length (x), width (y), wall height, m")
    classes: tuple[str, ...] = Field(min_length=1, description="object classes (grasp_daemon.sim.classes.OBJECT_CLASSES) it takes")

    @field_validator("size")
    @classmethod
    def _positive(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(0.02 <= v <= 1.0 for v in value):
            raise ValueError(f"every size must be within 0.02..1 m, got {value}")
        return value

    @field_validator("classes")
    @classmethod
    def _known(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        from grasp_daemon.sim.classes import OBJECT_CLASSES

        unknown = [name for name in value if name not in OBJECT_CLASSES]
        if unknown:
            raise ValueError(f"unknown object class {unknown[0]!r} (classes: {', '.join(OBJECT_CLASSES)})")
        return value

    def contains(self, centre, bottom: float, table_height: float) -> bool:
        """Whether an object (its centre of mass, the height of its lowest point) is in the bin: its centre
        within the walls and above the table, its bottom below the rim (a tall box may stand out of it)."""
        x, y, z = centre
        length, width, wall = self.size
        return bool(abs(x - self.position[0]) <= length / 2 and abs(y - self.position[1]) <= width / 2
                    and z > table_height and bottom < table_height + wall)


def check_bins(bins: tuple[BinSpec, ...]) -> tuple[BinSpec, ...]:
    """Bins with unique names, each class taken by one bin at most."""
    seen: dict[str, str] = {}
    names = [b.name for b in bins]
    if len(set(names)) != len(names):
        raise ValueError(f"bin names must be unique, got {names}")
    for bin_spec in bins:
        for name in bin_spec.classes:
            if name in seen:
                raise ValueError(f"class {name!r} is taken by both bin {seen[name]!r} and bin {bin_spec.name!r}")
            seen[name] = bin_spec.name
    return bins


class GraspSimParams(_Params):
    gripper: GripperParams = GripperParams()
    simulation: SimulationParams = SimulationParams()
    bins: tuple[BinSpec, ...] = Field(
        default=(), description="after a lift, the object goes to the bin that takes the pose's object_class (none: it is only lifted)"
    )

    @field_validator("bins")
    @classmethod
    def _one_bin_per_class(cls, value: tuple[BinSpec, ...]) -> tuple[BinSpec, ...]:
        return check_bins(value)

    def bin_for(self, object_class: str | None) -> BinSpec | None:
        return next((b for b in self.bins if object_class in b.classes), None)


@dataclass(frozen=True)
class GraspOutcome:
    """What one simulated grasp did."""

    success: bool
    reason: ExecutionReason
    object_name: str | None  # the object grasped (or hit on the approach); None for nothing or the table
    world: World
    sim_time_s: float  # simulated seconds of dynamics (the kinematic approach takes none)
    wall_time_s: float
    cpu_time_s: float  # time.process_time of this call
    lift_height: float | None = None  # how far the grasped object rose, m
    final_opening: float | None = None  # distance between the finger pads at the end, m
    detail: str = ""
    world_after: SceneDescription | None = None  # a described world as the grasp left it (see execute)
    placed_in: str | None = None  # the bin the lifted object landed in (bins configured and one takes its class)

    def execution_result(self, pose: GraspPose, executor: str = "pybullet") -> ExecutionResult:
        return ExecutionResult(
            pose=pose,
            success=self.success,
            reason=self.reason,
            object_name=self.object_name,
            world=self.world,
            sim_time_s=self.sim_time_s,
            wall_time_s=self.wall_time_s,
            executor=executor,
            world_after=self.world_after,
            placed_in=self.placed_in,
        )


@dataclass(frozen=True)
class _WorldObject:
    name: str
    body_id: int
    urdf: str | None  # None for objects built from segments
    position: tuple[float, ...]  # as loaded (URDF frame for described objects)
    orientation: tuple[float, ...]
    scale: float


class GraspSimulator(PybulletClient):
    """A world to grasp in, with a hand.  Load a world, then ``execute`` poses::

        sim = GraspSimulator(params)             # or GraspSimulator.from_scene_description(...)
        sim.load_scene(description)              # or sim.load_segments(segments, table)
        outcome = sim.execute(pose)              # always from the world's saved start state
        sim.remove_object(outcome.object_name)   # after a success, as a robot would
        sim.close()                              # or use it as a context manager

    ``sync_scene`` follows a changing description cheaply (the executor uses it).
    """

    def __init__(self, params: GraspSimParams | None = None):
        super().__init__()
        self.params = params or GraspSimParams()
        self._objects: dict[str, _WorldObject] = {}
        self._world: World | None = None
        self._description: SceneDescription | None = None
        self._table_id = -1
        self._table_height = TABLE_HEIGHT
        self._state_id = -1
        self._hand = -1
        self._hold = -1
        self._gear = -1
        self._bin_ids = []

    # -- construction ------------------------------------------------------------------

    @classmethod
    def from_scene_description(cls, description: SceneDescription, params: GraspSimParams | None = None) -> "GraspSimulator":
        simulator = cls(params)
        try:
            simulator.load_scene(description)
        except BaseException:
            simulator.close()
            raise
        return simulator

    @classmethod
    def from_segments(
        cls, segments: tuple[Segment, ...] | list[Segment], table: TablePlane, params: GraspSimParams | None = None
    ) -> "GraspSimulator":
        simulator = cls(params)
        try:
            simulator.load_segments(segments, table)
        except BaseException:
            simulator.close()
            raise
        return simulator

    def _reset_world(self) -> None:
        if self._client < 0:
            raise RuntimeError("the grasp simulator is closed")
        self._call(pybullet.resetSimulation)
        sim = self.params.simulation
        self._call(pybullet.setGravity, 0.0, 0.0, GRAVITY)
        self._call(pybullet.setTimeStep, sim.time_step)
        self._call(
            pybullet.setPhysicsEngineParameter,
            numSolverIterations=sim.solver_iterations,
            solverResidualThreshold=sim.solver_residual_threshold,
            deterministicOverlappingPairs=1,
        )
        self._objects = {}
        self._description = None
        self._state_id = -1  # resetSimulation dropped the saved state, the hand and its constraints
        self._hand = self._hold = self._gear = -1
        self._bin_ids: list[int] = []

    def load_scene(self, description: SceneDescription) -> None:
        """The world of a scene description: its table and objects at their poses (ground truth)."""
        self._reset_world()
        self._table_id = load_table(self._client)
        self._table_height = description.table_height
        bodies = load_scene_objects(self._client, description)
        for obj in description.objects:
            self._objects[obj.name] = _WorldObject(
                obj.name, bodies[obj.name], obj.urdf, tuple(obj.position), tuple(obj.orientation), obj.scale
            )
        self._finish_world("scene_description")
        self._description = description

    def sync_scene(
        self, description: SceneDescription, tolerance: float = 0.002, angle_tolerance: float = 0.02
    ) -> Literal["unchanged", "removed", "rebuilt"]:
        """Bring the world in line with a newer description of the same scene, as cheaply as possible.

        Objects with the same URDF and scale that moved at most ``tolerance`` m and
        turned at most ``angle_tolerance`` rad are kept; objects that are gone are
        removed; anything else (a new or moved object, another table) rebuilds the world.
        """
        if self._world == "scene_description" and self._description is not None:
            if description == self._description:
                return "unchanged"
            wanted = {obj.name: obj for obj in description.objects}
            same_table = abs(description.table_height - self._table_height) < 1e-9
            kept = all(
                name in self._objects and self._unchanged(self._objects[name], obj, tolerance, angle_tolerance)
                for name, obj in wanted.items()
            )
            if same_table and kept:
                for name in [name for name in self._objects if name not in wanted]:
                    self.remove_object(name)  # from the saved start state, not where the last grasp left it
                self._description = description
                return "removed"
        self.load_scene(description)
        return "rebuilt"

    @staticmethod
    def _unchanged(loaded: _WorldObject, obj: SceneObject, tolerance: float, angle_tolerance: float) -> bool:
        if loaded.urdf != obj.urdf or loaded.scale != obj.scale:
            return False
        moved = np.linalg.norm(np.subtract(loaded.position, obj.position))
        turned = 2 * math.acos(min(1.0, abs(float(np.dot(loaded.orientation, obj.orientation)))))
        return bool(moved <= tolerance and turned <= angle_tolerance)

    def load_segments(self, segments: tuple[Segment, ...] | list[Segment], table: TablePlane) -> None:
        """A world built from perception: each segment's convex hull extruded to the table plane, on a table.

        Objects are named ``segment_<id>``.  Segments too small or flat for a hull are left out.
        """
        self._reset_world()
        normal = unit(table.normal)
        self._table_id = self._make_table_box(normal, table)
        hull_xy = np.asarray(table.hull, dtype=np.float64)
        centre_xy = hull_xy.mean(axis=0) if len(hull_xy) else np.zeros(2)
        self._table_height = table.z_at(centre_xy)
        sim = self.params.simulation
        for segment in segments:
            body = self._make_segment_body(segment, normal, table.offset, sim)
            if body is not None:
                name = f"segment_{segment.segment_id}"
                position, orientation = self._call(pybullet.getBasePositionAndOrientation, body)
                self._objects[name] = _WorldObject(name, body, None, tuple(position), tuple(orientation), 1.0)
        self._finish_world("segments")

    def _make_table_box(self, normal: np.ndarray, table: TablePlane) -> int:
        thickness = 0.05
        hull_xy = np.asarray(table.hull, dtype=np.float64)
        if len(hull_xy) >= 3:
            low, high = hull_xy.min(axis=0) - 0.1, hull_xy.max(axis=0) + 0.1
        else:
            low, high = np.array([-0.5, -1.0]), np.array([1.5, 1.0])
        centre_xy = (low + high) / 2
        half = [(high[0] - low[0]) / 2, (high[1] - low[1]) / 2, thickness / 2]
        top = np.array([centre_xy[0], centre_xy[1], table.z_at(centre_xy)])
        rotation = np.column_stack([*perpendicular_basis(normal), normal])
        shape = self._call(pybullet.createCollisionShape, pybullet.GEOM_BOX, halfExtents=half)
        centre = top - normal * thickness / 2
        return self._call(
            pybullet.createMultiBody,
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            basePosition=centre.tolist(),
            baseOrientation=quaternion_from_matrix(rotation).tolist(),
        )

    def _make_segment_body(self, segment: Segment, normal: np.ndarray, offset: float, sim: SimulationParams) -> int | None:
        points = np.asarray(segment.points, dtype=np.float64)
        if len(points) < 4:
            return None
        heights = points @ normal + offset
        points = points[heights > 0]
        if len(points) < 4:
            return None
        footprint = points - np.outer(points @ normal + offset, normal)  # dropped onto the plane
        try:
            hull = ConvexHull(np.vstack([points, footprint]))
        except QhullError:
            return None
        vertices = hull.points[hull.vertices]
        centre = vertices.mean(axis=0)
        shape = self._call(pybullet.createCollisionShape, pybullet.GEOM_MESH, vertices=(vertices - centre).tolist())
        if shape < 0:
            return None
        body = self._call(
            pybullet.createMultiBody,
            baseMass=max(hull.volume * sim.segment_density, 1e-3),
            baseCollisionShapeIndex=shape,
            basePosition=centre.tolist(),
        )
        self._call(pybullet.changeDynamics, body, -1, lateralFriction=sim.segment_friction)
        return body

    def _finish_world(self, world: World, settle: bool = True) -> None:
        """Add the hand (first time), let the world settle, and save it as every grasp's start."""
        self._world = world
        if self._hand < 0:
            self._make_hand()
        if not self._bin_ids:
            self._bin_ids = [self._make_bin(bin_spec) for bin_spec in self.params.bins]
        if settle:
            for _ in range(int(round(self.params.simulation.settle_time / self.params.simulation.time_step))):
                self._call(pybullet.stepSimulation)
        if self._state_id >= 0:
            self._call(pybullet.removeState, self._state_id)
        self._state_id = self._call(pybullet.saveState)
        self._start_positions = {
            name: np.asarray(self._call(pybullet.getBasePositionAndOrientation, obj.body_id)[0])
            for name, obj in self._objects.items()
        }

    def _make_bin(self, bin_spec: BinSpec) -> int:
        """A static open box on the table top: a floor and four walls, 1 cm thick."""
        length, width, wall = bin_spec.size
        thick = 0.01
        boxes = [  # (half extents, centre relative to the floor's centre on the table top)
            ((length / 2 + thick, width / 2 + thick, thick / 2), (0.0, 0.0, thick / 2)),
            ((thick / 2, width / 2 + thick, wall / 2), (length / 2 + thick / 2, 0.0, wall / 2)),
            ((thick / 2, width / 2 + thick, wall / 2), (-length / 2 - thick / 2, 0.0, wall / 2)),
            ((length / 2, thick / 2, wall / 2), (0.0, width / 2 + thick / 2, wall / 2)),
            ((length / 2, thick / 2, wall / 2), (0.0, -width / 2 - thick / 2, wall / 2)),
        ]
        shape = self._call(
            pybullet.createCollisionShapeArray,
            [pybullet.GEOM_BOX] * len(boxes),
            halfExtents=[list(half) for half, _ in boxes],
            collisionFramePositions=[list(centre) for _, centre in boxes],
        )
        return self._call(
            pybullet.createMultiBody,
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            basePosition=[bin_spec.position[0], bin_spec.position[1], self._table_height],
        )

    def _make_hand(self) -> None:
        gripper = self.params.gripper
        palm = self._call(
            pybullet.createCollisionShape,
            pybullet.GEOM_MESH,
            fileName=str(PANDA_HAND_MESH),
            collisionFrameOrientation=_PANDA_MESH_ORIENTATION,
        )
        half = [gripper.finger_thickness / 2, gripper.finger_width / 2, gripper.finger_length / 2]
        # Each finger's link frame sits on the palm, on the hand's axis; its pad (inner face) is
        # at the joint position along the closing axis, so the opening is the sum of the joints.
        left = self._call(
            pybullet.createCollisionShape,
            pybullet.GEOM_BOX,
            halfExtents=half,
            collisionFramePosition=[half[0], 0.0, half[2]],
        )
        right = self._call(
            pybullet.createCollisionShape,
            pybullet.GEOM_BOX,
            halfExtents=half,
            collisionFramePosition=[-half[0], 0.0, half[2]],
        )
        self._hand = self._call(
            pybullet.createMultiBody,
            baseMass=PANDA_HAND_MASS,
            baseCollisionShapeIndex=palm,
            basePosition=_PARK_POSITION,
            linkMasses=[gripper.finger_mass, gripper.finger_mass],
            linkCollisionShapeIndices=[left, right],
            linkVisualShapeIndices=[-1, -1],
            linkPositions=[[0.0, 0.0, PANDA_PALM_Z], [0.0, 0.0, PANDA_PALM_Z]],
            linkOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0], [0, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
            linkParentIndices=[0, 0],
            linkJointTypes=[pybullet.JOINT_PRISMATIC, pybullet.JOINT_PRISMATIC],
            linkJointAxis=[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]],
        )
        for link in (-1, *_FINGER_LINKS):
            self._call(pybullet.changeDynamics, self._hand, link, linearDamping=0.0, angularDamping=0.0)
        for link in _FINGER_LINKS:
            self._call(
                pybullet.changeDynamics,
                self._hand,
                link,
                lateralFriction=gripper.friction,
                spinningFriction=gripper.spinning_friction,
                frictionAnchor=True,
                jointLowerLimit=0.0,
                jointUpperLimit=gripper.max_opening / 2,
            )
        self._hold = self._call(
            pybullet.createConstraint,
            self._hand, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0], _PARK_POSITION,
        )
        self._call(pybullet.changeConstraint, self._hold, _PARK_POSITION, maxForce=gripper.arm_force)
        # The Panda's fingers move together (one motor, a rack): a gear keeps them symmetric, so the
        # finger that touches first pushes the object with both motors' force until the other
        # touches too; then each presses with closing_force.  It must be much stronger than the
        # motors, or a blocked finger simply stops while the other one goes on.
        self._gear = self._call(
            pybullet.createConstraint,
            self._hand, _LEFT, self._hand, _RIGHT, pybullet.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0],
        )
        self._call(
            pybullet.changeConstraint,
            self._gear,
            gearRatio=-1,
            erp=_GEAR_ERP,
            maxForce=_GEAR_FORCE_FACTOR * gripper.closing_force,
        )

    # -- the world as it is ------------------------------------------------------------

    @property
    def world(self) -> World | None:
        return self._world

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(self._objects)

    @property
    def table_height(self) -> float:
        return self._table_height

    def object_position(self, name: str) -> np.ndarray:
        """Where an object's centre of mass is now (after ``execute(report_world=False)``: where the grasp left it)."""
        return np.asarray(self._call(pybullet.getBasePositionAndOrientation, self._objects[name].body_id)[0])

    def start_position(self, name: str) -> np.ndarray:
        """Where an object's centre of mass is in the saved start state."""
        return self._start_positions[name].copy()

    def _restore(self) -> None:
        """Back to the saved start state, with no contact history.

        ``restoreState`` alone is not enough for a repeatable grasp: it restores
        poses, velocities and joint states, but PyBullet's persistent contact
        manifolds (and their cached points and impulses) of compound mesh objects
        carry over from the previous grasp, so the same pose could end differently
        after a different grasp.  Setting a body's collision filter re-inserts it
        into the broadphase, which drops its manifolds: every grasp then starts
        with fresh contacts, the same way.
        """
        self._call(pybullet.restoreState, self._state_id)
        for obj in self._objects.values():
            self._call(pybullet.setCollisionFilterGroupMask, obj.body_id, -1, *_DYNAMIC_FILTER)
        for link in (-1, *_FINGER_LINKS):
            self._call(pybullet.setCollisionFilterGroupMask, self._hand, link, *_DYNAMIC_FILTER)

    def remove_object(self, name: str) -> None:
        """Take an object out of the world (it was picked); the new start state is saved.

        The rest is not simulated again: after a pick the next frame's description
        (``sync_scene``) says where things settled.
        """
        if name not in self._objects:
            raise KeyError(f"no object {name!r} in the world (objects: {', '.join(self._objects) or 'none'})")
        self._call(pybullet.restoreState, self._state_id)
        self._call(pybullet.removeBody, self._objects.pop(name).body_id)
        if self._description is not None:
            self._description = self._description.model_copy(
                update={"objects": [obj for obj in self._description.objects if obj.name != name]}
            )
        self._finish_world(self._world or "scene_description", settle=False)

    # -- one grasp ---------------------------------------------------------------------

    def execute(self, pose: GraspPose, report_world: bool = True) -> GraspOutcome:
        """Simulate one grasp from the saved start state of the world (``report_world=False``: skip
        settling the world afterwards for ``world_after``, when only the outcome matters)."""
        if self._state_id < 0:
            raise RuntimeError("no world loaded: call load_scene or load_segments first")
        wall_start, cpu_start = time.perf_counter(), time.process_time()
        run = _GraspRun(self, pose)
        reason, name, detail = run.run()
        placed_in = None
        if reason == "lifted" and (bin_spec := self.params.bin_for(pose.object_class)) is not None:
            placed_in, placing = run.place(name, bin_spec)
            detail += f"; {placing}"
        world_after = None
        if report_world and self._world == "scene_description" and self._description is not None:
            world_after = self._world_after(name if reason == "lifted" else None) if run.steps else self._description
        return GraspOutcome(
            success=reason == "lifted",
            reason=reason,
            object_name=name,
            world=self._world,
            sim_time_s=run.steps * self.params.simulation.time_step,
            wall_time_s=time.perf_counter() - wall_start,
            cpu_time_s=time.process_time() - cpu_start,
            lift_height=run.lift_height,
            final_opening=run.final_opening,
            detail=detail,
            world_after=world_after,
            placed_in=placed_in,
        )

    def _world_after(self, lifted: str | None) -> SceneDescription:
        """The world as the grasp left it, once things rest: the robot carries a lifted object away
        and the hand leaves; whatever was pushed, toppled or dropped stays where it ends up, and
        objects off the table are gone.  (The next ``execute`` still starts from the saved state.)"""
        self._call(pybullet.resetBasePositionAndOrientation, self._hand, _PARK_POSITION, [0, 0, 0, 1])
        self._call(pybullet.resetBaseVelocity, self._hand, [0, 0, 0], [0, 0, 0])
        self._call(pybullet.changeConstraint, self._hold, _PARK_POSITION, jointChildFrameOrientation=[0, 0, 0, 1],
                   maxForce=self.params.gripper.arm_force)
        if lifted is not None:
            body = self._objects[lifted].body_id
            self._call(pybullet.setCollisionFilterGroupMask, body, -1, 0, 0)  # out of the world until _restore
            self._call(pybullet.resetBasePositionAndOrientation, body, _CARRIED_AWAY, [0, 0, 0, 1])
        for step in range(1, _AFTER_SETTLE_STEPS + 1):
            self._call(pybullet.stepSimulation)
            if step % _REST_CHECK_STEPS == 0 and all(
                np.linalg.norm(np.concatenate(self._call(pybullet.getBaseVelocity, obj.body_id))) < _REST_SPEED
                for name, obj in self._objects.items() if name != lifted
            ):
                break
        objects = []
        for obj in self._description.objects:
            if obj.name == lifted or obj.name not in self._objects:
                continue
            body = self._objects[obj.name].body_id
            centre = np.asarray(self._call(pybullet.getBasePositionAndOrientation, body)[0])
            on_table = np.all(np.abs(centre[:2] - TABLE_CENTER_XY) < TABLE_HALF_EXTENT_XY) and centre[2] > self._table_height
            if not on_table:
                continue  # knocked off the table
            position, orientation = urdf_frame_pose(self._client, body)
            low, high = self._call(pybullet.getAABB, body)
            objects.append(obj.model_copy(update={
                "position": position, "orientation": orientation, "aabb_min": list(low), "aabb_max": list(high),
            }))
        return self._description.model_copy(update={"objects": objects})



class _GraspRun:
    """The steps of one grasp on a simulator; ``run`` returns (reason, object name, detail)."""

    def __init__(self, simulator: GraspSimulator, pose: GraspPose):
        self.sim = simulator
        self.call = simulator._call
        self.pose = pose
        self.gripper = simulator.params.gripper
        self.motion = simulator.params.simulation
        self.steps = 0
        self.lift_height: float | None = None
        self.final_opening: float | None = None
        rotation = gripper_rotation(np.asarray(pose.approach), np.asarray(pose.closing_axis))
        self.approach = rotation[:, 2]
        self.orientation = quaternion_from_matrix(rotation).tolist()
        # The hand frame is the palm's: the grasp point is the palm depth plus the fingers ahead of it.
        self.tcp_offset = PANDA_PALM_Z + self.gripper.finger_length
        self.target = np.asarray(pose.position, dtype=np.float64)
        self.opening = min(pose.width + self.gripper.opening_margin, self.gripper.max_opening)

    def run(self) -> tuple[ExecutionReason, str | None, str]:
        reach = self._check_reach()
        if reach:
            return "out_of_reach", None, reach
        self.sim._restore()
        hit = self._approach()
        if hit is not None:
            return "collision_on_approach", *hit
        grasped = self._close()
        if grasped is None:
            opening_mm = self.final_opening * 1000
            return "closed_on_nothing", None, f"fingers closed to {opening_mm:.1f} mm touching no object with both"
        return self._lift(grasped)

    # reach -----------------------------------------------------------------------------

    def _check_reach(self) -> str:
        distance = float(np.linalg.norm(self.target))
        if distance > self.motion.max_reach:
            return f"grasp point {distance:.2f} m from the robot base (reach {self.motion.max_reach:.2f} m)"
        depth = self.sim.table_height - float(self.target[2])
        if depth > self.motion.below_table_limit:
            return f"grasp point {depth:.3f} m below the table top"
        return ""

    # approach --------------------------------------------------------------------------

    def _hand_position(self, tcp: np.ndarray) -> list[float]:
        return (tcp - self.approach * self.tcp_offset).tolist()

    def _place_hand(self, tcp: np.ndarray) -> None:
        self.call(pybullet.resetBasePositionAndOrientation, self.sim._hand, self._hand_position(tcp), self.orientation)
        self.call(pybullet.resetBaseVelocity, self.sim._hand, [0, 0, 0], [0, 0, 0])

    def _approach(self) -> tuple[str | None, str] | None:
        """Sweep the open hand from the pre-grasp point to the pose; the first thing it penetrates, or None."""
        for link in _FINGER_LINKS:
            self.call(pybullet.resetJointState, self.sim._hand, link, self.opening / 2, 0.0)
        distance = self.motion.pregrasp_distance
        count = max(1, int(math.ceil(distance / self.motion.approach_step)))
        for index in range(count + 1):
            back = distance * (1.0 - index / count)
            self._place_hand(self.target - self.approach * back)
            hit = self._penetration()
            if hit is not None:
                what, part = hit
                where = "at the pre-grasp point" if index == 0 else f"{back * 100:.1f} cm before the pose"
                if back == 0.0:
                    where = "at the pose"
                return (None if what == _TABLE_NAME else what), f"{part} hit {what} {where}"
        return None

    def _penetration(self) -> tuple[str, str] | None:
        tolerance = self.motion.collision_tolerance
        bodies = [(_TABLE_NAME, self.sim._table_id)] + [(name, obj.body_id) for name, obj in self.sim._objects.items()]
        for name, body in bodies:
            points = self.call(pybullet.getClosestPoints, self.sim._hand, body, 0.0)
            deepest = min(points, key=lambda point: point[8], default=None)
            if deepest is not None and deepest[8] < -tolerance:
                return name, "palm" if deepest[3] < 0 else "finger"
        return None

    # dynamics --------------------------------------------------------------------------

    def _check_every(self) -> int:
        return max(1, int(round(_CHECK_INTERVAL / self.motion.time_step)))

    def _step(self, count: int = 1) -> None:
        for _ in range(count):
            self.call(pybullet.stepSimulation)
        self.steps += count

    def _hold_at(self, tcp: np.ndarray) -> None:
        self.call(
            pybullet.changeConstraint,
            self.sim._hold,
            self._hand_position(tcp),
            jointChildFrameOrientation=self.orientation,
            maxForce=self.gripper.arm_force,
        )

    def _opening_now(self) -> float:
        return sum(self.call(pybullet.getJointState, self.sim._hand, link)[0] for link in _FINGER_LINKS)

    def _touching(self) -> dict[str, set[int]]:
        """Object name -> the finger links touching it (from the last step's contacts)."""
        by_body = {obj.body_id: name for name, obj in self.sim._objects.items()}
        touching: dict[str, set[int]] = {}
        for point in self.call(pybullet.getContactPoints, self.sim._hand):
            name = by_body.get(point[2])
            if name is not None and point[3] in _FINGER_LINKS:
                touching.setdefault(name, set()).add(point[3])
        return touching

    def _close(self) -> str | None:
        """Close with the bounded force until the fingers stop; the object both fingers touch, or None."""
        self._hold_at(self.target)
        for link in _FINGER_LINKS:
            self.call(
                pybullet.setJointMotorControl2,
                self.sim._hand,
                link,
                pybullet.POSITION_CONTROL,
                targetPosition=0.0,
                force=self.gripper.closing_force,
                maxVelocity=self.gripper.closing_speed,
            )
        # Closed when the opening stops changing on two checks in a row (stalled on an object,
        # or shut): a finger may pause for an instant while it pushes the object along.
        max_steps = int(math.ceil(self.motion.close_timeout / self.motion.time_step))
        every = self._check_every()
        last, still = self._opening_now(), 0
        while self.steps < max_steps and still < 2:
            self._step(every)
            opening = self._opening_now()
            still = still + 1 if abs(opening - last) < _STALLED_OPENING_CHANGE or opening < _SHUT else 0
            last = opening
        self.final_opening = self._opening_now()
        both = [name for name, fingers in self._touching().items() if len(fingers) == 2]
        if not both:
            return None
        if len(both) == 1:
            return both[0]
        # Two objects between the fingers: the one nearest the grasp point.
        return min(both, key=lambda name: float(np.linalg.norm(self._position(name) - self.target)))

    def _position(self, name: str) -> np.ndarray:
        return np.asarray(self.call(pybullet.getBasePositionAndOrientation, self.sim._objects[name].body_id)[0])

    def _lift(self, name: str) -> tuple[ExecutionReason, str | None, str]:
        start = self.sim.start_position(name)
        lift_steps = max(1, int(math.ceil(self.motion.lift_height / self.motion.lift_speed / self.motion.time_step)))
        hold_steps = int(math.ceil(self.motion.hold_time / self.motion.time_step))
        every = self._check_every()
        for index in range(1, lift_steps + 1):
            self._hold_at(self.target + np.array([0.0, 0.0, self.motion.lift_height * index / lift_steps]))
            self._step()
            if index % every == 0 and name not in self._touching():
                return self._slipped(name, start, "during the lift")
        done = 0
        while done < hold_steps:
            chunk = min(every, hold_steps - done)
            self._step(chunk)
            done += chunk
            if name not in self._touching():
                return self._slipped(name, start, "while held")
        self.final_opening = self._opening_now()
        self.lift_height = float(self._position(name)[2] - start[2])
        fingers = self._touching().get(name, set())
        if self.lift_height >= self.motion.success_height and len(fingers) == 2:
            return "lifted", name, f"lifted {self.lift_height * 100:.1f} cm"
        if len(fingers) < 2:  # none, too, when no hold follows the lift's last contact check
            return ("slipped_during_lift", name,
                    f"touched by {len(fingers)} of 2 fingers at the end, {self.lift_height * 100:.1f} cm up")
        return "slipped_during_lift", name, f"only {self.lift_height * 100:.1f} cm up"

    # placing ---------------------------------------------------------------------------

    def place(self, name: str, bin_spec: BinSpec) -> tuple[str | None, str]:
        """Carry the lifted object over the bin and let go: (the bin's name if it landed inside, what happened).

        The hand rises until the object's bottom clears the tallest thing on the table, moves across at
        that height, lowers the object to just above the rim and opens; the object falls in.
        """
        motion = self.motion
        body = self.sim._objects[name].body_id
        tcp = self.target + np.array([0.0, 0.0, motion.lift_height])
        bottom = self.call(pybullet.getAABB, body)[0][2]
        tallest = max([self.call(pybullet.getAABB, obj.body_id)[1][2] for other, obj in self.sim._objects.items() if other != name]
                      + [self.sim.table_height + bin_spec.size[2]])
        carry = tcp + np.array([0.0, 0.0, max(0.0, tallest + _CARRY_CLEARANCE - bottom)])
        over = np.array([bin_spec.position[0], bin_spec.position[1], carry[2]])
        release = over.copy()
        release[2] -= max(0.0, (bottom + carry[2] - tcp[2]) - (self.sim.table_height + bin_spec.size[2] + _RELEASE_GAP))
        for start, end in ((tcp, carry), (carry, over), (over, release)):
            if not self._move(start, end, name):
                where = "inside" if self._in_bin(name, bin_spec) else "outside"
                return (bin_spec.name if where == "inside" else None), f"dropped while carried to bin {bin_spec.name!r}, {where} it"
        for link in _FINGER_LINKS:
            self.call(pybullet.setJointMotorControl2, self.sim._hand, link, pybullet.POSITION_CONTROL,
                      targetPosition=self.gripper.max_opening / 2, force=self.gripper.closing_force,
                      maxVelocity=self.gripper.closing_speed)
        self._step(int(math.ceil(_RELEASE_TIME / motion.time_step)))
        position = self._position(name)
        if self._in_bin(name, bin_spec):
            return bin_spec.name, f"released into bin {bin_spec.name!r}"
        return None, f"released over bin {bin_spec.name!r} but it came to rest outside it at ({position[0]:.2f}, {position[1]:.2f}, {position[2]:.2f})"

    def _in_bin(self, name: str, bin_spec: BinSpec) -> bool:
        bottom = self.call(pybullet.getAABB, self.sim._objects[name].body_id)[0][2]
        return bin_spec.contains(self._position(name), bottom, self.sim.table_height)

    def _move(self, start: np.ndarray, end: np.ndarray, name: str) -> bool:
        """Move the hand's grasp point from start to end at the lift speed; False if the object is lost on the way."""
        distance = float(np.linalg.norm(end - start))
        steps = max(1, int(math.ceil(distance / self.motion.lift_speed / self.motion.time_step)))
        every = self._check_every()
        for index in range(1, steps + 1):
            self._hold_at(start + (end - start) * index / steps)
            self._step()
            if index % every == 0 and name not in self._touching():
                self._step(int(math.ceil(_RELEASE_TIME / self.motion.time_step)))  # let it land where it falls
                return False
        return True

    def _slipped(self, name: str, start: np.ndarray, when: str) -> tuple[ExecutionReason, str, str]:
        self.final_opening = self._opening_now()
        self.lift_height = float(self._position(name)[2] - start[2])
        return "slipped_during_lift", name, f"lost contact {when}, {self.lift_height * 100:.1f} cm up"
