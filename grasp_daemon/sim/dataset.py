"""``grasp-daemon dataset generate``: labelled grasps from simulated tabletops.

For every scene (a seeded :class:`~grasp_daemon.sim.scene.TabletopScene`) the
camera renders the empty table and the scene; a
:class:`~grasp_daemon.sim.gripper.GraspSimulator` is built from the scene's
ground-truth description; for every object many candidate grasps are sampled
around what the camera sees of it and each is executed from the same saved
start state.  The outcome (``lifted`` or the failure's reason) is the label.

Candidates (:class:`SamplingParams`) are biased towards plausible grasps but
keep hard negatives:

* approach: straight down for ``top_down_share`` of them, else tilted
  ``min_tilt_deg``..``max_tilt_deg`` from vertical towards a random azimuth;
* position: an anchor on the object (the centroid of its visible points, or
  a random visible point, or — hard negatives — pushed 2-5 cm beside it),
  jittered across the approach; the grasp centre (between the fingertips) goes
  ``depth_range`` past where the approach line enters the object's visible
  surface, and no lower than ``min_clearance`` above the table;
* rotation about the approach: near the minor or the major axis of the
  object's visible points (projected across the approach), or uniform;
* width: the object's extent along the closing axis within the fingers' slab,
  plus a margin; or too narrow (collides on the way down); or too wide.

Output, in ``DIR`` (``docs/dataset.md``):

* the Cornell grasping dataset's layout (:mod:`grasp_daemon.formats.cornell`): per
  scene a colour PNG, a float32 depth TIFF, a PCD point cloud, positive and
  negative rectangles (the image footprint of the near-top-down grasps,
  approach within ``rectangle_max_tilt_deg`` of vertical; tilted grasps are in
  the 6-DoF labels only), a background image, and the mapping files;
* ``grasps/pcdNNNN.npz`` + ``grasps/pcdNNNN.json``: every executed grasp's
  6-DoF pose, width, success and reason, with each object's visible cloud
  (points and normals in the base frame), plain arrays (``np.load(...,
  allow_pickle=False)``) and JSON metadata;
* ``dataset.json``: the arguments, parameters, and per-image counts.

With a cell error (``spec.cell_error``, :mod:`grasp_daemon.sim.cell_error`) everything the
dataset records of the camera is as a miscalibrated cell would have it: the clouds, the
candidates sampled on them, the rectangles and the written calibration use the told
``camera_to_base`` and intrinsics; the grasps are executed in the true world.

With a sensor (``spec.sensor``, :mod:`grasp_daemon.sim.sensors`) the colour, depth and background
are what that depth sensor model measures of the true scene (noise seeded by the scene seed), and
the clouds, candidates and rectangles come from that depth; ``dataset.json`` names the sensor.

Scenes run in parallel worker processes (spawned; each takes whole scenes
with its own PyBullet DIRECT clients).  A scene's seed comes from
:func:`~grasp_daemon.sim.benchmark.scene_seeds`, files are numbered by scene index,
and no file holds a time, so the same arguments give byte-identical files
whatever the number of workers.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import shlex
import time
import zipfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from grasp_daemon.formats import cornell
from grasp_daemon.formats.npz import write_npz
from grasp_daemon.geometry import angle_from_vertical, estimate_normals, perpendicular_basis, transform_points
from grasp_daemon.perception.camera import backproject, project
from grasp_daemon.sim.benchmark import scene_seeds
from grasp_daemon.sim.cell_error import CellError, as_told
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, parse_object_spec
from grasp_daemon.sim.sensors import DEFAULT_SENSOR, command_sensor, frame_rng, sensor_spec
from grasp_daemon.types import ExecutionReason, SceneDescription, SceneObject

log = logging.getLogger(__name__)

FORMAT = "grasp-daemon/dataset/1"
GRASPS_FOLDER = "grasps"
INDEX_FILE = "dataset.json"
REASONS: tuple[str, ...] = get_args(ExecutionReason)
POSITION_MODES = ("centroid", "surface", "beside")
WIDTH_MODES = ("fit", "narrow", "wide")
RECTANGLE_LABELS = {-1: "not a rectangle label", 0: "in pcdNNNNcneg.txt", 1: "in pcdNNNNcpos.txt"}
NORMAL_RADIUS = 0.015  # m, open3d normals of each object's own points (the stages use image-space normals instead)
NORMAL_MAX_NEIGHBOURS = 30
MIN_OBJECT_POINTS = 20  # objects the camera sees less of get no grasps


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SamplingParams(_Model):
    """How candidate grasps are drawn around an object (see the module doc)."""

    top_down_share: float = Field(default=0.5, ge=0, le=1, description="share approaching straight down")
    min_tilt_deg: float = Field(default=5.0, ge=0, le=80)
    max_tilt_deg: float = Field(default=35.0, ge=0, le=80, description="tilted approaches: up to this from vertical")
    centroid_share: float = Field(default=0.3, ge=0, le=1, description="anchored at the visible points' centroid")
    beside_share: float = Field(default=0.08, ge=0, le=1, description="anchored beside the object (hard negatives)")
    beside_offset: tuple[float, float] = Field(default=(0.02, 0.05), description="m, how far beside")
    position_jitter: float = Field(default=0.004, ge=0, description="m, std of the anchor across the approach")
    depth_range: tuple[float, float] = Field(
        default=(0.005, 0.04), description="m, fingertips past where the approach enters the visible surface"
    )
    min_clearance: float = Field(default=0.005, ge=0, description="m, fingertips at least this far above the table")
    minor_axis_share: float = Field(default=0.55, ge=0, le=1, description="closing axis near the minor axis")
    major_axis_share: float = Field(default=0.15, ge=0, le=1, description="closing axis near the major axis")
    axis_jitter_deg: float = Field(default=15.0, ge=0, description="std of the angle about the approach")
    margin_range: tuple[float, float] = Field(default=(0.004, 0.02), description="m, width over the extent")
    narrow_share: float = Field(default=0.12, ge=0, le=1, description="width below the extent")
    narrow_factor: tuple[float, float] = Field(default=(0.4, 0.85))
    wide_share: float = Field(default=0.1, ge=0, le=1, description="width well over the extent, up to max opening")
    slab_margin: float = Field(default=0.004, ge=0, description="m, added to half the finger width for the extent slab")
    min_width: float = Field(default=0.005, gt=0, description="m")
    rectangle_max_tilt_deg: float = Field(
        default=10.0, ge=0, le=45, description="grasps at most this far from vertical become Cornell rectangles"
    )

    @model_validator(mode="after")
    def _check(self) -> "SamplingParams":
        if self.min_tilt_deg > self.max_tilt_deg:
            raise ValueError("min_tilt_deg must not exceed max_tilt_deg")
        if self.centroid_share + self.beside_share > 1:
            raise ValueError("centroid_share + beside_share must be <= 1")
        if self.minor_axis_share + self.major_axis_share > 1:
            raise ValueError("minor_axis_share + major_axis_share must be <= 1")
        if self.narrow_share + self.wide_share > 1:
            raise ValueError("narrow_share + wide_share must be <= 1")
        for name in ("beside_offset", "depth_range", "margin_range", "narrow_factor"):
            low, high = getattr(self, name)
            if not 0 <= low <= high:
                raise ValueError(f"{name} must be (low, high) with 0 <= low <= high")
        return self


class DatasetSpec(_Model):
    """Everything that determines a generated dataset: the same spec gives the same files."""

    objects: str = Field(description="object SPEC, e.g. random:0-399")
    scenes: int = Field(ge=1, le=cornell.MAX_IMAGE_NUMBER + 1)
    seed: int = Field(default=0, ge=0)
    objects_per_scene: int = Field(default=1, ge=1, le=20)
    grasps_per_object: int = Field(default=100, ge=1, le=100000)
    width: int = Field(default=640, ge=16, le=4096)
    height: int = Field(default=480, ge=16, le=4096)
    sampling: SamplingParams = SamplingParams()
    cell_error: CellError | None = None  # the recorded calibration is this far off the true one; None: the truth
    sensor: str = DEFAULT_SENSOR  # the depth sensor model the images are seen through (grasp_daemon.sim.sensors)

    @model_validator(mode="after")
    def _check_objects(self) -> "DatasetSpec":
        parse_object_spec(self.objects)  # a bad SPEC fails before any work
        sensor_spec(self.sensor)  # so does an unknown sensor
        return self

    def command(self, out: Path) -> str | None:
        """The ``grasp-daemon dataset generate`` command that writes this dataset into ``out`` (with
        any ``--workers``); None when the sampling has settings the command line does not take."""
        if self.sampling != SamplingParams(top_down_share=self.sampling.top_down_share):
            return None
        return shlex.join([
            "grasp-daemon", "dataset", "generate", "--objects", self.objects, "--scenes", str(self.scenes), "--out", str(out),
            "--seed", str(self.seed), "--objects-per-scene", str(self.objects_per_scene),
            "--grasps-per-object", str(self.grasps_per_object), "--width", str(self.width), "--height", str(self.height),
            "--top-down-share", str(self.sampling.top_down_share),
            *(self.cell_error.options() if self.cell_error is not None else []),
            *(["--sensor", self.sensor] if self.sensor != DEFAULT_SENSOR else []),
        ])


# -- sampling ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Candidates:
    """Candidate grasps for one object, as arrays (one row each)."""

    position: np.ndarray  # (G, 3) base frame, centre between the fingertips
    approach: np.ndarray  # (G, 3) unit
    closing_axis: np.ndarray  # (G, 3) unit, perpendicular to approach
    width: np.ndarray  # (G,)
    position_mode: np.ndarray  # (G,) int8 index into POSITION_MODES
    width_mode: np.ndarray  # (G,) int8 index into WIDTH_MODES


def sample_candidates(
    rng: np.random.Generator,
    points: np.ndarray,
    count: int,
    table_height: float,
    params: SamplingParams,
    max_opening: float,
    finger_length: float,
    finger_width: float,
) -> Candidates:
    """``count`` candidate grasps around an object's visible points (base frame)."""
    points = np.asarray(points, dtype=np.float64)
    centroid = points.mean(axis=0)
    rows: dict[str, list] = {key: [] for key in ("position", "approach", "closing_axis", "width", "position_mode", "width_mode")}
    reach = finger_width / 2 + params.slab_margin
    for _ in range(count):
        # Approach.
        if rng.random() < params.top_down_share:
            tilt = 0.0
        else:
            tilt = math.radians(rng.uniform(params.min_tilt_deg, params.max_tilt_deg))
        azimuth = rng.uniform(0.0, 2 * math.pi)
        approach = np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), -math.cos(tilt)])
        across_1, across_2 = perpendicular_basis(approach)

        # Position: an anchor, the surface entry along the approach, then the depth.
        draw = rng.random()
        if draw < params.centroid_share:
            mode, anchor = 0, centroid.copy()
        else:
            mode, anchor = 1, points[rng.integers(len(points))].copy()
        anchor += params.position_jitter * (rng.normal() * across_1 + rng.normal() * across_2)
        if draw >= 1.0 - params.beside_share:
            mode = 2
            direction = rng.uniform(0.0, 2 * math.pi)
            anchor += rng.uniform(*params.beside_offset) * (math.cos(direction) * across_1 + math.sin(direction) * across_2)
        relative = points - anchor
        along = relative @ approach
        radial = np.linalg.norm(relative - along[:, None] * approach, axis=1)
        near = radial < reach
        entry = float(along[near].min()) if near.any() else float(along.min())
        position = anchor + approach * (entry + rng.uniform(*params.depth_range))
        lowest = table_height + params.min_clearance
        if position[2] < lowest:  # back along the approach (approach z < 0) until clear of the table
            position = position - approach * ((lowest - position[2]) / -approach[2])

        # Rotation about the approach.
        flat = relative @ np.column_stack([across_1, across_2])
        eigenvalues, eigenvectors = np.linalg.eigh(np.cov(flat.T) if len(flat) > 2 else np.eye(2))
        draw = rng.random()
        if draw < params.minor_axis_share:
            base = math.atan2(eigenvectors[1, 0], eigenvectors[0, 0])  # eigh: ascending, column 0 = minor
            angle = base + math.radians(rng.normal(0.0, params.axis_jitter_deg))
        elif draw < params.minor_axis_share + params.major_axis_share:
            base = math.atan2(eigenvectors[1, 1], eigenvectors[0, 1])
            angle = base + math.radians(rng.normal(0.0, params.axis_jitter_deg))
        else:
            angle = rng.uniform(0.0, math.pi)
        closing = math.cos(angle) * across_1 + math.sin(angle) * across_2
        side = np.cross(approach, closing)

        # Width: the extent along the closing axis of what lies between palm and fingertips.
        offset = points - position
        across = offset @ closing
        in_slab = (np.abs(offset @ side) < reach) & (offset @ approach <= 0.0) & (offset @ approach >= -finger_length)
        extent = 2.0 * float(np.abs(across[in_slab]).max()) if in_slab.any() else float(np.ptp(across))
        draw = rng.random()
        if draw < params.narrow_share:
            width_mode, width = 1, extent * rng.uniform(*params.narrow_factor)
        elif draw < params.narrow_share + params.wide_share:
            width_mode, width = 2, rng.uniform(min(extent + 0.02, max_opening), max_opening)
        else:
            width_mode, width = 0, extent + rng.uniform(*params.margin_range)
        width = float(np.clip(width, params.min_width, max_opening))

        rows["position"].append(position)
        rows["approach"].append(approach)
        rows["closing_axis"].append(closing)
        rows["width"].append(width)
        rows["position_mode"].append(mode)
        rows["width_mode"].append(width_mode)
    return Candidates(
        position=np.asarray(rows["position"], dtype=np.float64).reshape(-1, 3),
        approach=np.asarray(rows["approach"], dtype=np.float64).reshape(-1, 3),
        closing_axis=np.asarray(rows["closing_axis"], dtype=np.float64).reshape(-1, 3),
        width=np.asarray(rows["width"], dtype=np.float64),
        position_mode=np.asarray(rows["position_mode"], dtype=np.int8),
        width_mode=np.asarray(rows["width_mode"], dtype=np.int8),
    )


