"""A simulated tabletop: PyBullet's table with objects dropped on it, and a pinhole RGB-D camera.

Every scene lives in its own PyBullet DIRECT client and every call names that
client, so several scenes (and other PyBullet users) can share one process.

The robot base is the world origin (z up).  PyBullet's ``table/table.urdf`` is
turned by 90° about z so its 1.0 m side points away from the robot and its
1.5 m side runs left-right; its top centre sits at ``TABLE_CENTER_XY``, 0.625 m
up (the top box of the URDF is centred at z = 0.6 and 0.05 m thick).

Object SPEC strings (``parse_object_spec``) name pybullet_data URDFs:
``random:0-399`` (``random_urdfs/NNN/NNN.urdf``), ``random:17``, generated shapes
(``standing:0-39``, ``class:cup[:N-M]``: ``grasp_daemon.sim.classes``) or paths such
as ``objects/mug.urdf``, joined with commas.  A ``random:`` range leaves out URDFs
whose mesh has non-finite vertices (``random_urdfs/168``; so ``random:0-399`` is 399
objects), and naming only such a URDF is an error.  Tune and study results only on
``random:0-399``, ``standing:0-39`` and ``class:NAME:0-39``; every other object is kept
for the final evaluation (``grasp_daemon.sim.held_out.held_out_objects`` names them).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pybullet
import pybullet_data
from pydantic import BaseModel, ConfigDict, Field, model_validator

from grasp_daemon.sim.classes import is_class_object, object_class, parse_class_part
from grasp_daemon.sim.client import GRAVITY, PybulletClient
from grasp_daemon.sim.meshes import collision_vertices, has_finite_mesh, inertia_diagonal, narrowest_width
from grasp_daemon.sim.standing import STANDING_COUNT, STANDING_DIR, is_standing, standing_kind, standing_urdf
from grasp_daemon.types import Intrinsics, SceneDescription, SceneObject

if TYPE_CHECKING:
    from grasp_daemon.sim.sensors import SensorSpec

log = logging.getLogger(__name__)

PYBULLET_DATA = Path(pybullet_data.getDataPath())
TABLE_URDF = "table/table.urdf"
TABLE_HEIGHT = 0.625  # m: top box of table.urdf centred at z=0.6, 0.05 thick
TABLE_CENTER_XY = (0.55, 0.0)
TABLE_HALF_EXTENT_XY = (0.5, 0.75)  # after the 90° turn: 1.0 m deep (x), 1.5 m wide (y)

RANDOM_URDF_COUNT = 1000
# random_urdfs 000-399 measure ~0.04 x 0.10 x 0.13 m (thin ones) or ~0.10 x 0.10 x 0.13 m;
# at 0.7 their middle dimension (~0.098 m) becomes ~0.069 m, inside an 8 cm gripper.
DEFAULT_GLOBAL_SCALING = 0.7

_TIME_STEP = 1.0 / 240.0
_DROP_GAP = 0.01  # m between an object's lowest point and the table when it is let go
_MAX_SETTLE_STEPS = 480  # 2 s of simulated time
_REST_CHECK_EVERY = 12
_REST_LINEAR_SPEED = 2e-3  # m/s
_REST_ANGULAR_SPEED = 2e-2  # rad/s
_PLACEMENT_ATTEMPTS = 30
_PLACEMENT_ROUNDS = 3  # drop, settle, re-place what fell off; after that it is left out
_CLEARANCE = 0.01  # m between a dropped object and the others


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CameraSpec(_Spec):
    """A pinhole camera looking at the table.  ``fov_deg`` is the vertical field of view
    (as in PyBullet); pixels are square."""

    width: int = Field(default=640, gt=0, le=8192)
    height: int = Field(default=480, gt=0, le=8192)
    fov_deg: float = Field(default=45.0, gt=1.0, lt=170.0)
    # Above the table, 0.2 m towards the robot from the point it looks at: ~17° tilt.
    eye: tuple[float, float, float] = (0.35, 0.0, TABLE_HEIGHT + 0.65)
    target: tuple[float, float, float] = (0.55, 0.0, TABLE_HEIGHT)
    up: tuple[float, float, float] = Field(default=(1.0, 0.0, 0.0), description="base-frame direction shown at the top of the image")
    near: float = Field(default=0.1, gt=0)
    far: float = Field(default=2.0, gt=0)

    @model_validator(mode="after")
    def _check(self) -> "CameraSpec":
        if self.far <= self.near:
            raise ValueError(f"far ({self.far}) must be beyond near ({self.near})")
        view = np.subtract(self.target, self.eye)
        if np.linalg.norm(np.cross(view, self.up)) < 1e-6 * np.linalg.norm(view):
            raise ValueError("up must not be parallel to the viewing direction (eye -> target)")
        return self

    @property
    def intrinsics(self) -> Intrinsics:
        focal = (self.height / 2) / math.tan(math.radians(self.fov_deg) / 2)
        # Measured on TinyRenderer (sphere centroids vs. projected centres, several sizes):
        # pixel column u sits at NDC x = 2u/W - 1 and row v at NDC y = 1 - 2(v+1)/H.
        return Intrinsics(fx=focal, fy=focal, cx=self.width / 2, cy=self.height / 2 - 1)


class ObjectSpec(_Spec):
    """One object of a scene and how it is dropped.  Unset physics keep the URDF's values."""

    urdf: str = Field(description="URDF path relative to pybullet_data, or absolute")
    scale: float | None = Field(default=None, gt=0, description="globalScaling; None: the scene's global_scaling")
    mass: float | None = Field(default=None, gt=0, description="kg; None: the URDF's")
    lateral_friction: float | None = Field(default=None, ge=0, description="None: the URDF's")
    mesh_inertia: bool = Field(default=False, description="inertia of the collision mesh's hull, not PyBullet's box")
    drop: Literal["yaw", "random"] = Field(
        default="yaw", description="yaw: upright as in the URDF, turned about z; random: any orientation"
    )


