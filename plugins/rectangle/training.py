"""Training and offline evaluation on a Cornell-layout directory (``dataset generate`` output,
or the real Cornell set with its point clouds)."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from grasp_daemon import cornell
from grasp_daemon.dataset import GRASPS_FOLDER
from grasp_daemon.geometry import backproject, transform_points
from grasp_daemon.types import Intrinsics
from grasp_daemon_plugins.rectangle import features as F
from grasp_daemon_plugins.rectangle import metric as M
from grasp_daemon_plugins.rectangle import search as S
from grasp_daemon_plugins.rectangle.detection import find_rectangles
from grasp_daemon_plugins.rectangle.grading import GradedImage, Perturbation, load_grades
from grasp_daemon_plugins.rectangle.ranking import RankSVM, RectangleModel

log = logging.getLogger(__name__)
MIN_OBJECT_HEIGHT_M = 0.006  # pixels this far above the table belong to an object
BACKGROUND_DIFFERENCE = 12  # grey levels; where a background image exists, objects must differ from it
ALL_GROUPS = F.FeatureGroups()
ABLATIONS = (("image",), ("cloud",), ("image", "cloud"), ("image", "cloud", "nonlinear"),
             ("image", "cloud", "fpfh", "nonlinear"))


@dataclass(frozen=True)
class TrainSettings:
    C: float = 0.01
    min_grade_gap: float = 0.25
    max_pairs_per_image: int = 150
    seed: int = 0
    groups: tuple[str, ...] = ALL_GROUPS.names


@dataclass(frozen=True)
class ImageFeatures:
    """Features of every graded rectangle of a set of images (all groups, split later)."""

    strips: np.ndarray  # (N, 3, 20, 15): image channels then cloud channels
    fpfh: np.ndarray  # (N, 33)
    grades: np.ndarray  # (N,)
    image: np.ndarray  # (N,) image number
    objects: dict[int, str]  # image number -> object name(s)

    def matrix(self, groups: F.FeatureGroups, rows=slice(None)) -> np.ndarray:
        channels = list(range(F.IMAGE_CHANNELS)) * groups.image + [
            F.IMAGE_CHANNELS + i for i in range(F.CLOUD_CHANNELS)] * groups.cloud
        return F.assemble(self.strips[rows][:, :, channels], self.fpfh[rows], groups)


def object_image(image: cornell.CornellImage, camera: dict | None, table_height: float | None) -> S.ObjectImage:
    """What the search sees of a Cornell image: geometry from the depth image and the camera
    (our datasets) or from the point cloud (the real set); the object is what stands on the table."""
    height_px, width_px = image.shape
    if image.depth is not None and camera is not None:
        intrinsics = Intrinsics(**camera["intrinsics"])
        valid = image.depth > 0
        points, pixels = backproject(image.depth, intrinsics, valid)
        xyz = np.zeros((height_px, width_px, 3))
        xyz[pixels[:, 1], pixels[:, 0]] = transform_points(np.asarray(camera["camera_to_base"]), points)
        focal = intrinsics.fx
        depth = image.depth
    elif image.cloud is not None:
        pixels = image.cloud.pixels(width_px)
        valid = np.zeros((height_px, width_px), dtype=bool)
        valid[pixels[:, 1], pixels[:, 0]] = True
        xyz = np.zeros((height_px, width_px, 3))
        xyz[pixels[:, 1], pixels[:, 0]] = image.cloud.points
        focal = S.SearchSettings.reference_focal_px * width_px / 640
        depth = None
    else:
        raise ValueError(f"{image.name}: needs a depth image and camera (grasps/{image.name}.json) or a point cloud")
    if table_height is None:
        table_height = float(np.percentile(xyz[valid][:, 2], 30))  # most of a Cornell image is the table
    height = np.where(valid, xyz[..., 2] - table_height, 0.0)
    mask = valid & (height > MIN_OBJECT_HEIGHT_M)
    if image.background is not None:
        difference = np.abs(image.color.astype(np.int16) - image.background.astype(np.int16)).max(axis=-1)
        mask &= difference > BACKGROUND_DIFFERENCE
    import cv2

    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    if depth is not None and mask.any():
        depth_m = float(np.median(depth[mask]))
    else:
        depth_m = S.SearchSettings.reference_depth_m
    return S.ObjectImage(color=image.color, xyz=xyz, valid=valid, height=height, mask=mask, focal_px=focal, depth_m=depth_m)


def _image_context(directory: Path, image: cornell.CornellImage) -> tuple[dict | None, float | None]:
    meta_path = directory / GRASPS_FOLDER / f"{image.name}.json"
    if not meta_path.is_file():
        return None, None
    meta = json.loads(meta_path.read_text())
    return meta.get("camera"), meta.get("table_height")


def open_images(directory: Path):
    dataset = cornell.load_cornell(directory, load_clouds=not (directory / GRASPS_FOLDER).is_dir(), strict=False)
    return dataset


FEATURE_CACHE = "features"  # in the grades folder: DIR/rectangle_grades/features.npz + .json


def extract_features(directory: Path, graded: dict[int, GradedImage], settings: S.SearchSettings,
                     progress: bool = False) -> ImageFeatures:
    """Features of every graded rectangle; cached next to the grades, keyed by the search
    settings and a hash of the grades (a second train or evaluate on the same data reuses them)."""
    from grasp_daemon.npz import write_npz
    from grasp_daemon_plugins.rectangle.grading import GRADES_FOLDER

    digest = hashlib.sha256()
    for number in sorted(graded):
        digest.update(np.ascontiguousarray(graded[number].rectangles).tobytes())
        digest.update(np.ascontiguousarray(graded[number].grades).tobytes())
    key = {"settings": asdict(settings), "grades_sha256": digest.hexdigest()}
    cache = directory / GRADES_FOLDER / FEATURE_CACHE
    if cache.with_suffix(".json").is_file() and cache.with_suffix(".npz").is_file():
        meta = json.loads(cache.with_suffix(".json").read_text())
        if meta.get("key") == json.loads(json.dumps(key)):
            with np.load(cache.with_suffix(".npz"), allow_pickle=False) as data:
                return ImageFeatures(np.array(data["strips"]), np.array(data["fpfh"]), np.array(data["grades"]),
                                     np.array(data["image"]), {int(k): v for k, v in meta["objects"].items()})
    features = _extract_features(directory, graded, settings, progress)
    if cache.parent.is_dir():
        write_npz(cache.with_suffix(".npz"), {"strips": features.strips, "fpfh": features.fpfh,
                                              "grades": features.grades, "image": features.image})
        cache.with_suffix(".json").write_text(json.dumps({"key": key, "objects": {str(k): v for k, v in features.objects.items()}}))
    return features


def _extract_features(directory: Path, graded: dict[int, GradedImage], settings: S.SearchSettings,
                      progress: bool = False) -> ImageFeatures:
    dataset = open_images(directory)
    strips, fpfh, grades, images, objects = [], [], [], [], {}
    for done, number in enumerate(dataset.numbers, 1):
        item = graded.get(number)
        if item is None or len(item.grades) == 0:
            continue
        image = dataset.image(number)
        camera, table = _image_context(directory, image)
        obj = object_image(image, camera, table)
        params = [cornell.rectangle_params(r) for r in item.rectangles]
        centre = np.array([p.center for p in params])
        crop = S.build_crop(obj, settings, ALL_GROUPS, extra_region=item.rectangles.reshape(-1, 2))
        if crop is None:
            continue
        rects = S.from_image(crop, centre, np.array([p.angle for p in params]), np.array([p.opening for p in params]),
                             np.array([p.plate for p in params]))
        s, f = S.direct_strip_histograms(crop, rects)
        strips.append(s.astype(np.float32))
        fpfh.append(f.astype(np.float32))
        grades.append(item.grades)
        images.append(np.full(len(item.grades), number))
        objects[number] = " ".join(image.objects) or image.name
        if progress:
            print(f"\rfeatures {done}/{len(dataset.numbers)} images", end="", flush=True)
    if progress:
        print()
    if not strips:
        raise ValueError(f"{directory}: no image has graded rectangles")
    return ImageFeatures(np.concatenate(strips), np.concatenate(fpfh), np.concatenate(grades),
                         np.concatenate(images), objects)


def fit(data: ImageFeatures, train: TrainSettings, rows=slice(None), metadata: dict | None = None) -> RectangleModel:
    groups = F.FeatureGroups.from_names(train.groups)
    x = data.matrix(groups, rows)
    grades, images = data.grades[rows], data.image[rows]
    kwargs = dict(C=train.C, min_grade_gap=train.min_grade_gap, max_pairs_per_image=train.max_pairs_per_image,
                  random_state=train.seed)
    full = RankSVM(**kwargs).fit(x, grades, images)
    cheap = RankSVM(**kwargs).fit(x[:, :groups.linear_size], grades, images)
    meta = {"train": asdict(train), "pairs": full.pairs_, "rectangles": int(len(grades)),
            "images": int(len(np.unique(images))),
            "pairwise_accuracy_train": {"full": full.score(x, grades, images),
                                        "cheap": cheap.score(x[:, :groups.linear_size], grades, images)}}
    return RectangleModel.from_rankers(groups, full, cheap, meta | (metadata or {}))


def split(data: ImageFeatures, kind: str, test_share: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Image numbers of the train and test parts: by image, or by object (no object in both)."""
    numbers = np.unique(data.image)
    if kind == "image":
        keys = {n: str(n) for n in numbers}
    elif kind == "object":
        keys = {n: data.objects[n] for n in numbers}
    else:
        raise ValueError(f"unknown split {kind!r}: image or object")
    # A hash of the key: the same object always lands on the same side, whatever else is in the set.
    test = np.array([int(hashlib.sha256(f"{seed}:{keys[n]}".encode()).hexdigest(), 16) % 1000 < test_share * 1000
                     for n in numbers])
    return numbers[~test], numbers[test]