def grasp_rectangle(
    position: np.ndarray,
    closing_axis: np.ndarray,
    side_axis: np.ndarray,
    width: float,
    finger_width: float,
    intrinsics,
    camera_to_base: np.ndarray,
) -> np.ndarray:
    """The (4, 2) Cornell rectangle of a grasp: centre = the projected grasp position, long
    edge along the projected closing axis as long as the opening width is at that depth,
    short edge the finger width (vertex order: :mod:`grasp_daemon.formats.cornell`)."""
    ends = np.array([
        position,
        position - closing_axis * width / 2,
        position + closing_axis * width / 2,
        position - side_axis * finger_width / 2,
        position + side_axis * finger_width / 2,
    ])
    pixels = project(ends, intrinsics, camera_to_base)
    along = pixels[2] - pixels[1]
    return cornell.rectangle_corners(pixels[0], along, float(np.linalg.norm(along)), float(np.linalg.norm(pixels[4] - pixels[3])))


def _json_text(value: Any) -> str:
    return json.dumps(value, indent=1, allow_nan=False) + "\n"


# -- one scene (runs in a worker) ------------------------------------------------------


@dataclass(frozen=True)
class _SceneJob:
    number: int
    scene_seed: int
    spec: DatasetSpec
    out: str


@dataclass
class SceneSummary:
    """What one scene produced (the parent's progress and report; timings are not written anywhere)."""

    number: int
    scene_seed: int
    objects: list[str]
    urdfs: list[str]
    grasps: int = 0
    successes: int = 0
    reasons: Counter = field(default_factory=Counter)
    positive_rectangles: int = 0
    negative_rectangles: int = 0
    cpu_time_s: float = 0.0
    wall_time_s: float = 0.0
    grasp_cpu_time_s: float = 0.0


