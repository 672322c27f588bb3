"""``grasp-daemon train haf``: physics labels for this detector's own candidates, then the fit.

Data: for each seeded tabletop scene (the judge's scenario presets in turn,
``sparse``, ``clutter`` and ``standing``, on the tuning objects ``random:0-399``
and ``standing:0-39`` only; scene seeds from their own stream, so never one of a
benchmark's) the camera renders the empty table and the scene, the daemon's background and
segmentation stages run, and :class:`~grasp_daemon_plugins.haf.search.SegmentSearch`
enumerates every candidate (approach x roll x centre).  A seeded sample of
them per segment becomes poses exactly as the detector makes them, and each is
executed by :class:`~grasp_daemon.sim.gripper.GraspSimulator` from the scene's
saved start state: lifted or not is the label.  One ``scene_NNNN.npz`` per
scene holds the candidates' windows and labels (plain arrays).

Fit: a seeded pool of random HAF features (tens of thousands) is computed on
every window; :class:`~grasp_daemon_plugins.haf.classifier.HafClassifier`
keeps the best by F-score and grid-searches the RBF SVM; the model keeps
only the selected features.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

from grasp_daemon.formats.npz import EXACT_CELL
from grasp_daemon.training_cli import allow_held_out_option, command_line, refuse_held_out
from grasp_daemon_plugins.haf.classifier import HafClassifier
from grasp_daemon_plugins.haf.features import UNKNOWN_BANDS, FeatureSet, random_features, relative_heights, symmetry_bands
from grasp_daemon_plugins.haf.grid import grid_cloud, tilted_approaches
from grasp_daemon_plugins.haf.model import DEFAULT_MODEL, HafModel
from grasp_daemon_plugins.haf.search import SearchParams, SegmentSearch

log = logging.getLogger(__name__)

DATA_FORMAT = "grasp-daemon/haf-data/1"
VERTICAL_SHARE = 0.75  # of the sampled candidates (the default config is vertical only), the rest over the tilted ones
HEIGHT_RANGE = (0.08, 0.10)  # m below / above the local top: twice the finger depth below, a hand's height above
SCENE_STREAM = 0x484146  # "HAF": training scenes come from SeedSequence([seed, SCENE_STREAM]), never a benchmark's


@dataclass(frozen=True)
class DataSpec:
    objects: str = "random:0-399,standing:0-39"
    scenarios: str = "sparse,clutter,standing"  # taken in turn; "" for the old 3 random objects per scene
    scenes: int = 120
    objects_per_scene: int = 3
    candidates_per_segment: int = 16
    seed: int = 0
    width: int = 320
    height: int = 240
    tilt_deg: float = 20.0
    tilted_approaches: int = 4


def scene_data(number: int, scene_seed: int, spec: DataSpec) -> dict[str, np.ndarray]:
    """Label a sample of one scene's candidates in the simulator; arrays, one row per executed grasp."""
    from grasp_daemon.config import DaemonConfig
    from grasp_daemon.protocol import decode_frame
    from grasp_daemon.sim.camera import frame_payload
    from grasp_daemon.sim.gripper import GraspSimulator
    from grasp_daemon.sim.scenarios import scenario_scene_spec
    from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene
    from grasp_daemon.types import GraspPose
    from grasp_daemon_plugins.background_mog2 import Mog2Background, Mog2Params
    from grasp_daemon_plugins.segmentation_tabletop import TabletopParams, TabletopSegmenter

    config = DaemonConfig()
    gripper = config.gripper.limits()
    rng = np.random.default_rng(scene_seed)
    approaches = tilted_approaches(spec.tilt_deg, spec.tilted_approaches)
    search_params = SearchParams()
    rows: dict[str, list] = {key: [] for key in ("heights", "unknown", "success", "approach", "roll")}
    camera = CameraSpec(width=spec.width, height=spec.height)
    scenarios = [name for name in spec.scenarios.split(",") if name]
    if scenarios:
        scene_spec = scenario_scene_spec(scenarios[number % len(scenarios)], spec.objects, scene_seed, camera)
    else:
        scene_spec = SceneSpec.from_object_spec(spec.objects, spec.objects_per_scene, scene_seed, camera=camera)
    with TabletopScene(scene_spec) as scene:
        background = Mog2Background(Mog2Params())
        segmenter = TabletopSegmenter(TabletopParams())
        background.apply(decode_frame(frame_payload(scene.render_background(), 0, 0, "16UC1", True, None)))
        frame = decode_frame(frame_payload(scene.render(), 1, 0, "16UC1", False, None))
        segmentation = segmenter.segment(frame, background.apply(frame))
        surroundings = grid_cloud(segmentation, search_params.cell)  # what the detector bins its grids from
        with GraspSimulator.from_scene_description(scene.scene_description()) as simulator:
            for segment in segmentation.segments:
                if len(segment.points) < 20:
                    continue
                search = SegmentSearch(segment, surroundings, segmentation.table, approaches, search_params)
                candidates = search.candidates(gripper)
                if len(candidates) == 0:
                    continue
                weights = np.where(candidates.approach == 0, VERTICAL_SHARE, (1 - VERTICAL_SHARE) / max(len(approaches) - 1, 1))
                if len(approaches) == 1:
                    weights = np.ones(len(candidates))
                weights = weights / weights.sum()
                order = rng.choice(len(candidates), size=min(len(candidates), spec.candidates_per_segment),
                                   replace=False, p=weights)
                for index in order:
                    geometry = search.geometry(candidates, int(index))
                    pose = GraspPose.from_axes(geometry.position, geometry.approach, geometry.closing_axis,
                                               width=geometry.width, score=0.0, detector="haf", frame_id=1,
                                               stamp_ns=0, segment_id=segment.segment_id)
                    outcome = simulator.execute(pose, report_world=False)  # only the label matters
                    for key, value in (("heights", candidates.heights[index]), ("unknown", candidates.unknown[index]),
                                       ("success", outcome.success), ("approach", candidates.approach[index]),
                                       ("roll", candidates.roll[index])):
                        rows[key].append(value)
    from grasp_daemon_plugins.haf.features import WINDOW

    return {
        "heights": np.asarray(rows["heights"], dtype=np.float32).reshape(-1, WINDOW, WINDOW),
        "unknown": np.asarray(rows["unknown"], dtype=bool).reshape(-1, WINDOW, WINDOW),
        "success": np.asarray(rows["success"], dtype=bool),
        "approach": np.asarray(rows["approach"], dtype=np.int8),
        "roll": np.asarray(rows["roll"], dtype=np.int8),
    }


