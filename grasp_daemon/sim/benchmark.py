"""``grasp-daemon benchmark``: clear simulated tables with the real pipeline and count what lifts.

Each scene is a seeded tabletop of a scenario (``grasp_daemon.sim.scenarios``).  A
round renders the camera, runs the daemon's own pipeline (the same plugins and
config, in this process; the stages see the frame without the simulator's
``scene``) and hands the executor the poses as the daemon publishes them (best
first, after the grasp filter and the safety gate, nothing else): it executes as a
robot would, whatever a pose is aimed at.  The world as that grasp left it is the
next scene: a lifted object is carried away, pushed or toppled ones stay where
they came to rest, and ones knocked off the table are gone (and counted so).
With a cell error (``--calibration-error``, ``--intrinsics-error``) the frames tell
the daemon a camera calibration off from the one the scene is rendered and executed
in (:mod:`grasp_daemon.sim.cell_error`).  With ``--sensor`` every frame goes through a depth
sensor model (:mod:`grasp_daemon.sim.sensors`, noise seeded by the scene seed and frame id) that
sees the true scene; the cell error then changes only what the frame tells.  The ``graspable``
ceiling is physics and does not depend on either.

Only after execution does the judge look at the ground truth, to book the attempt:
the object most pixels of the pose's segment show, when it shows an object in at
least half of them.  A pose aimed at the table, at empty space or at a phantom
segment is an attempt that fails (``aimed_at_nothing``).  A scene ends when it is
clear, when the detector proposes nothing, when the executor runs nothing (the
``pybullet`` executor does not repeat a grasp that failed in the same world), or
when the scene's attempts reach ``max_attempts`` times the objects placed.

Figures are per object placed (not per object attempted), each with a 95 %
Wilson interval: an object the detector never proposes for counts against it,
and so does every object of a scene in which a stage raised (``failed_scene``).
A pose aimed at one object that lifts another is a failure of that pose for the
object aimed at (``lifted_another_object``); the other leaves the table unlifted.

The ``graspable`` ceiling of a set of scenes is the physics search of
``grasp_daemon.sim.graspable`` or any policy's lift of the object at its first
attempt while it lay as placed (:func:`with_ceiling`); objects only a policy lifted
are the search's misses (``ceiling_misses``).
"""

from __future__ import annotations

import importlib
import json
import math
import multiprocessing
import resource
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pydantic import BaseModel
from tqdm import tqdm

from grasp_daemon.config import DaemonConfig, resolve
from grasp_daemon.pipeline import TIMED_STAGES, Pipeline
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.camera import frame_payload
from grasp_daemon.sim.cell_error import CellError, as_told
from grasp_daemon.sim.classes import object_class
from grasp_daemon.sim.scenarios import SCENARIOS, scenario_scene_spec
from grasp_daemon.sim.scene import CameraSpec, TabletopScene, object_category, parse_object_spec
from grasp_daemon.sim.sensors import DEFAULT_SENSOR, SENSORS, command_sensor, frame_rng
from grasp_daemon.types import ExecutionResult, GraspPose, PipelineResult, SceneObject, StageLatency

LATENCY_STAGES = (*TIMED_STAGES, "total")
DEFAULT_SCENES = 100  # a rate over ~300 objects is about ±5 points
GRASPABLE = "graspable"  # the reference ceiling's name in comparisons
DOCS_BEGIN, DOCS_END = "<!-- judge:begin -->", "<!-- judge:end -->"


@dataclass
class ObjectOutcome:
    """What happened to one placed object over a scene."""

    name: str
    category: str
    proposed: bool = False  # some pose (after the filter) was aimed at it
    attempts: int = 0
    first_attempt: str | None = None  # "lifted" or the failure reason; None: never attempted
    fate: str = "on_table"  # lifted | knocked_off_table | taken_by_another_grasp | on_table | failed_scene
    object_class: str | None = None  # its true class (class objects and the mug), for sorting accuracy
    placed_in: str | None = None  # the bin it landed in when lifted (executor bins)
    scene_seed: int = 0
    first_attempt_as_placed: bool = False  # its first attempt found it where it was placed (not pushed or toppled)


class LatencySummary(BaseModel):
    p50: float
    p95: float
    max: float


class Rates(BaseModel):
    """The per-object figures of a set of objects (all of a run, or one category)."""

    objects: int
    first_attempt_success_rate: float
    first_attempt_ci95: tuple[float, float]
    lifted_per_object: float
    lifted_per_object_ci95: tuple[float, float]
    abstention_rate: float
    abstention_ci95: tuple[float, float]
    attempts: int
    successes: int
    success_rate: float
    success_rate_ci95: tuple[float, float]
    attempts_per_lifted: float | None
    knocked_off: int
    graspable_rate: float | None = None
    graspable_ci95: tuple[float, float] | None = None
    normalised_first_attempt: float | None = None


