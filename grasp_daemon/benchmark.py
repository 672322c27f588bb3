"""``grasp-daemon benchmark``: clear simulated tables with the real pipeline and count what lifts.

Each scene is a seeded PyBullet tabletop.  A round renders the camera, runs the
daemon's own pipeline (the same plugins and config, in this process), executes
the best pose on an object that still has attempts left, and removes the object
from the camera's scene when it was lifted — a table-clearing robot.  A scene
ends when it is clear, when every object left has used its ``max_attempts``, or
when the detector proposes nothing for the objects left.
"""

from __future__ import annotations

import math
import resource
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pydantic import BaseModel
from tqdm import tqdm

from grasp_daemon.config import DaemonConfig, resolve
from grasp_daemon.pipeline import Pipeline
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.camera import frame_payload
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene, parse_object_spec
from grasp_daemon.types import ExecutionResult, GraspPose, PipelineResult, StageLatency

LATENCY_STAGES = ("background", "segmentation", "detector", "filter", "executor", "total")


class LatencySummary(BaseModel):
    p50: float
    p95: float
    max: float


class BenchmarkReport(BaseModel):
    """The JSON ``benchmark --json`` writes (issue 3's field list, plus context)."""

    detector: str
    objects: str
    scenes: int
    objects_per_scene: int
    seed: int
    max_attempts: int
    attempts: int
    successes: int
    objects_total: int
    first_attempt_success_rate: float
    success_rate: float
    success_rate_ci95: tuple[float, float]
    clearance_rate: float
    attempts_per_object: float
    latency_ms: dict[str, LatencySummary]
    peak_rss_mb: float
    failures: dict[str, int]
    wall_time_s: float
    cpu_time_s: float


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
    objects: tuple[str, ...]
    attempts: list[ExecutionResult] = field(default_factory=list)
    first_attempt: dict[str, bool] = field(default_factory=dict)
    cleared: bool = False
    gave_up: str = ""


def target_object(pose: GraspPose, perceived: PipelineResult, labels: np.ndarray, names: tuple[str, ...]) -> str | None:
    """The object a pose is aimed at: the object most pixels of its segment show (ground truth)."""
    segments = {segment.segment_id: segment for segment in perceived.segmentation.segments}
    segment = segments.get(pose.segment_id)
    if segment is None:
        return None
    shown = labels[segment.pixels[:, 1], segment.pixels[:, 0]]
    shown = shown[shown >= 0]
    if shown.size == 0:
        return None
    return names[int(np.bincount(shown).argmax())]


