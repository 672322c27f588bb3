"""``grasp-daemon train agile``: physics labels for this detector's own hands, and the classifier.

Scenes of tuning objects (random_urdfs 000-399 and the standing shapes 0-39 by default),
built as the judge's scenarios (sparse, standing, clutter) but from other seeds, are
rendered from the one camera the daemon has, segmented by mog2 + ``convexity`` (as
config/agile.yaml), and the detector's hands (geometric, no classifier) executed in the
PyBullet gripper: lifted or not is the label.  The hold-out figure is object-wise: the
hands on a fifth of the objects, none of which the held-out fit saw.  Seeded: the same
command gives the same model.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from grasp_daemon.formats.npz import EXACT_CELL
from grasp_daemon.training_cli import allow_held_out_option, command_line, refuse_held_out

from .params import AgileParams


def label_hands(object_spec: str, scenarios: list[str], scenes: int, seed: int, hands_per_scene: int,
                segmentation: str = "convexity", progress: bool = True):
    """Features, lifted labels and the object each hand was on (for an object-wise hold-out),
    over ``scenes`` scenes of each of the judge's ``scenarios``."""
    from grasp_daemon.plugins import make_plugin_manager, registered_stages
    from grasp_daemon.protocol import decode_frame
    from grasp_daemon.sim.benchmark import scene_seeds
    from grasp_daemon.sim.camera import frame_payload
    from grasp_daemon.sim.gripper import GraspSimulator
    from grasp_daemon.sim.scenarios import scenario_scene_spec
    from grasp_daemon.sim.scene import CameraSpec, TabletopScene
    from grasp_daemon.types import DetectionInput, GraspPose, GripperLimits

    from .detector import AgileDetector

    stages = registered_stages(make_plugin_manager())
    background_spec = stages[("background", "mog2")].spec
    segmenter_spec = stages[("segmentation", segmentation)].spec
    detector = AgileDetector(AgileParams())
    gripper = GripperLimits()
    rng = np.random.default_rng(seed)
    features, labels, objects = [], [], []
    jobs = [(scenario, scene_seed) for scenario in scenarios for scene_seed in scene_seeds(seed, scenes)]
    for index, (scenario, scene_seed) in enumerate(jobs):
        spec = scenario_scene_spec(scenario, object_spec, scene_seed, CameraSpec(width=320, height=240))
        with TabletopScene(spec) as scene:
            background = decode_frame(frame_payload(scene.render_background(), 0, 0, "16UC1", True, None))
            rendering = scene.render()
            description = scene.scene_description()
            frame = decode_frame(frame_payload(rendering, 1, 1, "16UC1", False, description))
        model = background_spec.factory(background_spec.params())
        model.apply(background)
        foreground = model.apply(frame)
        segmentation_result = segmenter_spec.factory(segmenter_spec.params()).segment(frame, foreground)
        inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation_result, gripper=gripper)
        hands, counts, handle_sizes = detector.scored_hands(inputs)
        if not hands:
            continue
        shown_object = {segment.segment_id: _shown_object(segment, rendering) for segment in segmentation_result.segments}
        chosen = rng.choice(len(hands), size=min(hands_per_scene, len(hands)), replace=False)
        with GraspSimulator.from_scene_description(description) as simulator:
            for i in chosen:
                hand = hands[i]
                pose = GraspPose.from_axes(hand.position, hand.approach, hand.closing, width=hand.width, score=0.0,
                                           detector="agile", frame_id=1, stamp_ns=1, segment_id=hand.segment_id)
                labels.append(simulator.execute(pose, report_world=False).success)
                objects.append(shown_object.get(hand.segment_id, ""))
        features.append(detector.features([hands[i] for i in chosen], counts[chosen], handle_sizes[chosen],
                                          gripper.max_opening))
        if progress:
            click.echo(f"scene {index + 1}/{len(jobs)} ({scenario}): {len(labels)} labels, {int(np.sum(labels))} lifted",
                       err=True)
    return np.concatenate(features), np.asarray(labels, dtype=bool), np.asarray(objects)


def _shown_object(segment, rendering) -> str:
    """The object most of the segment's pixels show (the simulator's ground truth), '' if none."""
    shown = rendering.labels[segment.pixels[:, 1], segment.pixels[:, 0]]
    shown = shown[shown >= 0]
    return rendering.object_names[int(np.bincount(shown).argmax())] if shown.size else ""