class SceneSpec(_Spec):
    """Everything that determines a scene: the same spec gives the same scene."""

    seed: int = Field(default=0, ge=0)
    objects: tuple[str | ObjectSpec, ...] = Field(
        default=(), description="URDF paths relative to pybullet_data (or absolute), or ObjectSpecs"
    )
    spares: tuple[str | ObjectSpec, ...] = Field(
        default=(), description="dropped in order in place of objects that come to rest wider than max_rest_width"
    )
    global_scaling: float = Field(default=DEFAULT_GLOBAL_SCALING, gt=0, description="for objects without a scale")
    placement_half_extent: tuple[float, float] = Field(
        default=(0.18, 0.24), description="objects are dropped within table centre ± this (x, y), m"
    )
    clearance: float = Field(default=_CLEARANCE, ge=0, description="gap kept to the others when dropped, m (0: may touch)")
    stack_when_full: bool = Field(
        default=False, description="an object with no free spot on the table is dropped onto the others"
    )
    max_rest_width: float | None = Field(
        default=None, gt=0, description="an object whose narrowest horizontal width at rest exceeds this is replaced, m"
    )
    camera: CameraSpec = CameraSpec()

    @model_validator(mode="after")
    def _check_placement(self) -> "SceneSpec":
        if any(not 0 < half <= limit for half, limit in zip(self.placement_half_extent, TABLE_HALF_EXTENT_XY)):
            raise ValueError(f"placement_half_extent must be positive and within the table's {TABLE_HALF_EXTENT_XY}")
        return self

    def entries(self) -> list[ObjectSpec]:
        """The objects then the spares, each as an ObjectSpec with its scale set."""
        return [
            (entry if isinstance(entry, ObjectSpec) else ObjectSpec(urdf=entry)).model_copy(
                update={"scale": (entry.scale if isinstance(entry, ObjectSpec) else None) or self.global_scaling}
            )
            for entry in (*self.objects, *self.spares)
        ]

    @classmethod
    def from_object_spec(cls, object_spec: str, count: int, seed: int, **fields: Any) -> "SceneSpec":
        """A spec of ``count`` objects picked from an object SPEC string by ``seed``."""
        # Its own stream, so picking does not shift the placement draws of the scene.
        picker = np.random.default_rng([seed, 1])
        return cls(seed=seed, objects=tuple(pick_objects(object_spec, count, picker)), **fields)


def _random_urdf(index: int) -> str:
    return f"random_urdfs/{index:03d}/{index:03d}.urdf"


