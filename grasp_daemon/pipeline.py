"""One frame through the stages: (depth filter →) background → segmentation → classifier → detector → safety
gate → executor.

The safety gate (grasp_daemon/safety.py, which applies the grasp filter) is the last step before
publishing and runs again on whatever is handed to the executor, so no pose reaches either unchecked.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace

from grasp_daemon.config import ResolvedConfig
from grasp_daemon.grasping.ranking import rank_robustly
from grasp_daemon.perception.depth_filter import DepthFilterChain
from grasp_daemon.safety import SafetyGate
from grasp_daemon.stages import (
    BackgroundModel,
    Classifier,
    Detector,
    ExecutionInput,
    Executor,
    Segmenter,
)
from grasp_daemon.types import DetectionInput, ForegroundMask, Frame, GraspMessage, GraspPose, PipelineResult, SegmentClass

TIMED_STAGES = ("depth_filter", "background", "segmentation", "classifier", "detector", "filter", "ranking", "executor")


class StageFailure(Exception):
    """A stage raised: ``stage`` names it, the original exception is the cause."""

    def __init__(self, stage: str, frame_id: int, error: BaseException):
        self.stage = stage
        self.frame_id = frame_id
        self.error = error
        super().__init__(f"frame {frame_id}: {stage} stage failed: {type(error).__name__}: {error}")


@dataclass
class Pipeline:
    """The stage objects built from one resolved config.  Rebuilt, not mutated, on reload."""

    resolved: ResolvedConfig
    background: BackgroundModel
    segmenter: Segmenter
    detector: Detector
    executor: Executor
    classifier: Classifier | None = None  # None: no labels (as ``classifier: none``)
    # None: depth_filter off.  Keeps the temporal filter's history of this camera's stream
    # (a reload builds a new pipeline, and so starts the history afresh).
    depth_filter: DepthFilterChain | None = None

    @classmethod
    def build(cls, resolved: ResolvedConfig) -> "Pipeline":
        built = {
            kind: resolved.stages[kind].spec.factory(resolved.stage_params[kind])
            for kind in ("background", "segmentation", "classifier", "detector", "executor")
        }
        settings = resolved.config.depth_filter
        return cls(resolved, built["background"], built["segmentation"], built["detector"], built["executor"],
                   built["classifier"], DepthFilterChain(settings) if settings.enabled else None)

    @property
    def gate(self) -> SafetyGate:
        config = self.resolved.config
        return SafetyGate(config.grasp_filter, config.gripper.max_opening)

    @property
    def detector_name(self) -> str:
        return self.resolved.config.detector

    def close(self) -> None:
        self.executor.close()

    def perceive(self, frame: Frame) -> PipelineResult:
        """Depth filter (when configured), background, segmentation, detector, filter and robust ranking:
        the poses to publish, best first.

        The stages see the frame without its ``scene`` (ground truth a detector must not read) and
        with the filtered depth; pixels the sensor did not measure are never foreground.  The
        result keeps the full frame, as it arrived, for the executor.  Raises :class:`StageFailure`
        naming the stage that raised.
        """
        config = self.resolved.config
        latency: dict[str, float] = {}
        seen = without_ground_truth(frame)
        if self.depth_filter is not None:
            with _Timed("depth_filter", frame, latency):
                seen = self.depth_filter.apply(seen)
        with _Timed("background", frame, latency):
            foreground = only_measured(self.background.apply(seen), seen)
        with _Timed("segmentation", frame, latency):
            segmentation = self.segmenter.segment(seen, foreground)
        with _Timed("classifier", frame, latency):
            classes = self.classifier.classify(seen, segmentation) if self.classifier is not None else ()
        detection_input = DetectionInput(seen, foreground, segmentation, config.gripper.limits())
        with _Timed("detector", frame, latency):
            proposed = self.detector.detect(detection_input)
        with _Timed("filter", frame, latency):
            kept, filtered_out = self.gate.admit(with_classes(proposed, classes))
        with _Timed("ranking", frame, latency):
            # Well-formed poses only; the ranking widens within max_opening and scales each score by a
            # quality in [0, 1], so what passed the gate still passes it.
            kept = rank_robustly(kept, detection_input, config.ranking)
            # Scores are finite once through the gate, so the sort is total and the cut keeps the best.
            kept = sorted(kept, key=lambda pose: pose.score, reverse=True)[: config.max_poses]
        latency["total"] = sum(latency.values())
        message = GraspMessage(
            frame_id=frame.frame_id,
            stamp_ns=frame.header.stamp_ns,
            detector=self.detector_name,
            poses=kept,
            filtered_out=filtered_out,
            latency_ms={name: round(value, 3) for name, value in latency.items()},
        )
        return PipelineResult(frame=frame, segmentation=segmentation, message=message, classes=tuple(classes))

    def execute(self, perceived: PipelineResult) -> PipelineResult:
        """Hand the published poses to the executor; returns the result with its executions."""
        latency: dict[str, float] = {}
        # Callers may hand over poses of their choosing (the benchmark does): they pass the gate too.
        poses, _ = self.gate.admit(perceived.message.poses)
        with _Timed("executor", perceived.frame, latency):
            executions = self.executor.execute(
                ExecutionInput(
                    perceived.frame,
                    perceived.segmentation.segments,
                    tuple(poses),
                    perceived.segmentation.table,
                )
            )
        return replace(perceived, executions=tuple(executions), executor_ms=latency["executor"])


def with_classes(poses: list[GraspPose], classes: tuple[SegmentClass, ...] | list[SegmentClass]) -> list[GraspPose]:
    """The poses, each with its segment's class and probability (unchanged when the segment has none)."""
    by_segment = {label.segment_id: label for label in classes}
    if not by_segment:
        return list(poses)
    return [
        pose.model_copy(update={"object_class": label.object_class, "class_probability": float(label.probability)})
        if (label := by_segment.get(pose.segment_id)) is not None else pose
        for pose in poses
    ]