def _object_record(obj) -> dict[str, Any]:
    return {
        "name": obj.name,
        "urdf": obj.urdf,
        "scale": obj.scale,
        "position": list(obj.position),
        "orientation": list(obj.orientation),
        "aabb_min": list(obj.aabb_min),
        "aabb_max": list(obj.aabb_max),
    }


def generate_scene(number: int, scene_seed: int, spec: DatasetSpec, out: Path) -> SceneSummary:
    """Render, sample, execute and write one scene (image ``number``)."""
    from grasp_daemon.sim.gripper import GraspSimParams, GraspSimulator
    from grasp_daemon.sim.scene import TabletopScene
    from grasp_daemon.types import GraspPose

    wall_start, cpu_start = time.perf_counter(), time.process_time()
    params = spec.sampling
    scene_spec = SceneSpec.from_object_spec(
        spec.objects, spec.objects_per_scene, scene_seed, camera=CameraSpec(width=spec.width, height=spec.height)
    )
    sensor = command_sensor(spec.sensor, spec.width, spec.height)
    with TabletopScene(scene_spec) as scene:
        background = scene.render_background(sensor, frame_rng(scene_seed, 0))
        rendering = scene.render(sensor, frame_rng(scene_seed, 1))
        description = scene.scene_description()
    if tuple(obj.name for obj in description.objects) != rendering.object_names:
        raise RuntimeError(f"scene {number}: rendering and description list different objects")
    sim_params = GraspSimParams()
    gripper = sim_params.gripper
    told = as_told(rendering, spec.cell_error, scene_seed)  # what the cell believes; execution stays in the truth
    intrinsics, camera_to_base = told.intrinsics, told.camera_to_base
    camera_position = camera_to_base[:3, 3]
    height, width = rendering.depth.shape
    rng = np.random.default_rng([scene_seed, 2])  # its own stream (0 places objects, 1 picks them)

    summary = SceneSummary(number, scene_seed, [obj.name for obj in description.objects], [obj.urdf for obj in description.objects])
    columns: dict[str, list] = {key: [] for key in (
        "position", "orientation", "approach", "closing_axis", "width", "success", "reason", "object",
        "tilt_deg", "lift_height", "final_opening", "position_mode", "width_mode", "rectangle", "rectangle_label")}
    clouds: dict[str, list] = {"cloud_points": [], "cloud_normals": [], "cloud_pixels": [], "cloud_object": []}
    object_records = []
    positives, negatives = [], []
    simulator = GraspSimulator.from_scene_description(description, sim_params)
    try:
        for index, obj in enumerate(description.objects):
            mask = (rendering.labels == index) & (rendering.depth > 0)
            camera_points, pixels = backproject(rendering.depth, intrinsics, mask)
            points = transform_points(camera_to_base, camera_points)
            normals = estimate_normals(points, camera_position, NORMAL_RADIUS, NORMAL_MAX_NEIGHBOURS)
            clouds["cloud_points"].append(points)
            clouds["cloud_normals"].append(normals)
            clouds["cloud_pixels"].append(pixels)
            clouds["cloud_object"].append(np.full(len(points), index, dtype=np.int32))
            record = _object_record(obj) | {"visible_points": int(len(points)), "grasps": 0, "successes": 0}
            object_records.append(record)
            if len(points) < MIN_OBJECT_POINTS:
                log.warning("scene %d: %s shows only %d points, no grasps sampled", number, obj.name, len(points))
                continue
            candidates = sample_candidates(
                rng, points, spec.grasps_per_object, description.table_height, params,
                gripper.max_opening, gripper.finger_length, gripper.finger_width,
            )
            for row in range(len(candidates.width)):
                pose = GraspPose.from_axes(
                    candidates.position[row], candidates.approach[row], candidates.closing_axis[row],
                    width=float(candidates.width[row]), score=0.0, detector="dataset", frame_id=number,
                    stamp_ns=0, segment_id=index,
                )
                outcome = simulator.execute(pose)
                summary.grasp_cpu_time_s += outcome.cpu_time_s
                approach = np.asarray(pose.approach)
                closing = np.asarray(pose.closing_axis)
                tilt = math.degrees(angle_from_vertical(approach))
                rectangle = np.full((4, 2), np.nan)
                label = -1
                if tilt <= params.rectangle_max_tilt_deg:
                    corners = grasp_rectangle(np.asarray(pose.position), closing, np.cross(approach, closing),
                                              pose.width, gripper.finger_width, intrinsics, camera_to_base)
                    inside = (corners[:, 0] >= 0) & (corners[:, 0] <= width - 1) & (corners[:, 1] >= 0) & (corners[:, 1] <= height - 1)
                    if inside.all():
                        rectangle = corners
                        label = int(outcome.success)
                        (positives if outcome.success else negatives).append(corners)
                columns["position"].append(pose.position)
                columns["orientation"].append(pose.orientation)
                columns["approach"].append(pose.approach)
                columns["closing_axis"].append(pose.closing_axis)
                columns["width"].append(pose.width)
                columns["success"].append(outcome.success)
                columns["reason"].append(REASONS.index(outcome.reason))
                columns["object"].append(index)
                columns["tilt_deg"].append(tilt)
                columns["lift_height"].append(np.nan if outcome.lift_height is None else outcome.lift_height)
                columns["final_opening"].append(np.nan if outcome.final_opening is None else outcome.final_opening)
                columns["position_mode"].append(candidates.position_mode[row])
                columns["width_mode"].append(candidates.width_mode[row])
                columns["rectangle"].append(rectangle)
                columns["rectangle_label"].append(label)
                summary.grasps += 1
                summary.successes += int(outcome.success)
                summary.reasons[outcome.reason] += 1
                record["grasps"] += 1
                record["successes"] += int(outcome.success)
    finally:
        simulator.close()

    out = Path(out)
    # Cornell files.
    valid = rendering.depth > 0
    cloud_camera, cloud_pixels = backproject(rendering.depth, intrinsics, valid)
    cloud_index = cloud_pixels[:, 1].astype(np.int64) * width + cloud_pixels[:, 0]
    cornell.write_image(
        out, number, rendering.color, rendering.depth, transform_points(camera_to_base, cloud_camera),
        rendering.color[cloud_pixels[:, 1], cloud_pixels[:, 0]], cloud_index,
        np.asarray(positives).reshape(-1, 4, 2), np.asarray(negatives).reshape(-1, 4, 2),
    )
    cornell.write_background(out, number, background.color)
    summary.positive_rectangles, summary.negative_rectangles = len(positives), len(negatives)

    # 6-DoF labels.
    folder = out / GRASPS_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    stem = cornell.image_stem(number)
    dtypes = {"success": np.bool_, "reason": np.int8, "object": np.int32, "position_mode": np.int8,
              "width_mode": np.int8, "rectangle_label": np.int8}
    shapes = {"position": (3,), "orientation": (4,), "approach": (3,), "closing_axis": (3,), "rectangle": (4, 2)}
    arrays = {
        key: np.asarray(values, dtype=dtypes.get(key, np.float64)).reshape(-1, *shapes.get(key, ()))
        for key, values in columns.items()
    }
    arrays["cloud_points"] = np.concatenate(clouds["cloud_points"]).reshape(-1, 3) if clouds["cloud_points"] else np.zeros((0, 3))
    arrays["cloud_normals"] = np.concatenate(clouds["cloud_normals"]).reshape(-1, 3) if clouds["cloud_normals"] else np.zeros((0, 3))
    arrays["cloud_pixels"] = (np.concatenate(clouds["cloud_pixels"]).reshape(-1, 2) if clouds["cloud_pixels"]
                              else np.zeros((0, 2))).astype(np.int32)
    arrays["cloud_object"] = (np.concatenate(clouds["cloud_object"]) if clouds["cloud_object"]
                              else np.zeros(0)).astype(np.int32)
    write_npz(folder / f"{stem}.npz", arrays)
    metadata = {
        "format": FORMAT,
        "image": stem,
        "folder": cornell.image_folder(number),
        "scene_index": number,
        "scene_seed": scene_seed,
        "table_height": description.table_height,
        "objects": object_records,
        "camera": {
            "width": width,
            "height": height,
            "intrinsics": intrinsics.model_dump(),
            "camera_to_base": camera_to_base.tolist(),
        },
        "gripper": gripper.model_dump(),
        "reasons": list(REASONS),
        "position_modes": list(POSITION_MODES),
        "width_modes": list(WIDTH_MODES),
        "rectangle_labels": {str(key): value for key, value in RECTANGLE_LABELS.items()},
        "grasps": summary.grasps,
        "successes": summary.successes,
        "failures": {reason: summary.reasons[reason] for reason in REASONS if reason != "lifted" and summary.reasons[reason]},
        "positive_rectangles": summary.positive_rectangles,
        "negative_rectangles": summary.negative_rectangles,
    }
    (folder / f"{stem}.json").write_text(_json_text(metadata))
    summary.cpu_time_s = time.process_time() - cpu_start
    summary.wall_time_s = time.perf_counter() - wall_start
    return summary