def _parse_random_part(part: str) -> list[str]:
    body = part.removeprefix("random:")
    bounds = body.split("-")
    if len(bounds) > 2 or not all(bound.isdigit() for bound in bounds):
        raise ValueError(f"object spec part {part!r}: expected random:N or random:N-M with integers N <= M")
    first, last = int(bounds[0]), int(bounds[-1])
    if first > last:
        raise ValueError(f"object spec part {part!r}: range start {first} is after its end {last}")
    if last >= RANDOM_URDF_COUNT:
        raise ValueError(f"object spec part {part!r}: random_urdfs go from 0 to {RANDOM_URDF_COUNT - 1}")
    named = [_random_urdf(index) for index in range(first, last + 1)]
    usable = [urdf for urdf in named if has_finite_mesh(urdf_path(urdf))]
    if len(usable) < len(named):
        broken = ", ".join(object_label(urdf) for urdf in named if urdf not in usable)
        if not usable:
            raise ValueError(f"object spec part {part!r}: {broken} cannot be simulated (its mesh has non-finite vertices)")
        log.debug("object spec part %r: left out %s (its mesh has non-finite vertices)", part, broken)
    return usable


def _parse_path_part(part: str) -> str:
    if not part.endswith(".urdf"):
        raise ValueError(f"object spec part {part!r}: expected random:N[-M] or a path ending in .urdf")
    path = Path(part)
    if not (path if path.is_absolute() else PYBULLET_DATA / path).is_file():
        raise ValueError(f"object spec part {part!r}: no such URDF (relative paths are looked up in {PYBULLET_DATA})")
    if not has_finite_mesh(urdf_path(part)):
        raise ValueError(f"object spec part {part!r}: cannot be simulated (its mesh has non-finite vertices)")
    return part


def _parse_standing_part(part: str) -> list[str]:
    body = part.removeprefix("standing:")
    bounds = body.split("-")
    if len(bounds) > 2 or not all(bound.isdigit() for bound in bounds):
        raise ValueError(f"object spec part {part!r}: expected standing:N or standing:N-M with integers N <= M")
    first, last = int(bounds[0]), int(bounds[-1])
    if first > last or last >= STANDING_COUNT:
        raise ValueError(f"object spec part {part!r}: standing shapes go from 0 to {STANDING_COUNT - 1}, N <= M")
    return [standing_urdf(index) for index in range(first, last + 1)]


def parse_object_spec(spec: str) -> list[str]:
    """The sorted, duplicate-free URDF paths an object SPEC names, e.g.
    ``random:0-9,random:20,standing:0-39,class:cup,class:bowl:0-9,duck_vhacd.urdf``."""
    urdfs: set[str] = set()
    for raw_part in spec.split(","):
        part = raw_part.strip()
        if not part:
            raise ValueError(f"object spec {spec!r}: empty part (stray comma?)")
        if part.startswith("random:"):
            urdfs.update(_parse_random_part(part))
        elif part.startswith("standing:"):
            urdfs.update(_parse_standing_part(part))
        elif part.startswith("class:"):
            urdfs.update(parse_class_part(part))
        else:
            urdfs.add(_parse_path_part(part))
    return sorted(urdfs)


def pick_objects(spec: str, count: int, rng: np.random.Generator) -> list[str]:
    """``count`` URDFs drawn from a SPEC; without repeats unless the SPEC names fewer than ``count``."""
    if count < 0:
        raise ValueError(f"object count must be >= 0, got {count}")
    candidates = parse_object_spec(spec)
    chosen = rng.choice(len(candidates), size=count, replace=count > len(candidates))
    return [candidates[index] for index in chosen]


def object_label(urdf: str) -> str:
    """Readable object name: ``random_urdfs/012`` for random URDFs, else the file stem."""
    path = Path(urdf)
    if path.parent.parent.name == "random_urdfs":
        return f"random_urdfs/{path.stem}"
    if is_standing(urdf):
        return f"standing/{path.stem}"
    if is_class_object(urdf):
        return f"class/{path.stem}"
    return path.stem


def object_category(urdf: str) -> str:
    """``random_urdfs``, ``standing/cylinder`` (``bottle``, ``box``), ``class/cup`` (``bowl``, ...),
    or the file stem of another URDF."""
    if Path(urdf).parent.parent.name == "random_urdfs":
        return "random_urdfs"
    if is_standing(urdf):
        return f"standing/{standing_kind(urdf)}"
    if is_class_object(urdf):
        return f"class/{object_class(urdf)}"
    return Path(urdf).stem


