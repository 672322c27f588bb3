"""Training and evaluation data: generated class objects rendered with the sim camera, segmented by the
daemon's own background and segmentation stages, each segment labelled with the class of the object
most of its pixels show; then the codebook, the grid-searched RBF SVM and the confusion matrix.

Views come from the ``sorting`` scenario (6 upright class objects 1 cm apart, random yaw, anywhere in
36 x 48 cm under the 17°-tilted camera), so the classifier learns from the same segments it will
see.  The split is object-wise: training and its cross-validation use object indices 0-29 of every
class (folds grouped by object), development evaluation 30-39; the held-out 40-59 are for the final
figure only.
"""

from __future__ import annotations

import hashlib
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_daemon.formats.npz import EXACT_CELL
from grasp_daemon.sim.classes import OBJECT_CLASSES
from grasp_daemon_plugins.shape_context.depth_profile import FEATURES as DEPTH_FEATURES
from grasp_daemon_plugins.shape_context.descriptor import ANGULAR_BINS, RADIAL_BINS, squared_distances
from grasp_daemon_plugins.shape_context.features import feature_vector, raw_features
from grasp_daemon_plugins.shape_context.model import FEATURE_GROUPS, ShapeContextModel

VIEWS_VERSION = 2  # bump when how views are rendered or measured changes: cached views go stale
OUTLINE_POINTS = 64
MIN_PURITY = 0.8  # a segment whose pixels are less than this share one object (merged objects) is skipped
OBJECTS_PER_SCENE = 6
TRAINING_INDICES = "0-29"  # of every class; 30-39 are the development split


@dataclass(frozen=True)
class Views:
    """Labelled segments: per segment its class index, object name and raw features."""

    labels: np.ndarray  # (n,) int64 index into OBJECT_CLASSES
    objects: np.ndarray  # (n,) str: the object's label (class/cup_007), the cross-validation group
    histograms: np.ndarray  # (n, OUTLINE_POINTS, bins) float32
    profiles: np.ndarray  # (n, DEPTH_FEATURES)

    def __len__(self) -> int:
        return len(self.labels)


def object_spec(indices: str) -> str:
    return ",".join(f"class:{name}:{indices}" for name in OBJECT_CLASSES)


def _scene_views(args: tuple[str, int, str]) -> list[tuple[int, str, np.ndarray, np.ndarray]]:
    """Render one sorting scene and return its labelled segments; runs in a worker process."""
    import time as clock

    from grasp_daemon.config import load_and_resolve
    from grasp_daemon.pipeline import Pipeline, without_ground_truth
    from grasp_daemon.plugins import make_plugin_manager, registered_stages
    from grasp_daemon.protocol import decode_frame
    from grasp_daemon.sim.camera import frame_payload
    from grasp_daemon.sim.classes import object_class
    from grasp_daemon.sim.scenarios import scenario_scene_spec
    from grasp_daemon.sim.scene import CameraSpec, TabletopScene

    config_path, seed, spec = args
    resolved = load_and_resolve(config_path, registered_stages(make_plugin_manager()))
    pipeline = Pipeline.build(resolved)
    views = []
    try:
        scene_spec = scenario_scene_spec("sorting", spec, seed, CameraSpec(), count=OBJECTS_PER_SCENE)
        with TabletopScene(scene_spec) as scene:
            classes = {obj.name: object_class(obj.urdf) for obj in scene.scene_description().objects}
            background = decode_frame(frame_payload(scene.render_background(), 0, clock.time_ns(), "16UC1", True, None))
            pipeline.segmenter.segment(background, pipeline.background.apply(background))
            rendering = scene.render()
            frame = without_ground_truth(decode_frame(frame_payload(rendering, 1, clock.time_ns(), "16UC1", False, None)))
            segmentation = pipeline.segmenter.segment(frame, pipeline.background.apply(frame))
        for segment in segmentation.segments:
            shown = rendering.labels[segment.pixels[:, 1], segment.pixels[:, 0]]
            shown = shown[shown >= 0]
            if shown.size == 0:
                continue
            counts = np.bincount(shown)
            if counts.max() < MIN_PURITY * len(segment.pixels):
                continue
            name = rendering.object_names[int(counts.argmax())]
            raw = raw_features(segment, segmentation.table, OUTLINE_POINTS)
            if raw is None or classes.get(name) is None:
                continue
            views.append((OBJECT_CLASSES.index(classes[name]), name, raw[0].astype(np.float32), raw[1]))
    finally:
        pipeline.close()
    return views