class Benchmark:
    def __init__(self, config: DaemonConfig, object_spec: str, scenes: int, objects_per_scene: int, seed: int,
                 max_attempts: int, width: int = 320, height: int = 240, source: str = "<benchmark>"):
        parse_object_spec(object_spec)  # refuse a bad SPEC before any work
        self.config = config
        self.resolved = resolve(config, registered_stages(make_plugin_manager()), source)
        self.object_spec = object_spec
        self.scenes = scenes
        self.objects_per_scene = objects_per_scene
        self.seed = seed
        self.max_attempts = max_attempts
        self.width, self.height = width, height
        self.latency: dict[str, list[float]] = defaultdict(list)

    def run(self, progress: bool = False) -> BenchmarkReport:
        started, cpu_started = time.monotonic(), time.process_time()
        outcomes = []
        seeds = scene_seeds(self.seed, self.scenes)
        with tqdm(total=self.scenes, unit="scene", desc=f"benchmark {self.config.detector}", disable=not progress) as bar:
            for scene_seed in seeds:
                outcomes.append(self._clear_table(scene_seed))
                bar.update()
                bar.set_postfix(lifted=sum(r.success for o in outcomes for r in o.attempts),
                                attempts=sum(len(o.attempts) for o in outcomes))
        return self._report(outcomes, time.monotonic() - started, time.process_time() - cpu_started)

    def _clear_table(self, scene_seed: int) -> SceneOutcome:
        spec = SceneSpec.from_object_spec(self.object_spec, self.objects_per_scene, scene_seed,
                                          camera=CameraSpec(width=self.width, height=self.height))
        pipeline = Pipeline.build(self.resolved)  # fresh stage state per scene, as a restarted robot
        frame_id = 0
        with TabletopScene(spec) as scene:
            outcome = SceneOutcome(objects=scene.object_names)
            tries: Counter[str] = Counter()
            try:
                background = decode_frame(frame_payload(scene.render_background(), frame_id, time.time_ns(), "16UC1", True, None))
                pipeline.perceive(background)
                while scene.object_names:
                    open_objects = {name for name in scene.object_names if tries[name] < self.max_attempts}
                    if not open_objects:
                        outcome.gave_up = "attempts used up"
                        break
                    frame_id += 1
                    rendering = scene.render()
                    frame = decode_frame(frame_payload(rendering, frame_id, time.time_ns(), "16UC1", False, scene.scene_description()))
                    perceived = pipeline.perceive(frame)
                    aimed = [
                        (pose, target) for pose in perceived.message.poses  # best first
                        if (target := target_object(pose, perceived, rendering.labels, rendering.object_names)) in open_objects
                    ]
                    if not aimed:
                        outcome.gave_up = "no grasp on the objects left"
                        break
                    targets = {pose.grasp_key(): target for pose, target in aimed}
                    # The executor skips grasps that already failed here and runs the best other one.
                    executed = pipeline.execute(_only(perceived, [pose for pose, _ in aimed]))
                    for name, value in {**perceived.message.latency_ms, "executor": executed.executor_ms or 0.0}.items():
                        self.latency[name].append(value)
                    if not executed.executions:
                        outcome.gave_up = "every grasp proposed was tried"
                        break
                    for result in executed.executions:  # one, unless max_attempts_per_frame says more
                        target = targets[result.pose.grasp_key()]
                        if result.success and result.object_name in scene.object_names:
                            target = result.object_name  # the simulator knows what it lifted
                        outcome.attempts.append(result)
                        tries[target] += 1
                        outcome.first_attempt.setdefault(target, result.success)
                        if result.success:
                            scene.remove_object(target)
                outcome.cleared = not scene.object_names
            finally:
                pipeline.close()
        return outcome

    def _report(self, outcomes: list[SceneOutcome], wall_s: float, cpu_s: float) -> BenchmarkReport:
        attempts = [result for outcome in outcomes for result in outcome.attempts]
        successes = sum(result.success for result in attempts)
        objects_total = sum(len(outcome.objects) for outcome in outcomes)
        first_successes = sum(sum(outcome.first_attempt.values()) for outcome in outcomes)
        failures = Counter(result.reason for result in attempts if not result.success)
        # Objects never attempted count as failures of the detector: it found no grasp on them.
        never_tried = sum(len(outcome.objects) - len(outcome.first_attempt) for outcome in outcomes if not outcome.cleared)
        if never_tried:
            failures["no_grasp"] += never_tried
        latency = {
            name: LatencySummary(p50=summary.p50_ms, p95=summary.p95_ms, max=summary.max_ms)
            for name in LATENCY_STAGES
            if (values := self.latency.get(name)) and (summary := StageLatency.of(values))
        }
        return BenchmarkReport(
            detector=self.config.detector,
            objects=self.object_spec,
            scenes=self.scenes,
            objects_per_scene=self.objects_per_scene,
            seed=self.seed,
            max_attempts=self.max_attempts,
            attempts=len(attempts),
            successes=successes,
            objects_total=objects_total,
            first_attempt_success_rate=round(first_successes / objects_total, 4) if objects_total else 0.0,
            success_rate=round(successes / len(attempts), 4) if attempts else 0.0,
            success_rate_ci95=wilson_interval(successes, len(attempts)),
            clearance_rate=round(sum(o.cleared for o in outcomes) / len(outcomes), 4) if outcomes else 0.0,
            attempts_per_object=round(len(attempts) / objects_total, 3) if objects_total else 0.0,
            latency_ms=latency,
            peak_rss_mb=round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            failures=dict(sorted(failures.items())),
            wall_time_s=round(wall_s, 2),
            cpu_time_s=round(cpu_s, 2),
        )


def _only(perceived: PipelineResult, poses: list[GraspPose]) -> PipelineResult:
    """The perception result with just these poses, for the executor."""
    return replace(perceived, message=perceived.message.model_copy(update={"poses": poses}))


def format_table(report: BenchmarkReport) -> str:
    rows = [
        ("detector", report.detector),
        ("objects", f"{report.objects} ({report.scenes} scenes x {report.objects_per_scene}, seed {report.seed})"),
        ("attempts", f"{report.attempts} ({report.successes} lifted, max {report.max_attempts} per object)"),
        ("success rate", f"{report.success_rate:.1%}  95% CI [{report.success_rate_ci95[0]:.1%}, {report.success_rate_ci95[1]:.1%}]"),
        ("first-attempt success", f"{report.first_attempt_success_rate:.1%} of {report.objects_total} objects"),
        ("tables cleared", f"{report.clearance_rate:.1%}"),
        ("attempts per object", f"{report.attempts_per_object:.2f}"),
        ("failures", ", ".join(f"{k} {v}" for k, v in report.failures.items()) or "none"),
    ]
    rows += [(f"latency {name} ms", f"p50 {s.p50:.1f}  p95 {s.p95:.1f}  max {s.max:.1f}") for name, s in report.latency_ms.items()]
    rows += [("peak RSS", f"{report.peak_rss_mb:.0f} MB"), ("time", f"{report.wall_time_s:.1f} s wall, {report.cpu_time_s:.1f} s CPU")]
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def write_report(report: BenchmarkReport, path: Path) -> None:
    path.write_text(report.model_dump_json(indent=2) + "\n")