class BenchmarkReport(BaseModel):
    """The JSON ``benchmark --json`` writes for one detector and one scenario."""

    detector: str
    scenario: str
    objects: str
    scenes: int
    objects_per_scene: int  # the scenario's most (or --objects-per-scene)
    seed: int
    max_attempts: int
    attempts: int
    successes: int
    objects_total: int
    first_attempt_success_rate: float
    first_attempt_ci95: tuple[float, float]
    lifted_per_object: float
    lifted_per_object_ci95: tuple[float, float]
    abstention_rate: float
    abstention_ci95: tuple[float, float]
    success_rate: float
    success_rate_ci95: tuple[float, float]
    clearance_rate: float
    attempts_per_object: float
    attempts_per_lifted: float | None
    knocked_off: int
    graspable_rate: float | None = None
    graspable_ci95: tuple[float, float] | None = None
    normalised_first_attempt: float | None = None
    by_category: dict[str, Rates]
    latency_ms: dict[str, LatencySummary]
    peak_rss_mb: float
    ceiling_misses: int | None = None  # graspable objects only a policy lifted, not the search
    ceiling_missed: list[str] = []  # those objects, "SCENE_SEED/NAME"
    failures: dict[str, int]  # failed attempts by reason, plus never_proposed, knocked_off_table and failed_scene objects
    workers: int
    wall_time_s: float
    cpu_time_s: float  # all processes
    # With executor bins (config/sorting.yaml): lifted objects of a known class that landed in the bin
    # taking that class, over lifted objects of a known class.  None without bins.
    sorting_accuracy: float | None = None
    sorting_ci95: tuple[float, float] | None = None
    sorted_right: int | None = None
    sorted_lifted: int | None = None
    failed_scenes: dict[int, str] = {}  # scene seed -> the error that stopped it; its objects still count, not lifted
    ceiling_search: dict[int, dict[str, bool]] | None = None  # scene seed -> object -> the search lifted it
    placed: list[ObjectOutcome] = []  # every object placed, for joining runs (with_ceiling, paired comparisons)
    calibration_error: CellError | None = None  # the told camera calibration's error; None: told the truth
    sensor: str = DEFAULT_SENSOR  # the depth sensor model the frames went through (grasp_daemon.sim.sensors)
    # The calibration accuracy the daemon was configured for (gripper.pose_uncertainty): translation m, rotation °.
    pose_uncertainty: tuple[float, float] = (0.0, 0.0)


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion (sound at 0 and 1, unlike the normal one)."""
    if trials == 0:
        return (0.0, 1.0)
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (round(max(0.0, centre - half), 4), round(min(1.0, centre + half), 4))


def scene_seeds(seed: int, scenes: int) -> list[int]:
    """Independent per-scene seeds from one seed: the same on every machine."""
    return [int(child.generate_state(1)[0]) for child in np.random.SeedSequence(seed).spawn(scenes)]


@dataclass
class SceneOutcome:
    scene_seed: int
    objects: dict[str, ObjectOutcome]
    attempt_reasons: list[str] = field(default_factory=list)  # "lifted" or why the attempt failed its target
    cleared: bool = False
    gave_up: str = ""
    latency: dict[str, list[float]] = field(default_factory=dict)
    cpu_time_s: float = 0.0
    peak_rss_mb: float = 0.0
    error: str = ""  # why the scene stopped early: a stage or the simulator raised (its objects still count)


def target_object(pose: GraspPose, perceived: PipelineResult, labels: np.ndarray, names: tuple[str, ...]) -> str | None:
    """The object a pose is aimed at (ground truth, for booking only): the object most pixels of its segment
    show, when that object fills at least half the segment; None for the table, empty space or a phantom."""
    segments = {segment.segment_id: segment for segment in perceived.segmentation.segments}
    segment = segments.get(pose.segment_id)
    if segment is None or len(segment.pixels) == 0:
        return None
    shown = labels[segment.pixels[:, 1], segment.pixels[:, 0]]
    counts = np.bincount(shown[shown >= 0])
    if counts.size == 0 or 2 * counts.max() < len(shown):
        return None
    return names[int(counts.argmax())]


@dataclass(frozen=True)
class SceneJob:
    """One scene to clear: everything a worker process needs."""

    config_json: str
    source: str
    scenario: str
    object_spec: str
    objects_per_scene: int | None
    max_attempts: int
    width: int
    height: int
    scene_seed: int
    plugins: tuple[str, ...] = ()  # modules of extra stage plugins (importable by name in the worker)
    cell_error: CellError | None = None  # the frames tell the daemon a calibration this far off; None: the truth
    sensor: str = DEFAULT_SENSOR  # the depth sensor model every frame goes through


_RESOLVED: dict[tuple[str, str, tuple[str, ...]], object] = {}  # per process: config -> resolved config


def plugin_manager(plugins: tuple[str, ...] = ()):
    """The daemon's plugins plus the modules named in ``plugins`` (``benchmark --plugin``)."""
    return make_plugin_manager(tuple(importlib.import_module(name) for name in plugins))


def _resolved(job: SceneJob):
    key = (job.config_json, job.source, job.plugins)
    if key not in _RESOLVED:
        config = DaemonConfig.model_validate_json(job.config_json)
        _RESOLVED[key] = resolve(config, registered_stages(plugin_manager(job.plugins)), job.source)
    return _RESOLVED[key]