def _fixed_rectangle_baseline(truths: list[np.ndarray], variant: str, step_px: float = 8.0) -> float:
    """Seed 000 Table 2's baseline: the best accuracy one fixed rectangle reaches on every test
    image (centres on a grid over the ground truths, 12 angles, three openings)."""
    owner = np.concatenate([np.full(len(t), i) for i, t in enumerate(truths)])
    corners = np.concatenate([t.reshape(-1, 4, 2) for t in truths])
    params = [cornell.rectangle_params(c) for c in corners]
    centres = np.array([p.center for p in params])
    angles = np.array([p.angle for p in params])
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    best = 0.0
    for x in np.arange(lo[0], hi[0] + 1, step_px):
        for y in np.arange(lo[1], hi[1] + 1, step_px):
            near = np.hypot(centres[:, 0] - x, centres[:, 1] - y) < 40
            if len(np.unique(owner[near])) / len(truths) <= best:
                continue  # even if all of them matched, no better than the best so far
            for k in range(S.ORIENTATIONS):
                angle = math.pi * k / S.ORIENTATIONS
                diff = np.abs((angles - angle + math.pi / 2) % math.pi - math.pi / 2)
                rows = np.nonzero(near & (diff < math.radians(M.MAX_ANGLE_DEG)))[0]
                if len(np.unique(owner[rows])) / len(truths) <= best:
                    continue
                for opening in (30.0, 45.0, 60.0):
                    rect = cornell.rectangle_corners(np.array([x, y]), np.array([math.cos(angle), math.sin(angle)]),
                                                     opening, 20.0)
                    hit = {int(owner[r]) for r in rows if M.matches(rect, corners[r], variant)}
                    best = max(best, len(hit) / len(truths))
    return best