def _scene_job(job: tuple[int, int, DataSpec, str]) -> tuple[int, int, int]:
    number, scene_seed, spec, out = job
    path = Path(out) / f"scene_{number:04d}.npz"
    if path.is_file():  # labelled by an interrupted run of the same spec: resume after it
        with np.load(path, allow_pickle=False) as archive:
            return number, len(archive["success"]), int(archive["success"].sum())
    try:
        arrays = scene_data(number, scene_seed, spec)
    except Exception as exc:  # name the scene across the process boundary
        raise RuntimeError(f"scene {number} (seed {scene_seed}) failed: {type(exc).__name__}: {exc}") from exc
    scratch = path.with_suffix(".part.npz")  # a scene file is whole or absent, even if the run is killed
    np.savez_compressed(scratch, **arrays)
    scratch.replace(path)
    return number, len(arrays["success"]), int(arrays["success"].sum())


def training_scene_seeds(seed: int, scenes: int) -> list[int]:
    """Per-scene seeds of the training data: a stream of their own, so no benchmark scene is trained on."""
    return [int(child.generate_state(1)[0]) for child in np.random.SeedSequence([seed, SCENE_STREAM]).spawn(scenes)]


def generate_data(spec: DataSpec, out: Path, workers: int = 1, progress: bool = True, command: str | None = None) -> dict:
    """Label the scenes of ``spec`` into ``out``; ``data.json`` records the spec and ``command``
    (the command line that asked for it)."""
    from tqdm import tqdm

    from grasp_daemon.sim.scenarios import SCENARIOS
    from grasp_daemon.sim.scene import parse_object_spec

    parse_object_spec(spec.objects)
    for name in filter(None, spec.scenarios.split(",")):
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}: choose from {', '.join(SCENARIOS)}")
    out.mkdir(parents=True, exist_ok=True)
    started_spec = out / "spec.json"  # what the scene files of an interrupted run were labelled with
    if started_spec.is_file() and json.loads(started_spec.read_text()) != spec.__dict__:
        raise ValueError(f"{out}: holds scenes of another data spec ({started_spec}); use an empty folder")
    started_spec.write_text(json.dumps(spec.__dict__, indent=2) + "\n")
    jobs = [(n, s, spec, str(out)) for n, s in enumerate(training_scene_seeds(spec.seed, spec.scenes))]
    started = time.perf_counter()
    grasps = lifted = 0
    with tqdm(total=len(jobs), unit="scene", desc="haf data", disable=not progress) as bar:
        def done(result: tuple[int, int, int]) -> None:
            nonlocal grasps, lifted
            grasps += result[1]
            lifted += result[2]
            bar.update()
            bar.set_postfix(grasps=grasps, lifted=f"{lifted / max(grasps, 1):.0%}")

        if workers == 1:
            for job in jobs:
                done(_scene_job(job))
        else:
            with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
                for result in pool.imap_unordered(_scene_job, jobs, chunksize=1):
                    done(result)
    index = {"format": DATA_FORMAT, "spec": spec.__dict__, "command": command, "grasps": grasps, "lifted": lifted,
             "wall_time_s": round(time.perf_counter() - started, 1)}
    (out / "data.json").write_text(json.dumps(index, indent=2) + "\n")
    return index