def record_attempt(objects: dict[str, ObjectOutcome], target: str | None, result: ExecutionResult,
                   as_placed: bool = False) -> str:
    """Book one executed grasp for the object it was aimed at; returns ``lifted`` or why it failed.

    A pose aimed at no object on the table is ``aimed_at_nothing``.  Lifting another object is a
    failure of the pose (``lifted_another_object``); the object it lifted leaves the table without
    counting as lifted (``taken_by_another_grasp``).  ``as_placed``: the target still lay where it
    was placed when this attempt began.
    """
    if result.success and result.object_name in objects:
        objects[result.object_name].placed_in = result.placed_in
    if target not in objects:
        if result.success and result.object_name in objects:
            objects[result.object_name].fate = "taken_by_another_grasp"
        return "aimed_at_nothing"
    aimed_at = objects[target]
    aimed_at.attempts += 1
    if result.success and result.object_name == target:
        reason = "lifted"
        aimed_at.fate = "lifted"
    elif result.success:
        reason = "lifted_another_object"
        if result.object_name in objects:
            objects[result.object_name].fate = "taken_by_another_grasp"
    else:
        reason = result.reason
    if aimed_at.first_attempt is None:
        aimed_at.first_attempt = reason
        aimed_at.first_attempt_as_placed = as_placed
    return reason


def lies_as_placed(now: SceneObject, placed: SceneObject, tolerance_m: float = 0.005, tolerance_deg: float = 5.0) -> bool:
    """Whether an object is still where the scene put it (within a few millimetres and degrees)."""
    moved = float(np.linalg.norm(np.subtract(now.position, placed.position)))
    alignment = min(1.0, abs(float(np.dot(now.orientation, placed.orientation))))
    return moved <= tolerance_m and math.degrees(2 * math.acos(alignment)) <= tolerance_deg


def clear_table(job: SceneJob) -> SceneOutcome:
    """Clear one scene with the pipeline; runs in a worker process.  A scene in which a stage or the
    simulator raises ends there with its ``error``: what it lifted stays lifted, the rest ``failed_scene``."""
    cpu_started = time.process_time()
    outcome = SceneOutcome(job.scene_seed, {})
    try:
        spec = scenario_scene_spec(job.scenario, job.object_spec, job.scene_seed,
                                   CameraSpec(width=job.width, height=job.height), count=job.objects_per_scene)
        # Until the scene is built its objects are the spec's (spares may yet replace some).
        outcome.objects = {f"object_{index}": ObjectOutcome(f"object_{index}", object_category(entry.urdf),
                                                            scene_seed=job.scene_seed)
                           for index, entry in enumerate(spec.entries()[:len(spec.objects)])}
        pipeline = Pipeline.build(_resolved(job))  # fresh stage state per scene, as a restarted robot
        try:
            with TabletopScene(spec) as scene:
                placed = {obj.name: obj for obj in scene.scene_description().objects}
                outcome.objects = {
                    name: ObjectOutcome(name, object_category(obj.urdf), object_class=object_class(obj.urdf),
                                        scene_seed=job.scene_seed)
                    for name, obj in placed.items()
                }
                _clear(scene, pipeline, job, outcome, placed)
        finally:
            pipeline.close()
    except Exception as error:  # any failure of the simulator or a stage in this one scene
        outcome.error = f"{type(error).__name__}: {error}"
        for obj in outcome.objects.values():
            if obj.fate == "on_table":
                obj.fate = "failed_scene"
    outcome.cpu_time_s = time.process_time() - cpu_started
    outcome.peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return outcome


def _clear(scene: TabletopScene, pipeline: Pipeline, job: SceneJob, outcome: SceneOutcome,
           placed: dict[str, SceneObject]) -> None:
    """The rounds of one scene: perceive, execute what the daemon publishes, book it, apply its consequences."""
    objects = outcome.objects
    latency: dict[str, list[float]] = defaultdict(list)
    outcome.latency = latency
    budget = job.max_attempts * len(objects)
    attempts = 0
    frame_id = 0
    sensor = command_sensor(job.sensor, job.width, job.height)
    background = decode_frame(frame_payload(
        as_told(scene.render_background(sensor, frame_rng(job.scene_seed, frame_id)), job.cell_error, job.scene_seed),
        frame_id, time.time_ns(), "16UC1", True, None))
    pipeline.perceive(background)
    while scene.object_names:
        if attempts >= budget:
            outcome.gave_up = "attempts used up"
            break
        frame_id += 1
        rendering = scene.render(sensor, frame_rng(job.scene_seed, frame_id))  # labels: the truth of its pixels
        description = scene.scene_description()
        # The daemon is told the cell's calibration; the executor works in the true world (the description).
        frame = decode_frame(frame_payload(as_told(rendering, job.cell_error, job.scene_seed), frame_id, time.time_ns(),
                                           "16UC1", False, description))
        perceived = pipeline.perceive(frame)
        targets = {pose.grasp_key(): target_object(pose, perceived, rendering.labels, rendering.object_names)
                   for pose in perceived.message.poses}
        for target in targets.values():
            if target in objects:
                objects[target].proposed = True
        if not perceived.message.poses:
            outcome.gave_up = "no grasp proposed"
            break
        executed = pipeline.execute(perceived)  # the daemon's poses as published, best first
        for name, value in {**perceived.message.latency_ms, "executor": executed.executor_ms or 0.0}.items():
            latency[name].append(value)
        if not executed.executions:
            outcome.gave_up = "every grasp proposed was tried"
            break
        now = {obj.name: obj for obj in description.objects}
        for result in executed.executions:  # one, unless max_attempts_per_frame says more
            attempts += 1
            target = targets.get(result.pose.grasp_key())
            as_placed = target in now and lies_as_placed(now[target], placed[target])
            outcome.attempt_reasons.append(record_attempt(objects, target, result, as_placed))
        last = executed.executions[-1]
        if last.world_after is not None:
            left = scene.apply_world(last.world_after)  # the consequences of the grasp
        elif last.success and last.object_name in scene.object_names:
            scene.remove_object(last.object_name)
            left = [last.object_name]
        else:
            left = []
        for name in left:
            if objects[name].fate == "on_table":
                objects[name].fate = "knocked_off_table"
    outcome.cleared = not scene.object_names


