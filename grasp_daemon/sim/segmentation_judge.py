"""The segmentation judge: segmenters against the simulator's true per-object masks.

PyBullet renders which object every pixel shows (``Rendering.labels``).  For
each visible object the judge asks whether one segment matches it with IoU >=
0.5 (object recall), whether it is split over several segments
(over-segmented) and whether a segment lumps it together with another object
(under-segmented).  Every segmenter sees the same frames and the same
foreground (the ``mog2`` background stage, learnt on the scene's empty table);
its time per frame is CPU time (``time.process_time``), so a busy shared
machine does not inflate it.

``grasp-daemon evaluate segmentation --segmenter tabletop --segmenter convexity --scenario clutter``
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Literal, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.benchmark import scene_seeds, wilson_interval
from grasp_daemon.sim.camera import frame_payload
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene
from grasp_daemon.sim.sensors import DEFAULT_SENSOR, SensorSpec, command_sensor, frame_rng
from grasp_daemon.sim.scenarios import scenario_scene_spec
from grasp_daemon.stages import BackgroundModel, Segmenter

if TYPE_CHECKING:
    from grasp_daemon.config import DaemonConfig

Scenario = Literal["sparse", "clutter", "standing", "isolated"]
SCENARIOS: tuple[str, ...] = ("sparse", "clutter", "standing", "isolated")

MATCH_IOU = 0.5  # a segment matches an object when their IoU is at least this
MIN_VISIBLE_PIXELS = 100  # objects showing fewer pixels (at 640x480) are not judged: nothing could find them
PART_OF_SEGMENT = 0.5  # a segment lying at least this much on one object is a piece of it ...
PART_OF_OBJECT = 0.1  # ... when it also covers at least this much of the object
SHARE_OF_OBJECT = 0.2  # a segment holding at least this much of each of two objects merges them


class _Report(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ObjectScore(_Report):
    """How one visible object of one scene came out."""

    scene_seed: int
    object_name: str
    visible_pixels: int
    best_iou: float = Field(description="highest IoU of any segment with the object")
    matched: bool = Field(description=f"one segment has IoU >= {MATCH_IOU} with it")
    over_segmented: bool = Field(description="two or more segments are pieces of it")
    under_segmented: bool = Field(description="a segment also holds a large part of another object")


class SegmenterScore(_Report):
    segmenter: str
    objects: int
    object_recall: float
    object_recall_ci95: tuple[float, float]
    over_segmented: int = Field(description="objects split over two or more segments")
    under_segmented: int = Field(description="objects sharing a segment with another object")
    segments_per_frame: float
    latency_ms: dict[str, float] = Field(description="CPU time of the segmentation stage per frame: p50, p95, max")
    per_object: list[ObjectScore]


class JudgeReport(_Report):
    scenario: str
    object_spec: str
    scenes: int
    seed: int
    width: int
    height: int
    background_latency_ms: dict[str, float]
    segmenters: list[SegmenterScore]
    sensor: str = DEFAULT_SENSOR  # the depth sensor model the frames went through (grasp_daemon.sim.sensors)


def judge_scene_spec(scenario: Scenario, object_spec: str, scene_seed: int, camera: CameraSpec) -> SceneSpec:
    """The scene the judge shows: the benchmark's own scenario preset (grasp_daemon/sim/scenarios.py),
    so segmentation and grasping are judged on the same tables."""
    return scenario_scene_spec(scenario, object_spec, scene_seed, camera)


@dataclass(frozen=True)
class _Frames:
    seed: int
    background: object
    frame: object
    labels: np.ndarray
    names: tuple[str, ...]


def score_objects(labels: np.ndarray, segment_masks: Sequence[np.ndarray], names: Sequence[str], scene_seed: int,
                  min_visible_pixels: int = MIN_VISIBLE_PIXELS) -> list[ObjectScore]:
    """Score every object with at least ``min_visible_pixels`` pixels in ``labels`` (index into ``names``, -1 none)."""
    object_sizes = np.bincount(labels[labels >= 0].ravel(), minlength=len(names))
    visible = [index for index in range(len(names)) if object_sizes[index] >= min_visible_pixels]
    if not segment_masks:
        return [ObjectScore(scene_seed=scene_seed, object_name=names[i], visible_pixels=int(object_sizes[i]), best_iou=0.0,
                            matched=False, over_segmented=False, under_segmented=False) for i in visible]
    # overlap[i, s]: pixels of object i in segment s (one bincount over label x segment pairs).
    segment_of_pixel = np.full(labels.shape, -1, dtype=np.int64)
    for s, mask in enumerate(segment_masks):
        segment_of_pixel[mask] = s
    both = (labels >= 0) & (segment_of_pixel >= 0)
    pairs = labels[both].astype(np.int64) * len(segment_masks) + segment_of_pixel[both]
    overlap = np.bincount(pairs, minlength=len(names) * len(segment_masks)).reshape(len(names), len(segment_masks))
    segment_sizes = np.array([int(mask.sum()) for mask in segment_masks])
    union = object_sizes[:, None] + segment_sizes[None, :] - overlap
    iou = overlap / np.maximum(union, 1)
    piece = (overlap >= PART_OF_SEGMENT * segment_sizes[None, :]) & (overlap >= PART_OF_OBJECT * object_sizes[:, None])
    share = overlap >= SHARE_OF_OBJECT * np.maximum(object_sizes[:, None], 1)
    share[object_sizes < min_visible_pixels] = False
    objects_sharing = share.sum(axis=0)  # per segment: how many objects it holds a large share of
    scores = []
    for i in visible:
        scores.append(ObjectScore(
            scene_seed=scene_seed,
            object_name=names[i],
            visible_pixels=int(object_sizes[i]),
            best_iou=round(float(iou[i].max()), 4),
            matched=bool(iou[i].max() >= MATCH_IOU),
            over_segmented=bool(piece[i].sum() >= 2),
            under_segmented=bool(np.any(share[i] & (objects_sharing >= 2))),
        ))
    return scores


def summarise(segmenter: str, scores: list[ObjectScore], latencies_ms: list[float], segments: list[int]) -> SegmenterScore:
    matched = sum(score.matched for score in scores)
    values = np.asarray(latencies_ms if latencies_ms else [0.0])
    return SegmenterScore(
        segmenter=segmenter,
        objects=len(scores),
        object_recall=round(matched / max(len(scores), 1), 4),
        object_recall_ci95=wilson_interval(matched, len(scores)) if scores else (0.0, 1.0),
        over_segmented=sum(score.over_segmented for score in scores),
        under_segmented=sum(score.under_segmented for score in scores),
        segments_per_frame=round(float(np.mean(segments)) if segments else 0.0, 3),
        latency_ms=_percentiles(values),
        per_object=scores,
    )


def make_stages(segmenter_names: list[str], config: "DaemonConfig") -> tuple[dict[str, Segmenter], Callable[[], BackgroundModel]]:
    """The named segmenters and a factory of fresh background models, with the config's params."""
    from pydantic import ValidationError

    from grasp_daemon.plugins import make_plugin_manager, registered_stages

    registry = registered_stages(make_plugin_manager())

    def spec_and_params(kind: str, name: str):
        if (kind, name) not in registry:
            installed = ", ".join(sorted(n for k, n in registry if k == kind))
            raise ValueError(f"unknown {kind} plugin {name!r} (installed: {installed})")
        spec = registry[(kind, name)].spec
        try:
            return spec, spec.params(**config.params.get(kind, {}).get(name, {}))
        except ValidationError as exc:
            raise ValueError(f"params.{kind}.{name}: {exc}") from None

    segmenters = {}
    for name in dict.fromkeys(segmenter_names):
        spec, params = spec_and_params("segmentation", name)
        segmenters[name] = spec.factory(params)
    background_spec, background_params = spec_and_params("background", config.background)
    return segmenters, lambda: background_spec.factory(background_params)