def data_index(directory: Path) -> dict:
    """The labelled data's ``data.json``: its spec, the command that labelled it, the counts."""
    index_path = directory / "data.json"
    if not index_path.is_file():
        raise ValueError(f"{directory}: no data.json (generate data with `grasp-daemon train haf --data DIR`)")
    index = json.loads(index_path.read_text())
    if index.get("format") != DATA_FORMAT:
        raise ValueError(f"{index_path}: format {index.get('format')!r}, expected {DATA_FORMAT!r}")
    return index


def load_data(directory: Path) -> dict[str, np.ndarray]:
    index = data_index(directory)
    paths = sorted(directory.glob("scene_[0-9][0-9][0-9][0-9].npz"))
    if not paths:
        raise ValueError(f"{directory}: no scene_NNNN.npz files")
    parts: dict[str, list] = {}
    for path in paths:
        with np.load(path, allow_pickle=False) as archive:
            for name in ("heights", "unknown", "success", "approach", "roll"):
                parts.setdefault(name, []).append(archive[name])
    return {name: np.concatenate(values) for name, values in parts.items()} | {"index": index}


def pool_features(pool: FeatureSet, heights: np.ndarray, unknown: np.ndarray, chunk: int = 2000) -> np.ndarray:
    """The whole pool's features as float32, computed a chunk of HAF features at a time (memory)."""
    parts = [pool.subset(np.arange(start, min(start + chunk, pool.haf_count))).compute(heights, unknown)[:, : min(chunk, pool.haf_count - start)]
             .astype(np.float32) for start in range(0, pool.haf_count, chunk)]
    fixed = FeatureSet.of(np.zeros((0, 4, 4)), np.zeros((0, 4)), pool.bands).compute(heights, unknown).astype(np.float32)
    return np.hstack(parts + [fixed])