def run_jobs(function, jobs: list, workers: int, progress: bool, desc: str) -> list:
    """``function`` over ``jobs`` in ``workers`` spawned processes (as ``dataset generate``), in job order."""
    results = []
    with tqdm(total=len(jobs), unit="scene", desc=desc, disable=not progress) as bar:
        if workers <= 1:
            for job in jobs:
                results.append(function(job))
                bar.update()
        else:
            with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
                for result in pool.imap(function, jobs, chunksize=1):
                    results.append(result)
                    bar.update()
    return results


class Benchmark:
    def __init__(self, config: DaemonConfig, object_spec: str, scenes: int = DEFAULT_SCENES,
                 objects_per_scene: int | None = None, seed: int = 0, max_attempts: int = 3, width: int = 320,
                 height: int = 240, source: str = "<benchmark>", *, scenario: str = "sparse", workers: int = 1,
                 plugins: tuple[str, ...] = (), cell_error: CellError | None = None, sensor: str = DEFAULT_SENSOR):
        """``objects_per_scene=None`` keeps the scenario's count; ``plugins`` names modules of extra stage
        plugins (a detector of one's own, not installed as a package); ``cell_error``: the frames tell the
        daemon a camera calibration this far off, drawn per scene (:mod:`grasp_daemon.sim.cell_error`);
        ``sensor``: the depth sensor model the frames go through (:mod:`grasp_daemon.sim.sensors`)."""
        parse_object_spec(object_spec)  # refuse a bad SPEC before any work
        if sensor not in SENSORS:
            raise ValueError(f"unknown sensor {sensor!r}: choose from {', '.join(SENSORS)}")
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}: choose from {', '.join(SCENARIOS)}")
        self.config = config
        self.plugins = tuple(plugins)
        resolve(config, registered_stages(plugin_manager(self.plugins)), source)  # refuse a bad config before any work
        self.source = source
        self.object_spec = object_spec
        self.scenario = scenario
        self.scenes = scenes
        self.objects_per_scene = objects_per_scene
        self.seed = seed
        self.max_attempts = max_attempts
        self.width, self.height = width, height
        self.workers = workers
        self.cell_error = cell_error
        self.sensor = sensor

    def jobs(self) -> list[SceneJob]:
        return [
            SceneJob(self.config.model_dump_json(), self.source, self.scenario, self.object_spec, self.objects_per_scene,
                     self.max_attempts, self.width, self.height, scene_seed, self.plugins, self.cell_error,
                     self.sensor)
            for scene_seed in scene_seeds(self.seed, self.scenes)
        ]

    def run(self, progress: bool = False, graspable: dict[int, dict[str, bool]] | None = None) -> BenchmarkReport:
        """Clear every scene; ``graspable`` (the search's verdicts: scene seed -> object -> lifted) adds the
        ceiling and the normalised figures."""
        started, cpu_started = time.monotonic(), time.process_time()
        outcomes = run_jobs(clear_table, self.jobs(), self.workers, progress,
                            f"benchmark {self.config.detector} {self.scenario}")
        cpu_s = time.process_time() - cpu_started + (sum(o.cpu_time_s for o in outcomes) if self.workers > 1 else 0.0)
        return self._report(outcomes, time.monotonic() - started, cpu_s, graspable)

    def _report(self, outcomes: list[SceneOutcome], wall_s: float, cpu_s: float,
                graspable: dict[int, dict[str, bool]] | None) -> BenchmarkReport:
        placed = [replace(obj, scene_seed=outcome.scene_seed) for outcome in outcomes for obj in outcome.objects.values()]
        reasons = [reason for outcome in outcomes for reason in outcome.attempt_reasons]
        failures = Counter(reason for reason in reasons if reason != "lifted")
        failures["never_proposed"] = sum(not obj.proposed for obj in placed)
        failures["knocked_off_table"] = sum(obj.fate == "knocked_off_table" for obj in placed)
        failures["failed_scene"] = sum(obj.fate == "failed_scene" for obj in placed)
        unaimed = len(reasons) - sum(obj.attempts for obj in placed)  # attempts aimed at nothing
        overall, by_category, misses = _figures(placed, _union(graspable, [placed]), graspable, unaimed)
        latency: dict[str, list[float]] = defaultdict(list)
        for outcome in outcomes:
            for name, values in outcome.latency.items():
                latency[name].extend(values)
        summaries = {
            name: LatencySummary(p50=summary.p50_ms, p95=summary.p95_ms, max=summary.max_ms)
            for name in LATENCY_STAGES
            if (values := latency.get(name)) and (summary := StageLatency.of(values))
        }
        objects_total = len(placed)
        sorting = sorting_figures(placed, self._bin_of_class())
        peak = max([o.peak_rss_mb for o in outcomes] + [resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024])
        return BenchmarkReport(
            detector=self.config.detector,
            scenario=self.scenario,
            objects=self.object_spec,
            scenes=self.scenes,
            objects_per_scene=self.objects_per_scene or SCENARIOS[self.scenario].objects[1],
            seed=self.seed,
            max_attempts=self.max_attempts,
            attempts=overall.attempts,
            successes=overall.successes,
            objects_total=objects_total,
            first_attempt_success_rate=overall.first_attempt_success_rate,
            first_attempt_ci95=overall.first_attempt_ci95,
            lifted_per_object=overall.lifted_per_object,
            lifted_per_object_ci95=overall.lifted_per_object_ci95,
            abstention_rate=overall.abstention_rate,
            abstention_ci95=overall.abstention_ci95,
            success_rate=overall.success_rate,
            success_rate_ci95=overall.success_rate_ci95,
            clearance_rate=round(sum(o.cleared for o in outcomes) / len(outcomes), 4) if outcomes else 0.0,
            attempts_per_object=round(overall.attempts / objects_total, 3) if objects_total else 0.0,
            attempts_per_lifted=overall.attempts_per_lifted,
            knocked_off=overall.knocked_off,
            graspable_rate=overall.graspable_rate,
            graspable_ci95=overall.graspable_ci95,
            normalised_first_attempt=overall.normalised_first_attempt,
            ceiling_misses=None if misses is None else len(misses),
            ceiling_missed=misses or [],
            by_category=by_category,
            latency_ms=summaries,
            peak_rss_mb=round(peak, 1),
            failures=dict(sorted(failures.items())),
            workers=self.workers,
            wall_time_s=round(wall_s, 2),
            cpu_time_s=round(cpu_s, 2),
            ceiling_search=graspable,
            placed=placed,
            failed_scenes={outcome.scene_seed: outcome.error for outcome in outcomes if outcome.error},
            calibration_error=self.cell_error,
            sensor=self.sensor,
            pose_uncertainty=(self.config.gripper.pose_uncertainty.translation_m,
                              self.config.gripper.pose_uncertainty.rotation_deg),
            **sorting,
        )

    def _bin_of_class(self) -> dict[str, str]:
        """Class -> the name of the bin taking it, from the executor's params (empty without bins)."""
        params = resolve(self.config, registered_stages(plugin_manager(self.plugins)), self.source).stage_params["executor"]
        return {name: bin_spec.name for bin_spec in getattr(params, "bins", ()) for name in bin_spec.classes}