def unique_object_names(urdfs: tuple[str, ...] | list[str]) -> list[str]:
    """One name per object; a label used more than once gets ``#1``, ``#2``, ... in spec order."""
    labels = [object_label(urdf) for urdf in urdfs]
    uses = Counter(labels)
    seen: Counter[str] = Counter()
    names = []
    for label in labels:
        seen[label] += 1
        names.append(label if uses[label] == 1 else f"{label}#{seen[label]}")
    return names


@dataclass(frozen=True, eq=False)
class Rendering:
    """One camera image of the scene.

    ``labels`` says which object each pixel shows: an index into ``object_names``,
    -1 for the table or nothing.
    """

    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) float32, z along the optical axis in metres, 0 = nothing within far
    intrinsics: Intrinsics
    camera_to_base: np.ndarray  # (4, 4), OpenCV camera frame (x right, y down, z forward) -> base
    labels: np.ndarray  # (H, W) int32
    object_names: tuple[str, ...]

    @property
    def header_fields(self) -> dict[str, Any]:
        """The FrameHeader fields a rendering determines; add frame_id, stamp_ns, encodings, scene."""
        height, width = self.depth.shape
        return {
            "width": width,
            "height": height,
            "intrinsics": self.intrinsics,
            "camera_to_base": self.camera_to_base.tolist(),
        }

    def object_mask(self, name: str) -> np.ndarray:
        return self.labels == self.object_names.index(name)


@dataclass(frozen=True)
class _Body:
    name: str
    entry: ObjectSpec  # its scale set
    body_id: int
    mass: float | None = None  # what was applied; None: the URDF's
    lateral_friction: float | None = None
    inertia: tuple[float, float, float] | None = None

    @property
    def urdf(self) -> str:
        return self.entry.urdf