def _run_job(job: _SceneJob) -> SceneSummary:
    try:
        return generate_scene(job.number, job.scene_seed, job.spec, Path(job.out))
    except Exception as exc:  # say which scene, across the process boundary
        raise RuntimeError(f"scene {job.number} (seed {job.scene_seed}) failed: {type(exc).__name__}: {exc}") from exc


# -- the whole dataset -----------------------------------------------------------------


@dataclass
class GenerationReport:
    spec: DatasetSpec
    out: Path
    workers: int
    scenes: list[SceneSummary]
    wall_time_s: float

    @property
    def grasps(self) -> int:
        return sum(scene.grasps for scene in self.scenes)

    @property
    def successes(self) -> int:
        return sum(scene.successes for scene in self.scenes)

    @property
    def reasons(self) -> Counter:
        total: Counter = Counter()
        for scene in self.scenes:
            total.update(scene.reasons)
        return total

    def format(self) -> str:
        grasps = self.grasps
        share = self.successes / grasps if grasps else 0.0
        rate = grasps / self.wall_time_s if self.wall_time_s > 0 else 0.0
        grasp_cpu = sum(scene.grasp_cpu_time_s for scene in self.scenes)
        scene_cpu = sum(scene.cpu_time_s for scene in self.scenes)
        lines = [
            f"wrote {len(self.scenes)} scenes to {self.out}",
            f"grasps {grasps}, lifted {self.successes} ({share:.1%})",
            "reasons: " + ", ".join(f"{reason} {count}" for reason, count in sorted(self.reasons.items())),
            f"rectangles: {sum(s.positive_rectangles for s in self.scenes)} positive, "
            f"{sum(s.negative_rectangles for s in self.scenes)} negative",
            f"{self.wall_time_s:.1f} s wall with {self.workers} worker(s): {rate:.1f} labelled grasps/s; "
            f"CPU {scene_cpu:.1f} s in scenes, {1000 * grasp_cpu / max(grasps, 1):.1f} ms per executed grasp",
        ]
        return "\n".join(lines)