def view_scene_seeds(seed: int, scenes: int) -> list[int]:
    """The seeds of the sorting scenes :func:`collect_views` renders."""
    return [int(scene_seed) for scene_seed in np.random.default_rng([seed, 13]).integers(0, 2**31 - 1, size=scenes)]


def views_cache_dir() -> Path:
    from grasp_daemon.sim.classes import objects_cache_dir

    return objects_cache_dir().parent / "shape_context_views"


def collect_views(config_path: Path, indices: str, scenes: int, seed: int, workers: int = 1, progress: bool = False) -> Views:
    """Labelled segments of ``scenes`` sorting scenes on class objects ``indices`` (e.g. ``0-29``);
    cached on disk by everything that determines them."""
    from grasp_daemon.sim.benchmark import run_jobs

    config_text = Path(config_path).read_text()
    key = hashlib.sha256(repr((VIEWS_VERSION, config_text, indices, scenes, seed)).encode()).hexdigest()[:16]
    cache = views_cache_dir() / f"views-{key}.npz"
    if cache.is_file():
        with np.load(cache, allow_pickle=False) as archive:
            return Views(archive["labels"], archive["objects"], archive["histograms"], archive["profiles"])
    spec = object_spec(indices)
    jobs = [(str(config_path), scene_seed, spec) for scene_seed in view_scene_seeds(seed, scenes)]
    rows = [view for scene in run_jobs(_scene_views, jobs, workers, progress, "views") for view in scene]
    bins = ANGULAR_BINS * RADIAL_BINS
    views = Views(
        labels=np.array([row[0] for row in rows], dtype=np.int64),
        objects=np.array([row[1] for row in rows], dtype=str),
        histograms=np.stack([row[2] for row in rows]) if rows else np.zeros((0, OUTLINE_POINTS, bins), np.float32),
        profiles=np.stack([row[3] for row in rows]) if rows else np.zeros((0, DEPTH_FEATURES)),
    )
    cache.parent.mkdir(parents=True, exist_ok=True)
    from grasp_daemon.formats.npz import write_npz

    write_npz(cache, {"labels": views.labels, "objects": views.objects, "histograms": views.histograms, "profiles": views.profiles})
    return views


@dataclass(frozen=True)
class TrainSettings:
    groups: tuple[str, ...] = FEATURE_GROUPS
    words: int = 16  # codebook size
    C_grid: tuple[float, ...] = (0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0)
    gamma_grid: tuple[float, ...] = (0.0003, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3)
    folds: int = 5
    seed: int = 0