def _auc(probabilities: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve: how well the probability ranks lifted hands above failed ones."""
    if labels.all() or not labels.any():
        return None
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(labels, probabilities))


def object_holdout(objects: np.ndarray, seed: int, fraction: float = 0.2) -> np.ndarray:
    """(N,) bool: the hands on a seeded ``fraction`` of the objects, held out together (a hand
    on an object seen in training says little about new objects)."""
    names = np.unique(objects)
    held = np.random.default_rng(seed).permutation(len(names))[: max(1, int(round(fraction * len(names))))]
    return np.isin(objects, names[held])


def register(cli) -> None:
    @cli.commands["train"].command("agile")
    @click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
                  help="model file (.npz; its .json is written beside it)")
    @click.option("--data", "data", type=click.Path(file_okay=False, path_type=Path), default=None,
                  help="keep the labelled hands here (labels.npz), and reuse them if present")
    @click.option("--objects", "object_spec", default="random:0-399,standing:0-39", show_default=True,
                  help="tuning objects only (random:0-399, standing:0-39, class:NAME:0-39, URDFs of your own)")
    @click.option("--scenarios", default="sparse,standing,clutter", show_default=True,
                  help="the judge's scenarios the scenes are built as (comma-separated)")
    @click.option("--segmentation", default="convexity", show_default=True, help="as config/agile.yaml")
    @click.option("--scenes", type=click.IntRange(min=1), default=50, show_default=True, help="per scenario")
    @click.option("--hands-per-scene", type=click.IntRange(min=1), default=12, show_default=True)
    @click.option("--seed", type=int, default=1, show_default=True,
                  help="scene seeds of scene_seeds(SEED): 1, so they differ from the benchmark's default 0")
    @click.option("--kind", type=click.Choice(["forest", "logistic"]), default="forest", show_default=True,
                  help="a random forest (the shipped model) or logistic regression")
    @click.option("--C", "C", type=click.FloatRange(min=0, min_open=True), default=0.001, show_default=True,
                  help="logistic: inverse regularisation strength")
    @click.option("--trees", type=click.IntRange(min=1, max=1000), default=100, show_default=True, help="forest: trees")
    @click.option("--min-leaf", type=click.IntRange(min=1), default=5, show_default=True,
                  help="forest: fewest hands in a leaf")
    @allow_held_out_option
    def train_agile(out, data, object_spec, scenarios, segmentation, scenes, hands_per_scene, seed, kind, C, trees,
                    min_leaf, allow_held_out) -> None:
        """Label agile's own hands in simulation and fit its grasp classifier."""
        from grasp_daemon.sim.benchmark import scene_seeds

        from .classifier import GraspClassifier
        from .forest import GraspForest

        def make_model():
            if kind == "forest":
                return GraspForest(n_estimators=trees, min_samples_leaf=min_leaf, random_state=seed)
            return GraspClassifier(C=C)

        command = command_line(click.get_current_context())
        cached = data / "labels.npz" if data is not None else None
        reused = cached is not None and cached.is_file()
        if reused:
            with np.load(cached, allow_pickle=False) as arrays:
                features, labels, objects = arrays["features"], arrays["labels"], arrays["objects"]
                # Labels kept before they recorded how they were made do not say which objects they are on.
                recorded = {name: arrays[name] for name in ("object_spec", "scene_seeds", "command") if name in arrays.files}
            recorded_spec = str(recorded["object_spec"]) if "object_spec" in recorded else None
            refuse_held_out(recorded_spec, allow_held_out, "--data", source=str(cached))
            training = {"objects": recorded_spec, "seeds": recorded["scene_seeds"].tolist() if "scene_seeds" in recorded else [],
                        "command": command, "data_commands": [str(recorded["command"])] if "command" in recorded else [],
                        "pose_uncertainty": dict(EXACT_CELL)}
        else:
            refuse_held_out(object_spec, allow_held_out)
            scenario_list = [name.strip() for name in scenarios.split(",") if name.strip()]
            features, labels, objects = label_hands(object_spec, scenario_list, scenes, seed, hands_per_scene, segmentation)
            training = {"objects": object_spec, "seeds": scene_seeds(seed, scenes), "command": command,
                        "pose_uncertainty": dict(EXACT_CELL)}
            if cached is not None:
                data.mkdir(parents=True, exist_ok=True)
                np.savez(cached, features=features, labels=labels, objects=objects, object_spec=np.array(object_spec),
                         scene_seeds=np.array(training["seeds"], dtype=np.int64), command=np.array(command))
        if labels.all() or not labels.any():
            raise click.ClickException(f"all {len(labels)} labels are {bool(labels[0])}: nothing to learn from")
        test = object_holdout(objects, seed)
        train = ~test
        held = make_model().fit(features[train], labels[train])
        accuracy = held.score(features[test], labels[test])
        auc = _auc(held.predict_proba(features[test]), labels[test])
        classifier = make_model().fit(features, labels)
        classifier.save(out, {
            "kind": kind, "objects": object_spec, "scenarios": scenarios, "segmentation": segmentation, "scenes": scenes, "hands_per_scene": hands_per_scene, "seed": seed,
            "labels_reused_from": str(cached) if reused else None, "examples": int(len(labels)), "positives": int(labels.sum()), "holdout_accuracy": accuracy, "holdout_auc": auc,
            "holdout_hands": int(test.sum()), "holdout_positive_rate": float(labels[test].mean()) if test.any() else None,
            "training": training,
        })
        click.echo(f"{len(labels)} hands, {int(labels.sum())} lifted; on the hands of a 20 % hold-out of the objects "
                   f"accuracy {accuracy:.3f} (lifted rate there {labels[test].mean():.3f}), ROC AUC "
                   f"{'n/a' if auc is None else f'{auc:.3f}'}; wrote {out} and {out.with_suffix('.json')}")