def sorting_figures(placed: list[ObjectOutcome], bin_of_class: dict[str, str]) -> dict:
    """Sorting accuracy (lifted objects in their class's bin / lifted objects of a known class) and its
    Wilson interval; empty without bins."""
    if not bin_of_class:
        return {}
    lifted = [obj for obj in placed if obj.fate == "lifted" and obj.object_class is not None]
    right = sum(obj.placed_in is not None and obj.placed_in == bin_of_class.get(obj.object_class) for obj in lifted)
    return {"sorting_accuracy": _rate(right, len(lifted)), "sorting_ci95": wilson_interval(right, len(lifted)),
            "sorted_right": right, "sorted_lifted": len(lifted)}


def _rate(count: int, total: int) -> float:
    return round(count / total, 4) if total else 0.0


def object_rates(placed: list[ObjectOutcome], graspable: dict[int, dict[str, bool]] | None = None,
                 unaimed_attempts: int = 0) -> Rates:
    """The figures of these placed objects, every rate over the objects placed; ``unaimed_attempts``
    (aimed at no object) count in the attempts and the success rate."""
    total = len(placed)
    first = sum(obj.first_attempt == "lifted" for obj in placed)
    lifted = sum(obj.fate == "lifted" for obj in placed)
    abstained = sum(not obj.proposed for obj in placed)
    attempts = sum(obj.attempts for obj in placed) + unaimed_attempts
    graspable_rate = graspable_ci = normalised = None
    if graspable is not None and placed and all(obj.name in graspable.get(obj.scene_seed, {}) for obj in placed):
        liftable = [obj for obj in placed if graspable[obj.scene_seed][obj.name]]
        graspable_rate, graspable_ci = _rate(len(liftable), total), wilson_interval(len(liftable), total)
        first_of_liftable = sum(obj.first_attempt == "lifted" for obj in liftable)
        normalised = round(first_of_liftable / len(liftable), 4) if liftable else None
    return Rates(
        objects=total,
        first_attempt_success_rate=_rate(first, total),
        first_attempt_ci95=wilson_interval(first, total),
        lifted_per_object=_rate(lifted, total),
        lifted_per_object_ci95=wilson_interval(lifted, total),
        abstention_rate=_rate(abstained, total),
        abstention_ci95=wilson_interval(abstained, total),
        attempts=attempts,
        successes=lifted,
        success_rate=_rate(lifted, attempts),
        success_rate_ci95=wilson_interval(lifted, attempts),
        attempts_per_lifted=round(attempts / lifted, 3) if lifted else None,
        knocked_off=sum(obj.fate == "knocked_off_table" for obj in placed),
        graspable_rate=graspable_rate,
        graspable_ci95=graspable_ci,
        normalised_first_attempt=normalised,
    )


