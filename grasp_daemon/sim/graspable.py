"""The ceiling of the benchmark: can *any* grasp lift this object?  A physics search with ground truth.

For each object of a scene, grasps are sampled from its true collision hull as it
lies (the judge may look; a detector may not) within the grasp filter's limits:
top-down grasps closing across a dozen horizontal directions, narrowest first, at
two depths, then the best directions tilted either way by 25°.  Each runs in the
same :class:`~grasp_daemon.sim.gripper.GraspSimulator` the executor uses, from the
scene's start state; the search stops at the first grasp that lifts the object.
An object no sampled grasp lifts counts as not graspable: no detector is expected
to lift it, so a detector's first-attempt rate over the graspable rate is its
normalised score.

Results are cached on disk, one JSON file per (scenario, object SPEC, search
settings), holding each scene seed's verdicts: ``benchmark --graspable`` fills
it, every later run on those seeds reads it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_daemon.geometry import DOWN
from grasp_daemon.grasp_filter import GraspFilterConfig, drop_reason
from grasp_daemon.sim.gripper import GraspSimParams, GraspSimulator
from grasp_daemon.sim.meshes import collision_vertices
from grasp_daemon.sim.scene import CameraSpec, TabletopScene, object_category, urdf_path
from grasp_daemon.types import GraspPose, SceneDescription, SceneObject

SEARCH_VERSION = 1  # bump when the candidates change: old cache files are then ignored
DIRECTIONS = 12  # horizontal closing directions in [0, 180°)
BEST_DIRECTIONS = 4  # narrowest ones tried top-down at two depths and tilted
TILT_DEG = 25.0  # inside the filter's default 30° cone
OPENING_MARGIN = 0.01  # m added to the width across the fingers
TABLE_CLEARANCE = 0.008  # m between the fingertips and the table


@dataclass(frozen=True)
class GraspableVerdict:
    lifted: bool
    grasps_tried: int
    category: str = ""


def _rotate(vector: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation of ``vector`` about unit ``axis``."""
    return (vector * math.cos(angle) + np.cross(axis, vector) * math.sin(angle)
            + axis * (axis @ vector) * (1 - math.cos(angle)))


def candidate_grasps(obj: SceneObject, table_height: float, max_opening: float, finger_length: float,
                     grasp_filter: GraspFilterConfig) -> list[GraspPose]:
    """The grasps to try on one object, most promising first (all within the filter's limits)."""
    local = collision_vertices(urdf_path(obj.urdf), obj.scale)
    if local is None:  # no readable mesh: its bounding box stands in
        low, high = np.asarray(obj.aabb_min), np.asarray(obj.aabb_max)
        world = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    else:
        import pybullet

        rotation = np.asarray(pybullet.getMatrixFromQuaternion(obj.orientation)).reshape(3, 3)
        world = local @ rotation.T + np.asarray(obj.position)
    top = float(world[:, 2].max())
    floor = table_height + TABLE_CLEARANCE
    depths = [max(top - 0.5 * finger_length, floor), max(top - finger_length + 0.01, floor)]
    depths = [min(depth, top) for depth in depths]
    by_direction = []
    for angle in np.arange(DIRECTIONS) * math.pi / DIRECTIONS:
        closing = np.array([math.cos(angle), math.sin(angle), 0.0])
        across = np.array([-closing[1], closing[0], 0.0])
        slab = world[world[:, 2] >= depths[0]]
        if len(slab) == 0:
            slab = world
        along, side = slab @ closing, slab @ across
        width = float(along.max() - along.min())
        centre_xy = closing[:2] * (along.max() + along.min()) / 2 + across[:2] * (side.max() + side.min()) / 2
        by_direction.append((width, closing, centre_xy))
    by_direction.sort(key=lambda item: item[0])
    poses = []

    def add(position: np.ndarray, approach: np.ndarray, closing: np.ndarray, width: float) -> None:
        pose = GraspPose.from_axes(position, approach, closing, width=min(width + OPENING_MARGIN, max_opening),
                                   score=1.0, detector="graspable", frame_id=0, stamp_ns=0, segment_id=0)
        if width <= max_opening and drop_reason(pose, grasp_filter, max_opening) is None:
            poses.append(pose)

    best = by_direction[:BEST_DIRECTIONS]
    for width, closing, centre_xy in best:
        for depth in depths:
            add(np.array([*centre_xy, depth]), DOWN, closing, width)
    for width, closing, centre_xy in best:
        for sign in (1.0, -1.0):
            approach = _rotate(DOWN, closing, sign * math.radians(TILT_DEG))
            add(np.array([*centre_xy, depths[0]]), approach, closing, width)
    for width, closing, centre_xy in by_direction[BEST_DIRECTIONS:]:
        add(np.array([*centre_xy, depths[0]]), DOWN, closing, width)
    unique = {pose.grasp_key(): pose for pose in poses}
    return list(unique.values())