def _dataset_files(out: Path) -> list[Path]:
    """Files a previous generate run may have left in ``out`` (only ours)."""
    found = [out / name for name in (INDEX_FILE, cornell.BACKGROUND_MAPPING, cornell.OBJECT_MAPPING)]
    found += sorted(out.glob("[0-9][0-9]/pcd[0-9][0-9][0-9][0-9]*"))
    found += sorted((out / cornell.BACKGROUND_FOLDER).glob("pcdb[0-9][0-9][0-9][0-9]r.png"))
    found += sorted((out / GRASPS_FOLDER).glob("pcd[0-9][0-9][0-9][0-9].*"))
    return [path for path in found if path.is_file()]


def prepare_output(out: Path, overwrite: bool) -> None:
    """Make ``out`` ready: new or empty, or (``overwrite``) a previous dataset whose files are removed."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ValueError(f"{out} is not empty; pass --overwrite to replace a dataset generated there")
        if not (out / INDEX_FILE).is_file():
            raise ValueError(f"{out} holds no {INDEX_FILE}: it does not look like a generated dataset, not touching it")
        for path in _dataset_files(out):
            path.unlink()
        for folder in [*out.glob("[0-9][0-9]"), out / cornell.BACKGROUND_FOLDER, out / GRASPS_FOLDER]:
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
    out.mkdir(parents=True, exist_ok=True)


def generate(spec: DatasetSpec, out: Path, workers: int = 1, progress: bool = False, overwrite: bool = False) -> GenerationReport:
    """Generate the dataset ``spec`` describes into ``out`` with ``workers`` processes."""
    from tqdm import tqdm

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out)
    prepare_output(out, overwrite)
    # Replaced when the run completes; until then it marks the directory as ours, so
    # ``--overwrite`` can clear what an interrupted run left behind.
    (out / INDEX_FILE).write_text(_json_text({"format": FORMAT, "status": "incomplete: generation did not finish"}))
    seeds = scene_seeds(spec.seed, spec.scenes)
    jobs = [_SceneJob(number, seed, spec, str(out)) for number, seed in enumerate(seeds)]
    started = time.perf_counter()
    summaries: list[SceneSummary] = []
    with tqdm(total=len(jobs), unit="scene", desc="dataset", disable=not progress) as bar:
        def done(summary: SceneSummary) -> None:
            summaries.append(summary)
            bar.update()
            grasps = sum(s.grasps for s in summaries)
            lifted = sum(s.successes for s in summaries)
            elapsed = time.perf_counter() - started
            bar.set_postfix(grasps=grasps, lifted=f"{lifted / max(grasps, 1):.0%}", rate=f"{grasps / max(elapsed, 1e-9):.1f}/s")

        if workers == 1:
            for job in jobs:
                done(_run_job(job))
        else:
            context = multiprocessing.get_context("spawn")
            with context.Pool(min(workers, len(jobs))) as pool:
                for summary in pool.imap_unordered(_run_job, jobs, chunksize=1):
                    done(summary)
    summaries.sort(key=lambda summary: summary.number)
    _write_index(spec, out, summaries)
    return GenerationReport(spec, out, workers, summaries, time.perf_counter() - started)


def _write_index(spec: DatasetSpec, out: Path, summaries: list[SceneSummary]) -> None:
    cornell.write_mappings(out, [(s.number, s.number, s.objects) for s in summaries])
    from grasp_daemon.sim.gripper import GraspSimParams

    reasons: Counter = Counter()
    for summary in summaries:
        reasons.update(summary.reasons)
    grasps = sum(s.grasps for s in summaries)
    successes = sum(s.successes for s in summaries)
    index = {
        "format": FORMAT,
        "status": "complete",
        "spec": spec.model_dump(mode="json"),
        "simulator": GraspSimParams().model_dump(mode="json"),
        "cornell": {
            "rectangle_vertex_order": "edges 0-1 and 2-3 along the closing axis (length = opening), 1-2 and 3-0 the "
                                      "finger plates; counter-clockwise as displayed (y down)",
            "cloud_units": "mm, robot base frame",
            "depth": "float32 metres along the optical axis, 0 = none",
        },
        "reasons": list(REASONS),
        "grasps": grasps,
        "successes": successes,
        "by_reason": {reason: reasons[reason] for reason in REASONS},
        "positive_rectangles": sum(s.positive_rectangles for s in summaries),
        "negative_rectangles": sum(s.negative_rectangles for s in summaries),
        "images": [
            {
                "image": cornell.image_stem(s.number),
                "folder": cornell.image_folder(s.number),
                "background": cornell.background_name(s.number),
                "scene_seed": s.scene_seed,
                "objects": [{"name": name, "urdf": urdf} for name, urdf in zip(s.objects, s.urdfs)],
                "grasps": s.grasps,
                "successes": s.successes,
                "positive_rectangles": s.positive_rectangles,
                "negative_rectangles": s.negative_rectangles,
            }
            for s in summaries
        ],
    }
    (out / INDEX_FILE).write_text(_json_text(index))


@dataclass(frozen=True)
class DatasetRecord:
    """What a generated dataset's ``dataset.json`` says produced it."""

    objects: str  # the object SPEC
    seeds: tuple[int, ...]  # the scene seeds, image by image
    command: str | None  # the ``dataset generate`` command that writes it; None: the command line cannot say