def lifted_as_placed(obj: ObjectOutcome) -> bool:
    """A policy's proof that the object is graspable: lifted at its first attempt, where it was placed."""
    return obj.first_attempt == "lifted" and obj.first_attempt_as_placed


def _union(search: dict[int, dict[str, bool]] | None, runs: list[list[ObjectOutcome]]) -> dict[int, dict[str, bool]] | None:
    """The ceiling: the search's verdict or any run's lift at the first attempt as placed; None without a search."""
    if search is None:
        return None
    union = {seed: dict(scene) for seed, scene in search.items()}
    for placed in runs:
        for obj in placed:
            if lifted_as_placed(obj) and obj.name in union.get(obj.scene_seed, {}):
                union[obj.scene_seed][obj.name] = True
    return union


def _figures(placed: list[ObjectOutcome], union: dict[int, dict[str, bool]] | None,
             search: dict[int, dict[str, bool]] | None, unaimed: int) -> tuple[Rates, dict[str, Rates], list[str] | None]:
    """(overall rates, rates by category, the graspable objects only a policy lifted) against ``union``."""
    by_category: dict[str, list[ObjectOutcome]] = defaultdict(list)
    for obj in placed:
        by_category[obj.category].append(obj)
        if obj.category.startswith("standing/"):
            by_category["standing"].append(obj)
    misses = None
    if union is not None and search is not None:
        misses = sorted(f"{seed}/{name}" for seed, scene in union.items() for name, graspable in scene.items()
                        if graspable and not search.get(seed, {}).get(name, False))
    return (object_rates(placed, union, unaimed),
            {name: object_rates(members, union) for name, members in sorted(by_category.items())}, misses)


def with_ceiling(reports: list[BenchmarkReport]) -> list[BenchmarkReport]:
    """The reports with one ceiling per set of scenes (scenario, objects, scenes, seed): every search's
    verdict (a wider grasp filter searches more approaches) or any report's lift at the first attempt as placed.
    Reports without a search keep their figures.  Neither the calibration error nor the sensor is part of the
    key: what can be lifted is physics, the same scenes whatever the daemon saw or was told."""
    groups: dict[tuple, list[BenchmarkReport]] = defaultdict(list)
    for report in reports:
        groups[(report.scenario, report.objects, report.scenes, report.seed, report.objects_per_scene)].append(report)
    joined: dict[int, BenchmarkReport] = {}
    for members in groups.values():
        searches = [r.ceiling_search for r in members if r.ceiling_search is not None]
        if not searches:
            continue
        search: dict[int, dict[str, bool]] = {}
        for verdicts in searches:
            for seed, scene in verdicts.items():
                merged = search.setdefault(seed, {})
                for name, lifted in scene.items():
                    merged[name] = merged.get(name, False) or lifted
        union = _union(search, [r.placed for r in members])
        for report in members:
            unaimed = report.attempts - sum(obj.attempts for obj in report.placed)
            overall, by_category, misses = _figures(report.placed, union, search, unaimed)
            joined[id(report)] = report.model_copy(update={
                "graspable_rate": overall.graspable_rate, "graspable_ci95": overall.graspable_ci95,
                "normalised_first_attempt": overall.normalised_first_attempt, "by_category": by_category,
                "ceiling_misses": len(misses), "ceiling_missed": misses, "ceiling_search": search})
    return [joined.get(id(report), report) for report in reports]


@dataclass(frozen=True)
class Ceiling:
    """The graspable search over a run's scenes: scene seed -> object -> liftable, and its rates."""

    verdicts: dict[int, dict[str, bool]]
    rates: Rates
    by_category: dict[str, Rates]
    wall_time_s: float