def judge(segmenters: dict[str, Segmenter], make_background: Callable[[], BackgroundModel], scenario: Scenario,
          object_spec: str, scenes: int, seed: int, width: int, height: int, progress: bool = False,
          sensor: str = DEFAULT_SENSOR) -> JudgeReport:
    """Run every segmenter on the same ``scenes`` frames of a scenario and score them (the frames through
    the depth sensor model ``sensor``; the true masks are the scene's)."""
    camera = CameraSpec(width=width, height=height)
    min_visible = max(1, round(MIN_VISIBLE_PIXELS * width * height / (640 * 480)))
    scores: dict[str, list[ObjectScore]] = {name: [] for name in segmenters}
    latencies: dict[str, list[float]] = {name: [] for name in segmenters}
    segment_counts: dict[str, list[int]] = {name: [] for name in segmenters}
    background_ms: list[float] = []
    seeds = scene_seeds(seed, scenes)
    iterator = seeds
    if progress:
        from tqdm import tqdm

        iterator = tqdm(seeds, desc=f"judge {scenario}", unit="scene")
    for scene_seed in iterator:
        frames = _render(judge_scene_spec(scenario, object_spec, scene_seed, camera), command_sensor(sensor, width, height))
        background = make_background()
        background.apply(frames.background)
        started = time.process_time()
        foreground = background.apply(frames.frame)
        background_ms.append((time.process_time() - started) * 1e3)
        for name, segmenter in segmenters.items():
            started = time.process_time()
            segmentation = segmenter.segment(frames.frame, foreground)
            latencies[name].append((time.process_time() - started) * 1e3)
            masks = [segment.mask for segment in segmentation.segments]
            segment_counts[name].append(len(masks))
            scores[name].extend(score_objects(frames.labels, masks, frames.names, scene_seed, min_visible))
    return JudgeReport(
        scenario=scenario,
        object_spec=object_spec,
        scenes=scenes,
        seed=seed,
        width=width,
        height=height,
        background_latency_ms=_percentiles(np.asarray(background_ms)),
        segmenters=[summarise(name, scores[name], latencies[name], segment_counts[name]) for name in segmenters],
        sensor=sensor,
    )