def read_dataset_record(directory: Path) -> DatasetRecord | None:
    """The record of the dataset in ``directory``; None when it has no complete ``dataset.json``
    with a valid spec (the real Cornell set, an interrupted run)."""
    try:
        index = json.loads((Path(directory) / INDEX_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(index, dict) or index.get("format") != FORMAT or index.get("status") != "complete":
        return None
    try:
        spec = DatasetSpec.model_validate(index.get("spec"))
    except ValueError:  # pydantic's ValidationError, or an object SPEC this checkout cannot load
        return None
    return DatasetRecord(spec.objects, tuple(int(image["scene_seed"]) for image in index.get("images", [])),
                         spec.command(Path(directory)))


# -- reading the 6-DoF labels back -----------------------------------------------------


@dataclass(frozen=True, eq=False)
class SceneGrasps:
    """The 6-DoF labels of one image (``grasps/pcdNNNN.npz`` + ``.json``), one row per executed grasp."""

    name: str  # pcdNNNN
    metadata: dict[str, Any]
    position: np.ndarray  # (G, 3) base frame, centre between the fingertips
    orientation: np.ndarray  # (G, 4) quaternion xyzw, gripper z = approach, x = closing axis
    approach: np.ndarray  # (G, 3)
    closing_axis: np.ndarray  # (G, 3)
    width: np.ndarray  # (G,) m
    success: np.ndarray  # (G,) bool
    reason: np.ndarray  # (G,) int8 index into REASONS
    object: np.ndarray  # (G,) int32 index into metadata["objects"]
    tilt_deg: np.ndarray  # (G,)
    lift_height: np.ndarray  # (G,) m, NaN when nothing was grasped
    final_opening: np.ndarray  # (G,) m, NaN when the fingers never closed
    position_mode: np.ndarray  # (G,) int8 index into POSITION_MODES
    width_mode: np.ndarray  # (G,) int8 index into WIDTH_MODES
    rectangle: np.ndarray  # (G, 4, 2) Cornell rectangle, NaN when not one
    rectangle_label: np.ndarray  # (G,) int8: 1 in cpos, 0 in cneg, -1 neither
    cloud_points: np.ndarray  # (P, 3) visible points of the objects, base frame
    cloud_normals: np.ndarray  # (P, 3) unit, towards the camera
    cloud_pixels: np.ndarray  # (P, 2) int32 (u, v)
    cloud_object: np.ndarray  # (P,) int32 index into metadata["objects"]

    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(obj["name"] for obj in self.metadata["objects"])

    def reason_names(self) -> list[str]:
        return [REASONS[code] for code in self.reason.tolist()]

    def object_cloud(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(points, normals) of object ``index``."""
        chosen = self.cloud_object == index
        return self.cloud_points[chosen], self.cloud_normals[chosen]

    def scene_description(self) -> SceneDescription:
        """The scene at its start state (table and objects), to execute grasps on it again."""
        fields = set(SceneObject.model_fields)
        return SceneDescription(
            seed=self.metadata.get("scene_seed"), table_height=self.metadata["table_height"],
            objects=[SceneObject(**{k: v for k, v in obj.items() if k in fields}) for obj in self.metadata["objects"]],
        )


_GRASP_COLUMNS = {
    "position": (np.float64, (3,)), "orientation": (np.float64, (4,)), "approach": (np.float64, (3,)),
    "closing_axis": (np.float64, (3,)), "width": (np.float64, ()), "success": (np.bool_, ()),
    "reason": (np.int8, ()), "object": (np.int32, ()), "tilt_deg": (np.float64, ()),
    "lift_height": (np.float64, ()), "final_opening": (np.float64, ()), "position_mode": (np.int8, ()),
    "width_mode": (np.int8, ()), "rectangle": (np.float64, (4, 2)), "rectangle_label": (np.int8, ()),
}
_CLOUD_COLUMNS = {
    "cloud_points": (np.float64, (3,)), "cloud_normals": (np.float64, (3,)),
    "cloud_pixels": (np.int32, (2,)), "cloud_object": (np.int32, ()),
}


def load_scene_grasps(npz_path: Path | str) -> SceneGrasps:
    """One image's 6-DoF labels; a malformed file raises ValueError naming it."""
    npz_path = Path(npz_path)
    json_path = npz_path.with_suffix(".json")
    for path in (npz_path, json_path):
        if not path.is_file():
            raise ValueError(f"{path}: missing")
    try:
        metadata = json.loads(json_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{json_path}: not JSON ({exc})") from None
    if metadata.get("format") != FORMAT:
        raise ValueError(f"{json_path}: format is {metadata.get('format')!r}, expected {FORMAT!r}")
    try:
        with np.load(npz_path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{npz_path}: not a readable .npz without pickle ({exc})") from None
    for columns in (_GRASP_COLUMNS, _CLOUD_COLUMNS):
        rows = None
        for name, (dtype, shape) in columns.items():
            if name not in arrays:
                raise ValueError(f"{npz_path}: no array {name!r}")
            array = arrays[name]
            if array.dtype != dtype or array.shape[1:] != shape:
                raise ValueError(f"{npz_path}: {name} is {array.dtype}{array.shape}, expected {np.dtype(dtype)}(N, *{shape})")
            if rows is not None and len(array) != rows:
                raise ValueError(f"{npz_path}: {name} has {len(array)} rows, the other columns {rows}")
            rows = len(array)
    objects = len(metadata.get("objects", []))
    for name in ("object", "cloud_object"):
        if len(arrays[name]) and not (0 <= arrays[name].min() and arrays[name].max() < objects):
            raise ValueError(f"{npz_path}: {name} indexes beyond the {objects} objects of {json_path.name}")
    if len(arrays["reason"]) and not (0 <= arrays["reason"].min() and arrays["reason"].max() < len(REASONS)):
        raise ValueError(f"{npz_path}: reason codes outside 0..{len(REASONS) - 1}")
    return SceneGrasps(name=npz_path.stem, metadata=metadata, **{name: arrays[name] for name in (*_GRASP_COLUMNS, *_CLOUD_COLUMNS)})


def load_grasp_labels(directory: Path | str) -> tuple[SceneGrasps, ...]:
    """Every image's 6-DoF labels of a generated dataset, in image order."""
    folder = Path(directory) / GRASPS_FOLDER
    paths = sorted(folder.glob("pcd[0-9][0-9][0-9][0-9].npz"))
    if not paths:
        raise ValueError(f"{folder}: no pcdNNNN.npz label files")
    return tuple(load_scene_grasps(path) for path in paths)