def search_graspable(description: SceneDescription, params: GraspSimParams, grasp_filter: GraspFilterConfig,
                     max_opening: float) -> dict[str, GraspableVerdict]:
    """Object name -> whether some sampled grasp lifts it from the scene's start state."""
    verdicts = {}
    with GraspSimulator.from_scene_description(description, params) as simulator:
        for obj in description.objects:
            tried = 0
            lifted = False
            for pose in candidate_grasps(obj, description.table_height, max_opening,
                                         params.gripper.finger_length, grasp_filter):
                tried += 1
                outcome = simulator.execute(pose, report_world=False)
                if outcome.success and outcome.object_name == obj.name:
                    lifted = True
                    break
            verdicts[obj.name] = GraspableVerdict(lifted, tried, object_category(obj.urdf))
    return verdicts


def default_cache_dir() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "grasp-daemon" / "graspable"


class GraspableCache:
    """Verdicts on disk: one JSON per (scenario, object SPEC, search settings), keyed by scene seed."""

    def __init__(self, folder: Path, scenario: str, object_spec: str, settings: dict):
        from grasp_daemon.sim.scenarios import SCENARIO_VERSION

        self.key = {"scenario": scenario, "objects": object_spec, "settings": settings, "version": SEARCH_VERSION,
                    "scenario_version": SCENARIO_VERSION}
        digest = hashlib.sha256(json.dumps(self.key, sort_keys=True).encode()).hexdigest()[:16]
        self.path = folder / f"{scenario}-{digest}.json"
        self._scenes: dict[str, dict[str, dict]] = {}
        if self.path.exists():
            try:
                stored = json.loads(self.path.read_text())
                if stored.get("key") == self.key:
                    self._scenes = stored["scenes"]
            except (OSError, ValueError, KeyError, TypeError):
                self._scenes = {}  # a damaged cache is recomputed, not trusted

    def get(self, scene_seed: int) -> dict[str, GraspableVerdict] | None:
        scene = self._scenes.get(str(scene_seed))
        if scene is None:
            return None
        return {name: GraspableVerdict(bool(v["lifted"]), int(v["grasps_tried"]), str(v.get("category", "")))
                for name, v in scene.items()}

    def put(self, scene_seed: int, verdicts: dict[str, GraspableVerdict]) -> None:
        self._scenes[str(scene_seed)] = {
            name: {"lifted": v.lifted, "grasps_tried": v.grasps_tried, "category": v.category} for name, v in verdicts.items()
        }

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        partial = self.path.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(json.dumps({"key": self.key, "scenes": self._scenes}, indent=1, sort_keys=True) + "\n")
        partial.replace(self.path)


@dataclass(frozen=True)
class GraspableJob:
    """One scene's search: everything a worker process needs."""

    scenario: str
    object_spec: str
    scene_seed: int
    params_json: str  # GraspSimParams
    filter_json: str  # GraspFilterConfig
    max_opening: float
    objects_per_scene: int | None = None


def search_scene(job: GraspableJob) -> dict[str, GraspableVerdict]:
    """Build the scenario's scene for the seed and search every object on it."""
    from grasp_daemon.sim.scenarios import scenario_scene_spec

    spec = scenario_scene_spec(job.scenario, job.object_spec, job.scene_seed, CameraSpec(width=32, height=24),
                               count=job.objects_per_scene)
    with TabletopScene(spec) as scene:
        description = scene.scene_description()
    return search_graspable(description, GraspSimParams.model_validate_json(job.params_json),
                            GraspFilterConfig.model_validate_json(job.filter_json), job.max_opening)
