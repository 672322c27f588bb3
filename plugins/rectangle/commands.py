"""``grasp-daemon train rectangle`` and ``grasp-daemon evaluate rectangle``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from grasp_daemon.formats.npz import EXACT_CELL
from grasp_daemon.training_cli import allow_held_out_option, command_line, refuse_held_out


def _common(function):
    options = [
        click.option("--data", "data", required=True, multiple=True,
                     type=click.Path(exists=True, file_okay=False, path_type=Path),
                     help="Cornell-layout directory (grasp-daemon dataset generate, or the real Cornell set, which "
                          "does not record its objects: --allow-held-out); repeat it to use several"),
        click.option("--workers", default=1, show_default=True, type=click.IntRange(1), help="processes grading in the simulator"),
        click.option("--perturbations", default=2, show_default=True, type=click.IntRange(0),
                     help="perturbed executions per rectangle for its grade (0: the single recorded outcome)"),
        click.option("--perturb-failures/--no-perturb-failures", default=False, show_default=True,
                     help="also re-execute rectangles whose recorded execution failed (else they keep grade 0)"),
        click.option("--groups", default="image,cloud", show_default=True,
                     help="feature groups, comma-separated: image, cloud, fpfh, nonlinear (the shipped model's: image,cloud)"),
        click.option("--C", "C", default=0.01, show_default=True, type=click.FloatRange(min=0, min_open=True),
                     help="SVM regularisation"),
        click.option("--seed", default=0, show_default=True, type=int),
        allow_held_out_option,
    ]
    for option in reversed(options):
        function = option(function)
    return function


def _settings(groups: str, C: float, seed: int, perturbations: int, perturb_failures: bool):
    from grasp_daemon_plugins.rectangle import features as F
    from grasp_daemon_plugins.rectangle.grading import Perturbation
    from grasp_daemon_plugins.rectangle.training import TrainSettings

    try:
        # In the canonical order, so that "cloud,image" is the same setting as the ablation's image+cloud.
        names = F.FeatureGroups.from_names(g.strip() for g in groups.split(",") if g.strip()).names
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--groups") from None
    return TrainSettings(C=C, seed=seed, groups=names), Perturbation(executions=perturbations,
                                                                     perturb_failures=perturb_failures, seed=seed)


def _dataset_records(data: tuple[Path, ...], allow_held_out: bool) -> list:
    """Each directory's :class:`~grasp_daemon.sim.dataset.DatasetRecord` (None: it records none, as the
    real Cornell set), after refusing held-out objects or unrecorded ones unless allowed."""
    from grasp_daemon.sim.dataset import read_dataset_record

    records = [read_dataset_record(directory) for directory in data]
    for directory, record in zip(data, records):
        refuse_held_out(None if record is None else record.objects, allow_held_out, "--data", source=str(directory))
    return records


def _training_block(records: list, command: str) -> dict:
    """The model's training block: the datasets' objects (None if one does not say), scene seeds and commands."""
    known = [record for record in records if record is not None]
    return {"objects": ",".join(dict.fromkeys(record.objects for record in known)) if len(known) == len(records) else None,
            "seeds": [seed for record in known for seed in record.seeds], "command": command,
            "data_commands": [record.command for record in known if record.command], "pose_uncertainty": dict(EXACT_CELL)}


def add_commands(cli) -> None:
    train_group = cli.commands["train"]
    evaluate_group = cli.commands["evaluate"]

    @train_group.command("rectangle")
    @_common
    @click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path),
                  help="model path: writes OUT.npz and OUT.json")
    def train_rectangle(data, workers, perturbations, perturb_failures, groups, C, seed, allow_held_out, out):
        """Train the rectangle ranker on physics-graded rectangles of Cornell-layout directories."""
        from grasp_daemon_plugins.rectangle import search as S
        from grasp_daemon_plugins.rectangle.training import fit, load_features

        training = _training_block(_dataset_records(data, allow_held_out), command_line(click.get_current_context()))
        train, perturbation = _settings(groups, C, seed, perturbations, perturb_failures)
        wall, cpu = time.perf_counter(), time.process_time()
        features = load_features(list(data), perturbation, S.SearchSettings(), workers=workers, progress=True)
        model = fit(features, train, metadata={"data": [str(d) for d in data], "perturbation": perturbation.__dict__,
                                               "training": training})
        paths = model.save(out)
        click.echo(f"trained on {model.metadata['rectangles']} rectangles of {model.metadata['images']} images, "
                   f"{model.metadata['pairs']} pairs; train pairwise accuracy "
                   f"{model.metadata['pairwise_accuracy_train']['full']:.3f}")
        click.echo(f"wrote {paths[0]} and {paths[1]} in {time.perf_counter() - wall:.0f} s wall "
                   f"(this process: {time.process_time() - cpu:.0f} s CPU)")

    @evaluate_group.command("rectangle")
    @_common
    @click.option("--split", "split_kind", default="object", show_default=True, type=click.Choice(["image", "object"]))
    @click.option("--ablation/--no-ablation", default=True, show_default=True,
                  help="choose among seed 000 Table 2's feature subsets by object-wise cross-validation on the "
                       "training part (the test part is used once, for the chosen setting)")
    @click.option("--test-share", default=0.2, show_default=True, type=click.FloatRange(0.05, 0.9),
                  help="share of the images or objects held out for the test")
    @click.option("--select/--no-select", default=False, show_default=True,
                  help="also choose C, the grade gap and the pairs per image by object-wise cross-validation on "
                       "the training part (the test part is used once, for the chosen setting)")
    @click.option("--grid-labels/--no-grid-labels", default=False, show_default=True,
                  help="also score against denser ground truth: each test object's grid of top-down grasps, "
                       "executed in the simulator (cached in DIR/rectangle_grid)")
    @click.option("--grid-spacing", default=0.01, show_default=True, type=click.FloatRange(min=0.002),
                  help="m between the grid grasps' centres")
    @click.option("--physics/--no-physics", default=False, show_default=True,
                  help="also execute each test image's top rectangle in the simulator (a physics top-1, "
                       "reported beside seed 000's metric)")
    @click.option("--json", "json_out", default=None, type=click.Path(dir_okay=False, path_type=Path))
    def evaluate_rectangle(data, workers, perturbations, perturb_failures, groups, C, seed, allow_held_out, split_kind,
                           ablation, test_share, select, grid_labels, grid_spacing, physics, json_out):
        """Top-1 rectangle accuracy (seed 000 §6) on a held-out share of the images or objects."""
        from grasp_daemon_plugins.rectangle import search as S
        from grasp_daemon_plugins.rectangle.grid_labels import GridSettings
        from grasp_daemon_plugins.rectangle.training import SELECTION_GRID, evaluate

        _dataset_records(data, allow_held_out)  # it trains on part of the data, and --select tunes on it
        train, perturbation = _settings(groups, C, seed, perturbations, perturb_failures)
        grid = GridSettings(spacing_m=grid_spacing, seed=seed) if grid_labels else None
        report = evaluate(list(data), split_kind, perturbation, train, S.SearchSettings(), ablation=ablation,
                          workers=workers, test_share=test_share, candidates=list(SELECTION_GRID) if select else None,
                          grid=grid, physics=physics, progress=True)
        click.echo(f"split {split_kind}: {report['train_images']} train images, {report['test_images']} test images "
                   f"({report['test_objects']} objects)")
        if "cross_validation" in report:
            click.echo(f"validation top-1 ({report['selection']['folds']}-fold object-wise cross-validation on the "
                       f"train images; the test images were not used), by {report['selection']['by']}:")
            for result in report["cross_validation"]:
                dense = (f", with grid labels {result['with_grid_labels']['top1_accuracy']:.3f}"
                         if "with_grid_labels" in result else "")
                click.echo(f"  {'+'.join(result['groups']):<28} C {result['C']:<6g} gap {result['min_grade_gap']:<4g} "
                           f"pairs {result['max_pairs_per_image']:<4d} {result['top1_accuracy']:.3f}{dense}"
                           f"{'  <- chosen' if result['chosen'] else ''}")
        click.echo(f"test part, scored once with setting {report['train']}:")
        low, high = report["wilson_95"]
        click.echo(f"top-1 accuracy {report['top1_accuracy']:.3f} [{low:.3f}, {high:.3f}] (seed 000 metric), "
                   f"{report['top1_accuracy_jaccard']:.3f} (Jaccard > 25 %)")
        if "fixed_rectangle_baseline" in report:
            base = report["fixed_rectangle_baseline"]
            click.echo(f"fixed-rectangle baseline {base['overlap']:.3f} / {base['jaccard']:.3f}")
        click.echo(f"misses by kind: {report['misses']['counts']}")
        if "physics_top1" in report:
            top = report["physics_top1"]
            low, high = top["wilson_95"]
            click.echo(f"physics top-1: {top['lifted']}/{top['images']} top rectangles lift ({top['top1_lifted']:.3f} "
                       f"[{low:.3f}, {high:.3f}]); misses that lift: {top.get('misses_lifted')}")
        if "with_grid_labels" in report:
            dense = report["with_grid_labels"]
            low, high = dense["wilson_95"]
            click.echo(f"with grid labels ({report['grid']['positives_recorded']} -> {report['grid']['positives_with_grid']} "
                       f"positive rectangles): top-1 {dense['top1_accuracy']:.3f} [{low:.3f}, {high:.3f}] (seed 000 metric), "
                       f"{dense['top1_accuracy_jaccard']:.3f} (Jaccard); misses by kind: {dense['misses']['counts']}")
            if "fixed_rectangle_baseline" in dense:
                base = dense["fixed_rectangle_baseline"]
                click.echo(f"fixed-rectangle baseline with grid labels {base['overlap']:.3f} / {base['jaccard']:.3f}")
        if json_out is not None:
            json_out.parent.mkdir(parents=True, exist_ok=True)
            json_out.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
            click.echo(f"wrote {json_out}", err=True)