def graspable_ceiling(config: DaemonConfig, scenario: str, object_spec: str, scenes: int, seed: int,
                      objects_per_scene: int | None, cache_dir: Path, compute: bool, workers: int = 1,
                      progress: bool = False, source: str = "<benchmark>") -> Ceiling | None:
    """The graspable verdicts of these scenes from the cache; with ``compute`` the missing ones are searched
    (and cached) first.  None when the cache lacks some scene and ``compute`` is off."""
    from grasp_daemon.sim.graspable import GraspableCache, GraspableJob, search_scene

    parse_object_spec(object_spec)
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}: choose from {', '.join(SCENARIOS)}")
    resolved = resolve(config.model_copy(update={"executor": "pybullet"}), registered_stages(make_plugin_manager()), source)
    sim_params = resolved.stage_params["executor"].sim_params()
    settings = {"simulator": sim_params.model_dump(mode="json"), "filter": config.grasp_filter.model_dump(mode="json"),
                "max_opening": config.gripper.max_opening, "objects_per_scene": objects_per_scene}
    cache = GraspableCache(cache_dir, scenario, object_spec, settings)
    seeds = scene_seeds(seed, scenes)
    started = time.monotonic()
    missing = [scene_seed for scene_seed in seeds if cache.get(scene_seed) is None]
    if missing and not compute:
        return None
    if missing:
        jobs = [GraspableJob(scenario, object_spec, scene_seed, sim_params.model_dump_json(), config.grasp_filter.model_dump_json(),
                             config.gripper.max_opening, objects_per_scene) for scene_seed in missing]
        for scene_seed, verdicts in zip(missing, run_jobs(search_scene, jobs, workers, progress, f"graspable {scenario}")):
            cache.put(scene_seed, verdicts)
        cache.save()
    stored = {scene_seed: cache.get(scene_seed) for scene_seed in seeds}
    verdicts = {scene_seed: {name: v.lifted for name, v in scene.items()} for scene_seed, scene in stored.items()}
    by_category: dict[str, list[bool]] = defaultdict(list)
    for scene in stored.values():
        for v in scene.values():
            by_category[v.category].append(v.lifted)
            if v.category.startswith("standing/"):
                by_category["standing"].append(v.lifted)
    everything = [lifted for scene in verdicts.values() for lifted in scene.values()]
    return Ceiling(verdicts, _ceiling_rates(everything),
                   {name: _ceiling_rates(members) for name, members in sorted(by_category.items())},
                   round(time.monotonic() - started, 2))


def _ceiling_rates(lifted: list[bool]) -> Rates:
    """The graspable reference as a policy: it lifts, at its first attempt, what some grasp lifts."""
    total, liftable = len(lifted), sum(lifted)
    ci = wilson_interval(liftable, total)
    return Rates(objects=total, first_attempt_success_rate=_rate(liftable, total), first_attempt_ci95=ci,
                 lifted_per_object=_rate(liftable, total), lifted_per_object_ci95=ci, abstention_rate=0.0,
                 abstention_ci95=wilson_interval(0, total), attempts=total, successes=liftable,
                 success_rate=_rate(liftable, total), success_rate_ci95=ci, attempts_per_lifted=None, knocked_off=0,
                 graspable_rate=_rate(liftable, total), graspable_ci95=ci,
                 normalised_first_attempt=1.0 if liftable else None)


def _only(perceived: PipelineResult, poses: list[GraspPose]) -> PipelineResult:
    """The perception result with just these poses, for the executor."""
    return replace(perceived, message=perceived.message.model_copy(update={"poses": poses}))


def _percent(value: float | None) -> str:
    return "—" if value is None else f"{value:.1%}"


def _interval(ci: tuple[float, float] | None) -> str:
    return "" if ci is None else f" [{ci[0]:.1%}, {ci[1]:.1%}]"


def policy_name(report: BenchmarkReport) -> str:
    """The report's policy for tables: the detector, with the sensor it saw through, the cell error it
    was told through and the pose uncertainty it was configured for, when they are not the ideal camera,
    the truth and none."""
    error = report.calibration_error
    seen = [] if report.sensor == DEFAULT_SENSOR else [f"{report.sensor} sensor"]
    told = [] if error is None else [error.label]
    translation_m, rotation_deg = report.pose_uncertainty
    tolerated = [] if (translation_m, rotation_deg) == (0.0, 0.0) else \
        [f"pose_uncertainty {translation_m * 1000:g} mm, {rotation_deg:g}°"]
    notes = seen + told + tolerated
    return f"`{report.detector}`" + (f" ({'; '.join(notes)})" if notes else "")