def format_report(report: JudgeReport) -> str:
    lines = [
        f"scenario {report.scenario}: {report.scenes} scenes of {report.object_spec}, {report.width}x{report.height}, {report.sensor} sensor, "
        f"seed {report.seed}; background p50 {report.background_latency_ms['p50']:.1f} ms CPU",
        f"{'segmenter':<12}{'objects':>8}{'recall':>8}{'95% CI':>16}{'over':>6}{'under':>7}{'seg/frame':>10}"
        f"{'p50 ms':>9}{'p95 ms':>9}",
    ]
    for score in report.segmenters:
        low, high = score.object_recall_ci95
        lines.append(
            f"{score.segmenter:<12}{score.objects:>8}{score.object_recall:>8.1%}{f'[{low:.1%}, {high:.1%}]':>16}"
            f"{score.over_segmented:>6}{score.under_segmented:>7}{score.segments_per_frame:>10.2f}"
            f"{score.latency_ms['p50']:>9.1f}{score.latency_ms['p95']:>9.1f}"
        )
    return "\n".join(lines)


def _render(spec: SceneSpec, sensor: SensorSpec | None) -> _Frames:
    """The scene's empty-table and object frames (through ``sensor``, None: exact), through the wire format as
    the daemon gets them."""
    with TabletopScene(spec) as scene:
        background = decode_frame(frame_payload(scene.render_background(sensor, frame_rng(spec.seed, 0)), 0, 0, "16UC1",
                                                True, None))
        rendering = scene.render(sensor, frame_rng(spec.seed, 1))
        frame = decode_frame(frame_payload(rendering, 1, 0, "16UC1", False, None))
    return _Frames(spec.seed, background, frame, rendering.labels, rendering.object_names)


def _percentiles(values: np.ndarray) -> dict[str, float]:
    return {
        "p50": round(float(np.percentile(values, 50)), 3),
        "p95": round(float(np.percentile(values, 95)), 3),
        "max": round(float(values.max()), 3),
    }