def fit(views: Views, settings: TrainSettings) -> tuple[ShapeContextModel, dict]:
    """The codebook (k-means over the training histograms), the standardisation and the SVM whose
    C and gamma won an object-grouped cross-validated grid search; and a report of the search."""
    from sklearn.cluster import KMeans
    from sklearn.model_selection import GridSearchCV, GroupKFold
    from sklearn.svm import SVC

    groups = tuple(g for g in FEATURE_GROUPS if g in settings.groups)
    if "outline" in groups:
        pooled = views.histograms.reshape(-1, views.histograms.shape[-1]).astype(np.float64)
        sample = np.random.default_rng(settings.seed).choice(len(pooled), size=min(len(pooled), 20000), replace=False)
        codebook = KMeans(settings.words, n_init=4, random_state=settings.seed).fit(pooled[sample]).cluster_centers_
        # The soft assignment's width: the typical squared distance of a histogram to its nearest word.
        word_width = float(np.median(squared_distances(pooled[sample], codebook).min(axis=1)))
    else:
        codebook, word_width = np.zeros((0, views.histograms.shape[-1])), 1.0
    x = np.vstack([feature_vector(h.astype(np.float64), p, codebook, word_width, groups)
                   for h, p in zip(views.histograms, views.profiles)])
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale[scale < 1e-9] = 1.0
    z = (x - mean) / scale
    search = GridSearchCV(
        SVC(kernel="rbf", probability=True, random_state=settings.seed),
        {"C": list(settings.C_grid), "gamma": list(settings.gamma_grid)},
        cv=GroupKFold(settings.folds), n_jobs=1,
    )
    with warnings.catch_warnings():
        # scikit-learn 1.9 deprecates probability=True (removal planned for 1.11); libsvm's Platt
        # pairs are what the model ships, so keep them while they exist.
        warnings.filterwarnings("ignore", category=FutureWarning, module="sklearn")
        search.fit(z, views.labels, groups=views.objects)
    svm = search.best_estimator_
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=FutureWarning, module="sklearn")
        prob_a, prob_b = svm.probA_, svm.probB_
    present = [OBJECT_CLASSES[index] for index in svm.classes_]
    model = ShapeContextModel(
        classes=tuple(present), groups=groups, outline_points=OUTLINE_POINTS, codebook=codebook,
        word_width=word_width, feature_mean=mean, feature_scale=scale, support_vectors=svm.support_vectors_,
        dual_coef=svm.dual_coef_, intercept=svm.intercept_, n_support=svm.n_support_.astype(np.int64),
        prob_a=prob_a, prob_b=prob_b, gamma=float(svm.gamma),
    )
    report = {"C": float(svm.C), "gamma": float(svm.gamma), "cv_accuracy": round(float(search.best_score_), 4),
              "support_vectors": int(len(svm.support_vectors_)), "views": len(views),
              "objects": int(len(set(views.objects.tolist())))}
    return model, report


def evaluate(model: ShapeContextModel, views: Views) -> dict:
    """Accuracy and confusion matrix (rows: true class, columns: predicted) over the views."""
    x = np.vstack([feature_vector(h.astype(np.float64), p, model.codebook, model.word_width, model.groups)
                   for h, p in zip(views.histograms, views.profiles)])
    predicted = np.array([model.classes.index(name) for name in model.predict(x)])
    truth = np.array([model.classes.index(OBJECT_CLASSES[label]) for label in views.labels])
    k = len(model.classes)
    confusion = np.zeros((k, k), dtype=np.int64)
    np.add.at(confusion, (truth, predicted), 1)
    per_object: dict[str, list[bool]] = {}
    for name, right in zip(views.objects.tolist(), (truth == predicted).tolist()):
        per_object.setdefault(name, []).append(right)
    return {
        "classes": list(model.classes),
        "views": int(len(views)),
        "objects": len(per_object),
        "accuracy": round(float((truth == predicted).mean()), 4) if len(views) else None,
        # An object counts as right when most of its views are.
        "object_accuracy": round(float(np.mean([np.mean(v) > 0.5 for v in per_object.values()])), 4) if per_object else None,
        "per_class_accuracy": {name: (round(float(confusion[i, i] / confusion[i].sum()), 4) if confusion[i].sum() else None)
                               for i, name in enumerate(model.classes)},
        "confusion": confusion.tolist(),
    }


def train(config_path: Path, out: Path, settings: TrainSettings, scenes: int, workers: int, progress: bool,
          command: str) -> dict:
    """Fit on the views of class objects 0-29 and write the model; ``command`` (the command line
    that asked for it) goes into the model's training block."""
    wall, cpu = time.perf_counter(), time.process_time()
    views = collect_views(config_path, TRAINING_INDICES, scenes, settings.seed, workers, progress)
    model, report = fit(views, settings)
    training = {"objects": object_spec(TRAINING_INDICES), "seeds": view_scene_seeds(settings.seed, scenes), "command": command,
                "pose_uncertainty": dict(EXACT_CELL)}
    metadata = {"trained_on": object_spec(TRAINING_INDICES), "scenes": scenes, "seed": settings.seed, "words": settings.words,
                "angular_bins": ANGULAR_BINS, "radial_bins": RADIAL_BINS, "training": training, **report}
    model = ShapeContextModel(**{**model.__dict__, "metadata": metadata})
    model.save(out)
    return {**metadata, "wall_s": round(time.perf_counter() - wall, 1), "cpu_s_main": round(time.process_time() - cpu, 1)}


__all__ = ["Views", "TrainSettings", "collect_views", "fit", "evaluate", "train"]
