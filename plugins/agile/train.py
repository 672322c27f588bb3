"""``grasp-daemon train agile``: physics labels for this detector's own hands, and the classifier.

Scenes of tuning objects (random_urdfs 000-399 by default) are rendered from the one
camera the daemon has, segmented by the built-in mog2 + tabletop stages, and the
detector's hands (geometric, no classifier) executed in the PyBullet gripper: lifted or
not is the label.  Seeded: the same command gives the same model.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .params import AgileParams

FIRST_HELD_OUT_RANDOM_URDF = 400


def held_out(object_spec: str) -> list[str]:
    """The held-out objects a SPEC names: random_urdfs 400-999 and every other pybullet_data
    object (shapes of one's own, given by absolute path, are allowed)."""
    from grasp_daemon.sim.scene import parse_object_spec

    refused = []
    for urdf in parse_object_spec(object_spec):
        if urdf.startswith("random_urdfs/"):
            if int(urdf.split("/")[1]) >= FIRST_HELD_OUT_RANDOM_URDF:
                refused.append(urdf)
        elif not Path(urdf).is_absolute():
            refused.append(urdf)
    return refused


def label_hands(object_spec: str, scenes: int, seed: int, hands_per_scene: int, progress: bool = True):
    from grasp_daemon.benchmark import scene_seeds
    from grasp_daemon.plugins import make_plugin_manager, registered_stages
    from grasp_daemon.protocol import decode_frame
    from grasp_daemon.sim.camera import frame_payload
    from grasp_daemon.sim.gripper import GraspSimulator
    from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene
    from grasp_daemon.types import DetectionInput, GraspPose, GripperLimits

    from .detector import AgileDetector

    stages = registered_stages(make_plugin_manager())
    background_spec = stages[("background", "mog2")].spec
    segmenter_spec = stages[("segmentation", "tabletop")].spec
    detector = AgileDetector(AgileParams())
    gripper = GripperLimits()
    rng = np.random.default_rng(seed)
    features, labels = [], []
    for index, scene_seed in enumerate(scene_seeds(seed, scenes)):
        spec = SceneSpec.from_object_spec(object_spec, 3, scene_seed, camera=CameraSpec(width=320, height=240))
        with TabletopScene(spec) as scene:
            background = decode_frame(frame_payload(scene.render_background(), 0, 0, "16UC1", True, None))
            frame = decode_frame(frame_payload(scene.render(), 1, 1, "16UC1", False, scene.scene_description()))
            description = scene.scene_description()
        model = background_spec.factory(background_spec.params())
        model.apply(background)
        foreground = model.apply(frame)
        segmentation = segmenter_spec.factory(segmenter_spec.params()).segment(frame, foreground)
        inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=gripper)
        hands, counts, handle_sizes = detector.scored_hands(inputs)
        if not hands:
            continue
        chosen = rng.choice(len(hands), size=min(hands_per_scene, len(hands)), replace=False)
        with GraspSimulator.from_scene_description(description) as simulator:
            for i in chosen:
                hand = hands[i]
                pose = GraspPose.from_axes(hand.position, hand.approach, hand.closing, width=hand.width, score=0.0,
                                           detector="agile", frame_id=1, stamp_ns=1, segment_id=hand.segment_id)
                labels.append(simulator.execute(pose).success)
        features.append(detector.features([hands[i] for i in chosen], counts[chosen], handle_sizes[chosen],
                                          gripper.max_opening))
        if progress:
            click.echo(f"scene {index + 1}/{scenes}: {len(labels)} labels, {int(np.sum(labels))} lifted", err=True)
    return np.concatenate(features), np.asarray(labels, dtype=bool)


def register(cli) -> None:
    @cli.commands["train"].command("agile")
    @click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
                  help="model file (.npz; its .json is written beside it)")
    @click.option("--data", "data", type=click.Path(file_okay=False, path_type=Path), default=None,
                  help="keep the labelled hands here (labels.npz), and reuse them if present")
    @click.option("--objects", "object_spec", default="random:0-399", show_default=True, help="tuning objects only")
    @click.option("--scenes", type=click.IntRange(min=1), default=60, show_default=True)
    @click.option("--hands-per-scene", type=click.IntRange(min=1), default=12, show_default=True)
    @click.option("--seed", type=int, default=1, show_default=True,
                  help="scene seeds of scene_seeds(SEED): 1, so they differ from the benchmark's default 0")
    @click.option("--C", "C", type=click.FloatRange(min=0, min_open=True), default=0.001, show_default=True,
                  help="inverse regularisation strength")
    def train_agile(out, data, object_spec, scenes, hands_per_scene, seed, C) -> None:
        """Label agile's own hands in simulation and fit its grasp classifier."""
        from .classifier import GraspClassifier

        refused = held_out(object_spec)
        if refused:
            raise click.BadParameter(f"{', '.join(refused[:3])}{' ...' if len(refused) > 3 else ''}: held out; train on random:0-399 and your own shapes",
                                     param_hint="--objects")
        cached = data / "labels.npz" if data is not None else None
        reused = cached is not None and cached.is_file()
        if reused:
            with np.load(cached, allow_pickle=False) as arrays:
                features, labels = arrays["features"], arrays["labels"]
        else:
            features, labels = label_hands(object_spec, scenes, seed, hands_per_scene)
            if cached is not None:
                data.mkdir(parents=True, exist_ok=True)
                np.savez(cached, features=features, labels=labels)
        if labels.all() or not labels.any():
            raise click.ClickException(f"all {len(labels)} labels are {bool(labels[0])}: nothing to learn from")
        order = np.random.default_rng(seed).permutation(len(labels))
        split = int(0.8 * len(labels))
        train, test = order[:split], order[split:]
        held = GraspClassifier(C=C).fit(features[train], labels[train])
        accuracy = held.score(features[test], labels[test])
        classifier = GraspClassifier(C=C).fit(features, labels)
        classifier.save(out, {
            "objects": object_spec, "scenes": scenes, "hands_per_scene": hands_per_scene, "seed": seed,
            "labels_reused_from": str(cached) if reused else None, "examples": int(len(labels)), "positives": int(labels.sum()), "holdout_accuracy": accuracy,
        })
        click.echo(f"{len(labels)} hands, {int(labels.sum())} lifted; accuracy on a 20 % hold-out {accuracy:.3f}; "
                   f"wrote {out} and {out.with_suffix('.json')}")