def _yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def _random_quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Uniform over all orientations (Shoemake)."""
    u1, u2, u3 = rng.uniform(0.0, 1.0, 3)
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    return (a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2), b * math.sin(2 * math.pi * u3), b * math.cos(2 * math.pi * u3))


def apply_dynamics(client: int, body_id: int, mass: float | None, lateral_friction: float | None,
                   inertia: tuple[float, float, float] | list[float] | None) -> None:
    """Give a loaded body its mass, friction and inertia (the unset ones keep the URDF's)."""
    update: dict[str, Any] = {}
    if mass is not None:
        update["mass"] = mass
    if lateral_friction is not None:
        update["lateralFriction"] = lateral_friction
    if inertia is not None:
        update["localInertiaDiagonal"] = list(inertia)
    if update:
        pybullet.changeDynamics(body_id, -1, physicsClientId=client, **update)


def urdf_frame_pose(client: int, body_id: int) -> tuple[list[float], list[float]]:
    """Pose of the body's URDF base-link frame (PyBullet reports its inertial frame)."""
    com_position, com_orientation = pybullet.getBasePositionAndOrientation(body_id, physicsClientId=client)
    inertial_position, inertial_orientation = pybullet.getDynamicsInfo(body_id, -1, physicsClientId=client)[3:5]
    to_link = pybullet.invertTransform(inertial_position, inertial_orientation)
    position, orientation = pybullet.multiplyTransforms(com_position, com_orientation, *to_link)
    return list(position), list(orientation)


def set_urdf_frame_pose(client: int, body_id: int, position, orientation) -> None:
    """Place a body by its URDF base-link frame, at rest."""
    inertial_position, inertial_orientation = pybullet.getDynamicsInfo(body_id, -1, physicsClientId=client)[3:5]
    com_position, com_orientation = pybullet.multiplyTransforms(position, orientation, inertial_position, inertial_orientation)
    pybullet.resetBasePositionAndOrientation(body_id, com_position, com_orientation, physicsClientId=client)
    pybullet.resetBaseVelocity(body_id, [0, 0, 0], [0, 0, 0], physicsClientId=client)


def resting_width(client: int, body_id: int, urdf: str, scale: float) -> float | None:
    """Narrowest horizontal width of the body as it lies (its collision hull seen from above), m."""
    vertices = collision_vertices(urdf_path(urdf), scale)
    if vertices is None:
        return None
    position, orientation = urdf_frame_pose(client, body_id)
    rotation = np.asarray(pybullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    return narrowest_width((vertices @ rotation.T + position)[:, :2])


class TabletopScene(PybulletClient):
    """The table, the objects of a ``SceneSpec`` at rest on it, and the spec's camera.

    Construction drops the objects and simulates until they rest; afterwards the
    scene changes through ``remove_object`` and ``apply_world`` (the world as a
    grasp left it).  Call ``close`` (or use it as a context manager) to free the
    PyBullet client.
    """

    def __init__(self, spec: SceneSpec):
        super().__init__()
        self.spec = spec
        self._bodies: list[_Body] = []
        self._sensor_frames = 0  # frames rendered through a sensor, for their default noise streams
        self._empty_table: TabletopScene | None = None  # the background seen through a sensor
        self._table_only: PybulletClient | None = None  # the table alone, for the views render_view composes
        self._table_views: dict[CameraSpec, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _build(self) -> None:
        self._call(pybullet.setAdditionalSearchPath, str(PYBULLET_DATA))
        self._call(pybullet.setGravity, 0.0, 0.0, GRAVITY)
        self._call(pybullet.setTimeStep, _TIME_STEP)
        # Without it the contact pairs come in memory order, so a seeded scene's settling
        # depended on what the process had simulated before (the grasp simulator sets it too).
        self._call(pybullet.setPhysicsEngineParameter, deterministicOverlappingPairs=1)
        self._view_matrix, self._projection_matrix, self._camera_to_base = self._camera_matrices(self.spec.camera)
        self._table_id = load_table(self._client)
        self._background = self._render([])
        self._drop_objects(np.random.default_rng([self.spec.seed, 0]))

    # -- placing objects ---------------------------------------------------------------

    def _drop_objects(self, rng: np.random.Generator) -> None:
        entries = self.spec.entries()
        named = list(zip(unique_object_names([entry.urdf for entry in entries]), entries))
        wanted = len(self.spec.objects)
        pending, spares = named[:wanted], named[wanted:]
        for _ in range(_PLACEMENT_ROUNDS + len(spares)):  # a spare dropped in the last round gets its own
            for name, entry in pending:
                body = self._place(name, entry, rng)
                if body is not None:
                    self._bodies.append(body)
            self._settle()
            pending = [(body.name, body.entry) for body in self._remove_fallen()]
            for body in self._remove_too_wide():
                if spares:
                    pending.append(spares.pop(0))
            if not pending:
                return
        log.warning("scene seed %d: left out %s (fell off the table or rested too wide every time)", self.spec.seed,
                    ", ".join(name for name, _ in pending))

    def _remove_too_wide(self) -> list[_Body]:
        """Take out the objects that lie wider than ``max_rest_width`` in every horizontal direction."""
        limit = self.spec.max_rest_width
        if limit is None:
            return []
        too_wide = [
            body for body in self._bodies
            if (width := resting_width(self._client, body.body_id, body.urdf, body.entry.scale)) is not None and width > limit
        ]
        for body in too_wide:
            log.info("scene seed %d: %s rests wider than %.3f m, replaced", self.spec.seed, body.name, limit)
            self._call(pybullet.removeBody, body.body_id)
            self._bodies.remove(body)
        return too_wide

    def _place(self, name: str, entry: ObjectSpec, rng: np.random.Generator) -> _Body | None:
        """Load one object at a random free spot just above the table (or, with ``stack_when_full``,
        above the others), or None if there is none."""
        orientation = _random_quaternion(rng) if entry.drop == "random" else _yaw_quaternion(rng.uniform(-math.pi, math.pi))
        body_id = self._call(pybullet.loadURDF, urdf_path(entry.urdf), [0.0, 0.0, 0.0], orientation, globalScaling=entry.scale)
        inertia = inertia_diagonal(urdf_path(entry.urdf), entry.scale, entry.mass or self._call(pybullet.getDynamicsInfo, body_id, -1)[0]) if entry.mesh_inertia else None
        apply_dynamics(self._client, body_id, entry.mass, entry.lateral_friction, inertia)
        body = _Body(name, entry, body_id, entry.mass, entry.lateral_friction, inertia)
        # Height of the lowest point under the inertial frame, which is what resetBasePositionAndOrientation moves.
        com = self._call(pybullet.getBasePositionAndOrientation, body_id)[0]
        drop_z = TABLE_HEIGHT + _DROP_GAP + com[2] - self._call(pybullet.getAABB, body_id)[0][2]
        centre, half = np.asarray(TABLE_CENTER_XY), np.asarray(self.spec.placement_half_extent)
        for _ in range(_PLACEMENT_ATTEMPTS):
            x, y = rng.uniform(centre - half, centre + half)
            self._call(pybullet.resetBasePositionAndOrientation, body_id, [x, y, drop_z], orientation)
            if not any(self._call(pybullet.getClosestPoints, body_id, other.body_id, self.spec.clearance) for other in self._bodies):
                return body
        if self.spec.stack_when_full and self._bodies:
            # Onto the pile: above every other object, where it falls and leans on them.
            top = max(self._call(pybullet.getAABB, other.body_id)[1][2] for other in self._bodies)
            x, y = rng.uniform(centre - half, centre + half)
            self._call(pybullet.resetBasePositionAndOrientation, body_id, [x, y, drop_z + top - TABLE_HEIGHT], orientation)
            return body
        self._call(pybullet.removeBody, body_id)
        log.warning("scene seed %d: no free spot for %s, left out", self.spec.seed, name)
        return None

    def _settle(self) -> None:
        """Step until every object rests, for at most ``_MAX_SETTLE_STEPS``."""
        for step in range(1, _MAX_SETTLE_STEPS + 1):
            self._call(pybullet.stepSimulation)
            if step % _REST_CHECK_EVERY == 0 and self._at_rest():
                return

    def _at_rest(self) -> bool:
        for body in self._bodies:
            linear, angular = self._call(pybullet.getBaseVelocity, body.body_id)
            if np.linalg.norm(linear) > _REST_LINEAR_SPEED or np.linalg.norm(angular) > _REST_ANGULAR_SPEED:
                return False
        return True

    def _remove_fallen(self) -> list[_Body]:
        """Take out the objects that left the table (there is no floor: they would fall forever)."""
        fallen = [body for body in self._bodies if self._fell_off(body.body_id)]
        for body in fallen:
            self._call(pybullet.removeBody, body.body_id)
            self._bodies.remove(body)
        return fallen

    def _fell_off(self, body_id: int) -> bool:
        # The centre of mass, not the AABB: PyBullet's AABB of a tilted object is loose and
        # can reach below the table top while the object rests on it.
        centre = np.asarray(self._call(pybullet.getBasePositionAndOrientation, body_id)[0])
        on_table_xy = np.all(np.abs(centre[:2] - TABLE_CENTER_XY) < TABLE_HALF_EXTENT_XY)
        return bool(centre[2] < TABLE_HEIGHT or not on_table_xy)

    # -- the scene as it is ------------------------------------------------------------

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(body.name for body in self._bodies)

    def scene_description(self) -> SceneDescription:
        objects = []
        for body in self._bodies:
            position, orientation = urdf_frame_pose(self._client, body.body_id)
            low, high = self._call(pybullet.getAABB, body.body_id)
            objects.append(
                SceneObject(
                    name=body.name,
                    urdf=body.urdf,
                    position=position,
                    orientation=orientation,
                    scale=body.entry.scale,
                    aabb_min=list(low),
                    aabb_max=list(high),
                    mass=body.mass,
                    lateral_friction=body.lateral_friction,
                    inertia_diagonal=None if body.inertia is None else list(body.inertia),
                )
            )
        return SceneDescription(seed=self.spec.seed, table_height=TABLE_HEIGHT, objects=objects)

    def apply_world(self, description: SceneDescription) -> list[str]:
        """Make the scene the world a grasp left (``ExecutionResult.world_after``): objects it lists
        move to its poses, the others leave the table (lifted, or knocked off).  The names that left."""
        wanted = {obj.name: obj for obj in description.objects}
        gone = [body for body in self._bodies if body.name not in wanted]
        for body in gone:
            self._call(pybullet.removeBody, body.body_id)
            self._bodies.remove(body)
        for body in self._bodies:
            obj = wanted[body.name]
            set_urdf_frame_pose(self._client, body.body_id, obj.position, obj.orientation)
        self._settle()
        fallen = self._remove_fallen()
        return [body.name for body in gone + fallen]

    def remove_object(self, name: str) -> None:
        """Take an object out of the scene (it was picked up); the rest settle again."""
        body = next((body for body in self._bodies if body.name == name), None)
        if body is None:
            raise KeyError(f"no object {name!r} in the scene (objects: {', '.join(self.object_names) or 'none'})")
        self._call(pybullet.removeBody, body.body_id)
        self._bodies.remove(body)
        self._settle()  # whatever leaned on it falls now, not in the next frame's physics
        for fallen in self._remove_fallen():
            log.info("scene seed %d: %s fell off the table when %s was removed", self.spec.seed, fallen.name, name)

    # -- rendering ---------------------------------------------------------------------

    def render(self, sensor: SensorSpec | None = None, rng: np.random.Generator | None = None) -> Rendering:
        """The camera's image of the scene.  ``sensor`` None: PyBullet's exact depth; else that
        sensor model's depth (and colour), with ``labels`` the true labels of the depth's pixels.
        Without ``rng`` the noise comes from the scene seed and the count of sensor frames so far."""
        if sensor is None:
            return self._render(self._bodies)
        return sensor.sense(self.spec.camera, self.render_view, rng or self._sensor_rng())

    def render_background(self, sensor: SensorSpec | None = None, rng: np.random.Generator | None = None) -> Rendering:
        """The same camera on the empty table (rendered before any object was loaded); through
        ``sensor``, an empty table in a client of its own seen by that sensor."""
        if sensor is None:
            return self._background
        if self._empty_table is None:
            self._empty_table = TabletopScene(SceneSpec(camera=self.spec.camera))
        return self._empty_table.render(sensor, rng or self._sensor_rng())

    def render_view(self, camera: CameraSpec) -> Rendering:
        """The scene as it is through another camera (a stereo pair's second imager, a projector).

        TinyRenderer's time goes into the table's screen-filling triangles, and the table never moves:
        its view through each camera is rendered once (in a client holding only the table) and the
        objects' view (the table hidden) is laid over it by depth.  Without shadows a fragment's colour
        depends on its own triangle only, so this is the full render's image (tested bit for bit)."""
        view_matrix, projection_matrix, camera_to_base = self._camera_matrices(camera)
        table = self._table_view(camera, view_matrix, projection_matrix)
        colours = self._call(pybullet.getVisualShapeData, self._table_id)
        for shape, data in enumerate(colours):
            self._call(pybullet.changeVisualShape, self._table_id, -1, shapeIndex=shape, rgbaColor=[*data[7][:3], 0.0])
        try:  # an invisible (alpha 0) shape is not rasterised at all
            objects = self._camera_image(camera, view_matrix, projection_matrix)
        finally:
            for shape, data in enumerate(colours):
                self._call(pybullet.changeVisualShape, self._table_id, -1, shapeIndex=shape, rgbaColor=list(data[7]))
        nearer = objects[1] < table[1]
        rgba = np.where(nearer[..., None], objects[0], table[0])
        buffer = np.where(nearer, objects[1], table[1])
        segmentation = np.where(nearer, objects[2], table[2])
        return self._rendering(camera, camera_to_base, rgba, buffer, segmentation, self._bodies)

    def _table_view(self, camera: CameraSpec, view_matrix, projection_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if camera not in self._table_views:
            if self._table_only is None:
                self._table_only = PybulletClient()
                table_id = load_table(self._table_only._client)
                assert table_id == self._table_id  # the segmentation's ids are the scene's
            self._table_views[camera] = self._camera_image(camera, view_matrix, projection_matrix, self._table_only)
        return self._table_views[camera]

    def close(self) -> None:
        if self._empty_table is not None:
            self._empty_table.close()
        if self._table_only is not None:
            self._table_only.close()
        super().close()

    def _sensor_rng(self) -> np.random.Generator:
        self._sensor_frames += 1
        return np.random.default_rng([self.spec.seed, 2, self._sensor_frames])

    def _camera_matrices(self, camera: CameraSpec) -> tuple[Any, Any, np.ndarray]:
        """PyBullet's view and projection matrices of a camera and its OpenCV camera -> base transform."""
        view_matrix = self._call(pybullet.computeViewMatrix, camera.eye, camera.target, camera.up)
        projection_matrix = self._call(
            pybullet.computeProjectionMatrixFOV, camera.fov_deg, camera.width / camera.height, camera.near, camera.far
        )
        # OpenGL view matrix maps base -> GL camera (x right, y up, z backward); flip y, z for OpenCV.
        gl_camera_to_base = np.linalg.inv(np.asarray(view_matrix, dtype=np.float64).reshape(4, 4).T)
        return view_matrix, projection_matrix, gl_camera_to_base @ np.diag([1.0, -1.0, -1.0, 1.0])

    def _render(self, bodies: list[_Body]) -> Rendering:
        return self._render_through(self.spec.camera, self._view_matrix, self._projection_matrix, self._camera_to_base, bodies)

    def _render_through(self, camera: CameraSpec, view_matrix, projection_matrix, camera_to_base: np.ndarray,
                        bodies: list[_Body]) -> Rendering:
        rgba, buffer, segmentation = self._camera_image(camera, view_matrix, projection_matrix)
        return self._rendering(camera, camera_to_base, rgba, buffer, segmentation, bodies)

    def _camera_image(self, camera: CameraSpec, view_matrix, projection_matrix,
                      client: PybulletClient | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TinyRenderer's RGBA, depth buffer and body ids (-1: nothing) of a camera, each (H, W[, 4])."""
        _, _, rgba, depth_buffer, segmentation = (client or self)._call(
            pybullet.getCameraImage,
            camera.width,
            camera.height,
            view_matrix,
            projection_matrix,
            renderer=pybullet.ER_TINY_RENDERER,
        )
        shape = (camera.height, camera.width)
        return (np.asarray(rgba, dtype=np.uint8).reshape(*shape, 4), np.asarray(depth_buffer, dtype=np.float64).reshape(shape),
                np.asarray(segmentation, dtype=np.int64).reshape(shape))

    def _rendering(self, camera: CameraSpec, camera_to_base: np.ndarray, rgba: np.ndarray, buffer: np.ndarray,
                   segmentation: np.ndarray, bodies: list[_Body]) -> Rendering:
        color = rgba[:, :, :3].copy()
        near, far = camera.near, camera.far
        depth = far * near / (far - (far - near) * buffer)
        depth[buffer >= 1.0] = 0.0  # the far plane: nothing there
        # Map body ids (-1 = nothing) to indices into ``bodies`` with a lookup table.
        lookup = np.full(max([self._table_id, *(body.body_id for body in bodies)]) + 2, -1, dtype=np.int32)
        lookup[[body.body_id + 1 for body in bodies]] = np.arange(len(bodies), dtype=np.int32)
        labels = lookup[segmentation + 1]
        return Rendering(
            color=color,
            depth=depth.astype(np.float32),
            intrinsics=camera.intrinsics,
            camera_to_base=camera_to_base.copy(),
            labels=labels,
            object_names=tuple(body.name for body in bodies),
        )


# -- loading a described scene into another client (the grasp simulator's) ---------------


def urdf_path(urdf: str) -> str:
    path = Path(urdf)
    if not path.is_absolute():
        return str(PYBULLET_DATA / path)
    if is_standing(urdf) and not path.is_file():
        # A scene recorded by another checkout or install (a dataset's scene description
        # names the standing shape's file where it was): the shape ships with this one.
        return str(STANDING_DIR / path.name)
    return str(path)


def load_table(client: int) -> int:
    """Load the table into a PyBullet client where every scene has it; its body id.

    Turned 90° so the long side runs left-right in front of the robot.
    """
    return pybullet.loadURDF(
        urdf_path(TABLE_URDF),
        [*TABLE_CENTER_XY, 0.0],
        _yaw_quaternion(math.pi / 2),
        useFixedBase=True,
        physicsClientId=client,
    )


def load_scene_objects(client: int, description: SceneDescription) -> dict[str, int]:
    """Load a description's objects into a PyBullet client at their poses and with their physics; name -> body id.

    ``SceneObject.position``/``orientation`` are the URDF base-link frame, which is
    what ``loadURDF`` places (PyBullet then reports the inertial frame).
    """
    bodies = {}
    for obj in description.objects:
        body_id = pybullet.loadURDF(
            urdf_path(obj.urdf), obj.position, obj.orientation, globalScaling=obj.scale, physicsClientId=client
        )
        apply_dynamics(client, body_id, obj.mass, obj.lateral_friction, obj.inertia_diagonal)
        bodies[obj.name] = body_id
    return bodies