def format_table(report: BenchmarkReport) -> str:
    rows = [
        ("detector", report.detector),
        ("scenario", report.scenario),
        ("sensor", report.sensor),
        ("objects", f"{report.objects} ({report.scenes} scenes, {report.objects_total} objects, seed {report.seed})"),
        ("first-attempt success", f"{report.first_attempt_success_rate:.1%}{_interval(report.first_attempt_ci95)} of objects placed"),
        ("lifted per object", f"{report.lifted_per_object:.1%}{_interval(report.lifted_per_object_ci95)}"),
        ("abstention", f"{report.abstention_rate:.1%}{_interval(report.abstention_ci95)} (never proposed for)"),
        ("success rate", f"{report.success_rate:.1%}{_interval(report.success_rate_ci95)} of {report.attempts} attempts (max {report.max_attempts} per object)"),
        ("graspable", f"{_percent(report.graspable_rate)}{_interval(report.graspable_ci95)}"
                      + ("" if report.graspable_rate is None else f"; normalised first-attempt {_percent(report.normalised_first_attempt)}")
                      + ("" if report.ceiling_misses is None else f"; {report.ceiling_misses} only a policy lifted")),
        ("tables cleared", f"{report.clearance_rate:.1%}"),
        ("attempts per lifted", "—" if report.attempts_per_lifted is None else f"{report.attempts_per_lifted:.2f}"),
        ("failures", ", ".join(f"{k} {v}" for k, v in report.failures.items() if v) or "none"),
    ]
    if report.calibration_error is not None:
        rows.insert(3, ("calibration error", f"{report.calibration_error.label} (told vs true, direction drawn per scene)"))
    if report.failed_scenes:
        rows.append(("scenes that failed", f"{len(report.failed_scenes)} of {report.scenes}, their objects not lifted: "
                     + "; ".join(f"seed {seed}: {error}" for seed, error in report.failed_scenes.items())))
    if report.sorting_accuracy is not None:
        rows.append(("sorted into right bin", f"{report.sorting_accuracy:.1%}{_interval(report.sorting_ci95)}: "
                                               f"{report.sorted_right} of {report.sorted_lifted} lifted"))
    rows += [(f"  {name}", f"first {r.first_attempt_success_rate:.1%}, lifted {r.lifted_per_object:.1%}, abstained "
              f"{r.abstention_rate:.1%} of {r.objects}") for name, r in report.by_category.items()]
    rows += [(f"latency {name} ms", f"p50 {s.p50:.1f}  p95 {s.p95:.1f}  max {s.max:.1f}") for name, s in report.latency_ms.items()]
    rows += [("peak RSS", f"{report.peak_rss_mb:.0f} MB"),
             ("time", f"{report.wall_time_s:.1f} s wall, {report.cpu_time_s:.1f} s CPU, {report.workers} worker(s)")]
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def comparison_markdown(reports: list[BenchmarkReport], graspable: dict[str, Rates] | None = None,
                        scenarios: list[str] | None = None) -> str:
    """One table of every (scenario, policy): the graspable ceiling first, then the detectors.

    The ceiling row is the reports' joint ceiling (:func:`with_ceiling`: search or any policy's lift), with
    how many objects only a policy lifted; ``graspable`` (the search's rates) stands in where no report has one."""
    lines = [
        "| scenario | policy | first attempt [95% CI] | lifted per object | abstention | success per attempt | "
        "normalised | attempts per lifted | knocked off | failed scenes | time (wall / CPU) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario in scenarios or list(dict.fromkeys(report.scenario for report in reports)):
        judged = next((r for r in reports if r.scenario == scenario and r.graspable_rate is not None), None)
        search = (graspable or {}).get(scenario)
        if judged is not None:
            misses = f"; {judged.ceiling_misses} of {judged.objects_total} only a policy lifted" \
                if judged.ceiling_misses is not None else ""
            lines.append(f"| {scenario} | **{GRASPABLE}** (ceiling{misses}) | {judged.graspable_rate:.1%}"
                         f"{_interval(judged.graspable_ci95)} | — | — | — | 100% | — | — | — | — |")
        elif search is not None:
            lines.append(f"| {scenario} | **{GRASPABLE}** (search) | {search.graspable_rate:.1%}"
                         f"{_interval(search.graspable_ci95)} | — | — | — | 100% | — | — | — | — |")
        for report in (r for r in reports if r.scenario == scenario):
            lines.append(
                f"| {scenario} | {policy_name(report)} | {report.first_attempt_success_rate:.1%}{_interval(report.first_attempt_ci95)} "
                f"| {report.lifted_per_object:.1%} | {report.abstention_rate:.1%} | {report.success_rate:.1%} "
                f"| {_percent(report.normalised_first_attempt)} "
                f"| {'—' if report.attempts_per_lifted is None else f'{report.attempts_per_lifted:.2f}'} "
                f"| {report.knocked_off} | {len(report.failed_scenes)} | {report.wall_time_s:.0f} s / {report.cpu_time_s:.0f} s |"
            )
    categories = sorted({name for report in reports for name in report.by_category})
    if categories:
        lines += ["", "First-attempt success by object category (objects placed in brackets):", "",
                  "| scenario | policy | " + " | ".join(categories) + " |", "|---|---|" + "---|" * len(categories)]
        for report in reports:
            cells = []
            for name in categories:
                rates = report.by_category.get(name)
                cells.append("—" if rates is None else f"{rates.first_attempt_success_rate:.0%} ({rates.objects})")
            lines.append(f"| {report.scenario} | {policy_name(report)} | " + " | ".join(cells) + " |")
    failed = [(report, seed, error) for report in reports for seed, error in report.failed_scenes.items()]
    if failed:
        lines += ["", "Scenes in which a stage raised (their objects count, not lifted):", ""]
        lines += [f"- {report.scenario} {policy_name(report)} seed {seed}: {error}" for report, seed, error in failed]
    return "\n".join(lines) + "\n"


def write_reports(reports: list[BenchmarkReport], path: Path) -> None:
    """One report as an object (the single-run format), several as a list."""
    if len(reports) == 1:
        path.write_text(reports[0].model_dump_json(indent=2) + "\n")
    else:
        path.write_text(json.dumps([report.model_dump(mode="json") for report in reports], indent=2) + "\n")


def write_report(report: BenchmarkReport, path: Path) -> None:
    write_reports([report], path)


def replace_docs_section(text: str, section: str) -> str:
    """``text`` with what is between the judge markers replaced by ``section`` (appended when absent)."""
    block = f"{DOCS_BEGIN}\n{section.rstrip()}\n{DOCS_END}"
    if DOCS_BEGIN in text and DOCS_END in text:
        head, rest = text.split(DOCS_BEGIN, 1)
        return head + block + rest.split(DOCS_END, 1)[1]
    return text.rstrip() + "\n\n" + block + "\n"