def fit(data: dict, seed: int, pool_size: int, selected: int, training: dict) -> tuple[HafModel, dict]:
    """The model and its report; ``training`` is the model's training block (objects, scene seeds, command)."""
    rng = np.random.default_rng(seed)
    rectangles, weights = random_features(pool_size, rng)
    pool = FeatureSet.of(rectangles, weights, symmetry_bands())
    started = time.process_time()
    X = pool_features(pool, relative_heights(data["heights"], *HEIGHT_RANGE), data["unknown"])
    y = data["success"].astype(int)
    classifier = HafClassifier(n_selected=selected, keep_last=len(pool.bands) + len(UNKNOWN_BANDS), random_state=seed)
    classifier.fit(X, y)
    report = {
        "samples": int(len(y)), "positives": int(y.sum()), "pool": pool_size, "selected": selected,
        "best_params": classifier.best_params_, "cv_average_precision": round(classifier.cv_score_, 4),
        "train_accuracy": round(classifier.score(X, y), 4), "support_vectors": int(len(classifier.support_vectors_)),
        "float32_decision_error": round(classifier.decision_error_, 6),
        "fit_cpu_s": round(time.process_time() - started, 1), "seed": seed,
        "training_data": data["index"].get("spec", {}), "training": training,
    }
    report["height_range"] = list(HEIGHT_RANGE)
    return HafModel.compact(pool, classifier, HEIGHT_RANGE, report), report


def add_train_command(train_group) -> None:
    @train_group.command("haf")
    @click.option("--data", "data_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
                  help="labelled data: reused when it holds data.json, else generated there (default: a temporary folder)")
    @click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=DEFAULT_MODEL, show_default=True,
                  help="model to write (NAME.npz and NAME.json)")
    @click.option("--scenes", default=DataSpec.scenes, show_default=True, type=click.IntRange(1, 9999))
    @click.option("--objects", "object_spec", default=DataSpec.objects, show_default=True,
                  help="tuning objects only: random:0-399, standing:0-39, class:NAME:0-39 or URDFs of your own")
    @click.option("--scenarios", default=DataSpec.scenarios, show_default=True,
                  help="the judge's scenario presets the scenes take in turn; '' for 3 random objects per scene")
    @click.option("--candidates-per-segment", default=DataSpec.candidates_per_segment, show_default=True, type=click.IntRange(1))
    @click.option("--workers", default=2, show_default=True, type=click.IntRange(1))
    @click.option("--seed", default=0, show_default=True, type=click.IntRange(0))
    @click.option("--pool", "pool_size", default=20000, show_default=True, type=click.IntRange(10), help="random HAF features drawn")
    @click.option("--selected", default=300, show_default=True, type=click.IntRange(1), help="kept by F-score")
    @allow_held_out_option
    def train_haf(data_dir, out, scenes, object_spec, scenarios, candidates_per_segment, workers, seed, pool_size,
                  selected, allow_held_out) -> None:
        """Label this detector's own candidates in the simulator, then fit features and the SVM."""
        import tempfile

        command = command_line(click.get_current_context())
        with tempfile.TemporaryDirectory(prefix="haf-data-") as scratch:
            directory = data_dir or Path(scratch)
            reused = (directory / "data.json").is_file()
            if not reused:
                refuse_held_out(object_spec, allow_held_out)
                spec = DataSpec(objects=object_spec, scenarios=scenarios, scenes=scenes,
                                candidates_per_segment=candidates_per_segment, seed=seed)
                try:
                    index = generate_data(spec, directory, workers=workers, command=command)
                except ValueError as exc:
                    raise click.ClickException(str(exc)) from None
                click.echo(f"labelled {index['grasps']} grasps ({index['lifted']} lifted) in {index['wall_time_s']} s -> {directory}")
            try:
                index = data_index(directory)
                if reused:
                    refuse_held_out(index["spec"]["objects"], allow_held_out, "--data", source=str(directory))
                data = load_data(directory)
            except ValueError as exc:
                raise click.ClickException(str(exc)) from None
            labelled = index["spec"]
            data_command = index.get("command") if reused else None  # else this command labelled it
            training = {"objects": labelled["objects"], "seeds": training_scene_seeds(labelled["seed"], labelled["scenes"]),
                        "command": command, "data_commands": [data_command] if data_command else [],
                        "pose_uncertainty": dict(EXACT_CELL)}
            model, report = fit(data, seed, pool_size, selected, training)
        npz_path, json_path = model.save(out)
        click.echo(json.dumps(report, indent=1))
        click.echo(f"wrote {npz_path} and {json_path}")