def only_measured(foreground: ForegroundMask, frame: Frame) -> ForegroundMask:
    """The foreground without the pixels the sensor did not measure in this frame (when the depth filter
    says which: ``frame.measured``).  A filled hole is unknown, not an object: no segmenter may take it."""
    if frame.measured is None:
        return foreground
    return replace(foreground, mask=foreground.mask & frame.measured)


def without_ground_truth(frame: Frame) -> Frame:
    """The frame as a camera would give it: the simulator's ``scene`` is for the executor and the judge only."""
    if frame.header.scene is None:
        return frame
    return replace(frame, header=frame.header.model_copy(update={"scene": None}))


_stage_in_progress: dict[int, tuple[str, float]] = {}  # thread id -> (stage it runs now, monotonic start)


def stage_in_progress(thread: threading.Thread) -> tuple[str, float] | None:
    """``(stage, monotonic start)`` of the stage ``thread`` is inside right now, if any
    (the daemon's supervisor uses it to notice and name a stage that overruns)."""
    return _stage_in_progress.get(thread.ident) if thread.ident is not None else None


class _Timed:
    """Times one stage into ``latency`` and turns its exception into a :class:`StageFailure`."""

    def __init__(self, stage: str, frame: Frame, latency: dict[str, float]):
        self.stage, self.frame, self.latency = stage, frame, latency

    def __enter__(self) -> None:
        _stage_in_progress[threading.get_ident()] = (self.stage, time.monotonic())
        self.started = time.perf_counter()

    def __exit__(self, exc_type, exc, traceback) -> bool:
        _stage_in_progress.pop(threading.get_ident(), None)
        if exc is not None and isinstance(exc, Exception):  # a plugin may raise anything; the daemon goes on
            raise StageFailure(self.stage, self.frame.frame_id, exc) from exc
        self.latency[self.stage] = (time.perf_counter() - self.started) * 1e3
        return False