def evaluate(directory: Path, split_kind: str, perturbation: Perturbation, train: TrainSettings,
             settings: S.SearchSettings, rerank: int = 300, ablation: bool = True, workers: int = 1,
             progress: bool = False) -> dict:
    """Train on one part, report top-1 rectangle accuracy on the other (seed 000 §6)."""
    graded = load_grades(directory, perturbation, workers=workers, progress=progress)
    data = extract_features(directory, graded, settings, progress=progress)
    train_images, test_images = split(data, split_kind, seed=train.seed)
    train_rows = np.isin(data.image, train_images)
    dataset = open_images(directory)
    tests = []
    for number in test_images:
        image = dataset.image(int(number))
        if len(image.positive) == 0:
            continue  # no grasp of it lifted: nothing to be right about
        camera, table = _image_context(directory, image)
        tests.append((image, object_image(image, camera, table), camera))
    report: dict = {"data": str(directory), "split": split_kind, "train_images": int(len(train_images)),
                    "test_images": len(tests), "metric": {"max_angle_deg": M.MAX_ANGLE_DEG,
                                                           "min_overlap": M.MIN_OVERLAP, "min_jaccard": M.MIN_JACCARD}}
    group_sets = ABLATIONS if ablation else (tuple(train.groups),)
    if tuple(train.groups) not in group_sets:
        group_sets = group_sets + (tuple(train.groups),)
    results = {}
    for groups in group_sets:
        start = time.process_time()
        settings_for = TrainSettings(**(asdict(train) | {"groups": groups}))
        model = fit(data, settings_for, train_rows)
        per_object: dict[str, list[int]] = {}
        hits = {"overlap": 0, "jaccard": 0}
        for image, obj, camera in tests:
            max_width = None
            if camera is not None:
                max_width = 0.08 * camera["intrinsics"]["fx"] / obj.depth_m
            found, _ = find_rectangles(obj, model, settings, rerank, 1, 10.0, max_width)
            name = " ".join(image.objects) or image.name
            ok = {variant: bool(found) and M.correct(found[0].corners(), image.positive, variant) for variant in hits}
            for variant in hits:
                hits[variant] += ok[variant]
            per_object.setdefault(name, [0, 0, 0])
            per_object[name][0] += ok["overlap"]
            per_object[name][1] += ok["jaccard"]
            per_object[name][2] += 1
        results["+".join(groups)] = {
            "top1_accuracy": hits["overlap"] / max(len(tests), 1),
            "top1_accuracy_jaccard": hits["jaccard"] / max(len(tests), 1),
            "per_object": {name: {"top1_accuracy": a / n, "top1_accuracy_jaccard": j / n, "images": n}
                           for name, (a, j, n) in sorted(per_object.items())},
            "cpu_s": round(time.process_time() - start, 1),
        }
        if progress:
            r = results["+".join(groups)]
            print(f"{'+'.join(groups):<32} top-1 {r['top1_accuracy']:.3f}  jaccard {r['top1_accuracy_jaccard']:.3f}")
    main = results["+".join(train.groups)]
    report |= {"groups": list(train.groups), "top1_accuracy": main["top1_accuracy"],
               "top1_accuracy_jaccard": main["top1_accuracy_jaccard"], "per_object": main["per_object"],
               "ablation": {k: {m: v[m] for m in ("top1_accuracy", "top1_accuracy_jaccard")} for k, v in results.items()}}
    truths = [image.positive for image, _, _ in tests]
    if truths:
        report["fixed_rectangle_baseline"] = {variant: _fixed_rectangle_baseline(truths, variant)
                                              for variant in ("overlap", "jaccard")}
    return report
