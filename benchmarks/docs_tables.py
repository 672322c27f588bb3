"""Regenerate every table of docs/benchmarks.md and docs/real_cell.md from its JSON in docs/results/.

    .venv/bin/python benchmarks/docs_tables.py           # rewrite the tables
    .venv/bin/python benchmarks/docs_tables.py --check   # exit 1 when a table would change

A table sits between ``<!-- generated:NAME:begin -->`` and ``<!-- generated:NAME:end -->`` and
is rendered from ``results/NAME.json`` beside the docs files, or from ``results/NAME.RUN.json``
for each run of a table of several runs (``SECTIONS`` below lists them).  Each JSON is what a
benchmark script's ``--json`` writes: {"command", "commit", "date", "figures"}; the table ends
with a line naming the commit, date and command of each run.  A missing JSON is an error, and so
is a registered table that none of the docs files has (or that two have).

The judge's table (``judge``) joins the ``grasp-daemon benchmark --json`` reports of every
policy on the same scenes under one ceiling (``grasp_daemon.sim.benchmark.with_ceiling``).

A command that writes bare figures (``grasp-daemon benchmark|evaluate ... --json FILE``, or no JSON at
all: then the figures are written by hand) gets the same envelope from

    .venv/bin/python benchmarks/docs_tables.py record FILE --command "grasp-daemon evaluate ..."

which wraps FILE in place (commit: HEAD, date: today).  A figure measured before its JSON
existed is recorded with ``--commit C --date D --recorded-from-docs``, its figures copied from
the table it was in: its line then says "recorded at" instead of "measured at".
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from _toolkit import REPO, envelope, parser, sign_test_p

Figures = Any  # one run's "figures": what its script wrote
Runs = dict[str, Figures]  # run name -> figures, in the registry's order


# Formatting: the docs' conventions (a space before %, a thousands space, en dashes for ranges).

def table(header: list[str], rows: list[list[Any]], align: str = "") -> str:
    """A Markdown table; ``align`` is its ``|---|`` line without the outer bars (default: all left)."""
    lines = ["| " + " | ".join(str(cell) for cell in line) + " |" for line in (header, *rows)]
    lines.insert(1, f"|{align or '|'.join(['---'] * len(header))}|")
    return "\n".join(lines)


def count(n: int) -> str:
    return f"{n:,}".replace(",", " ")


def ms(value: float, digits: int = 1) -> str:
    return f"{value:.{digits}f} ms"


def percent(share: float, digits: int = 1) -> str:
    return f"{100 * share:.{digits}f} %"


def interval(ci95: list[float]) -> str:
    low, high = ci95
    return f"[{100 * low:.1f}, {100 * high:.1f}]"


def span(values: list[float], unit: str = " ms", digits: int = 1) -> str:
    """``a–b`` over several runs, or the one value."""
    low, high = min(values), max(values)
    return f"{low:.{digits}f}{unit}" if f"{low:.{digits}f}" == f"{high:.{digits}f}" else f"{low:.{digits}f}–{high:.{digits}f}{unit}"


def bold(text: str) -> str:
    return f"**{text}**"


def code_list(names: str) -> str:
    """"sparse,clutter" -> "`sparse`, `clutter`"."""
    return ", ".join(f"`{name}`" for name in names.split(","))


def single(render: Callable[[Figures], str]) -> Callable[[Runs], str]:
    """A table of one run."""
    return lambda runs: render(*runs.values())


# One render function per table shape.

def scene_census(f: Figures) -> str:
    height, width = f["resting_height_cm"], f["narrowest_width_cm"]
    return table(
        [f"`{f['scenario']}`, {f['objects']} objects of `{f['object_spec']}` on {f['scenes']} scenes", "value"],
        [["resting height: median; 2–4 / 7–10 / 10–15 cm",
          f"{height['median']:.1f} cm; " + " / ".join(percent(height["shares"][cell], 0) for cell in ("2-4", "7-10", "10-15"))],
         ["narrowest horizontal width: median; 6–7.5 cm (within 2 cm of the 8 cm opening)",
          f"{width['median']:.1f} cm; {percent(width['shares']['6-7.5'], 0)}"]])


def scene_determinism(runs: Runs) -> str:
    return table(["scenario", "scenes built forwards, then backwards in one process", "scenes that differ"],
                 [[f"`{f['scenario']}`", f["scenes"], len(f["differing_scenes"])] for f in runs.values()])


def detector_latency(runs: Runs) -> str:
    """Runs of benchmarks/detector_latency.py: repeated runs of one setting share a row (the range
    of their p50s and p95s), and a run's ``--sweep`` or ``--compare`` variants get a row each."""
    settings: dict[tuple, list[Figures]] = {}
    for f in runs.values():
        settings.setdefault((f["objects_per_scene"], f["first_seed"], f["frames"]), []).append(f)
    first = next(iter(runs.values()))
    rows = []
    for index, ((objects, first_seed, frames), same) in enumerate(settings.items()):
        seeds = f", seeds {first_seed}–{first_seed + frames - 1}" if first_seed else ""
        repeated = f", {len(same)} runs" if len(same) > 1 else ""
        p50 = span([f["cpu_ms"]["detector"]["p50_ms"] for f in same])
        rows.append([f"{objects} objects ({same[0]['segments_per_frame']:.1f} segments, {same[0]['poses_per_frame']:.1f} poses "
                     f"a frame), {frames} frames{seeds}{repeated}", bold(p50) if index == 0 else p50,
                     span([f["cpu_ms"]["detector"]["p95_ms"] for f in same])])
        for f in same:
            for label, variant in f["variants"].items():
                rows.append([f"`{label}` instead, interleaved on the same {frames} frames", ms(variant["p50_ms"]),
                             ms(variant["p95_ms"])])
    return table([f"`{first['config']}`: detector CPU per {first['width']}×{first['height']} frame, objects of "
                  f"`{first['objects']}`", "p50", "p95"], rows)


def haf_training(f: Figures) -> str:
    data = f["training_data"]
    return table(["training the shipped model", "value"], [
        [f"labelled grasps ({data['scenes']} scenes of {code_list(data['scenarios'])} in turn, "
         f"{data['candidates_per_segment']} candidates a segment)",
         f"{count(f['samples'])}, {percent(f['positives'] / f['samples'], 0)} lifted"],
        ["labelling, 2 workers", f"≈ {f['labelling_wall_min']} min wall (an upper bound: not measured on an idle machine)"],
        [f"fit: {count(f['pool'])} random features → {f['selected']} by F-score, + 21 symmetry + 3 unknown-share; RBF SVM",
         f"{f['fit_cpu_s']} s CPU; C = {f['best_params']['C']:g}, γ = {f['best_params']['gamma']:g}"],
        [f"CV average precision (positives {f['positives'] / f['samples']:.3f}); support vectors; model size",
         f"{f['cv_average_precision']:.3f}; {count(f['support_vectors'])}; {f['model_mb']} MB"],
    ])


def agile_training(f: Figures) -> str:
    return table(["training the shipped forest", "value"], [
        [f"labelled hands ({f['scenes']} scenes each of {code_list(f['scenarios'])}, "
         f"{f['hands_per_scene']} hands a scene)", f"{count(f['examples'])}, {count(f['positives'])} lifted"],
        ["labelling", f"{f['labelling_wall_min']} min wall (an upper bound: not measured on an idle machine)"],
        [f"fit: {f['n_estimators']} trees, leaves ≥ {f['min_samples_leaf']} hands", f"{f['fit_cpu_s']} s CPU; {f['model_kb']} KB"],
        [f"object-wise hold-out ({f['holdout_hands']} hands): ROC AUC; accuracy", f"{f['holdout_auc']:.3f}; {f['holdout_accuracy']:.3f}"],
    ])


def rectangle_top1(runs: Runs) -> str:
    """``grasp-daemon evaluate rectangle --grid-labels --physics --json``: the setting chosen by object-wise
    cross-validation on the training images (``--select``), then the shipped setting, each scored once on the test images."""
    chosen, shipped = runs["chosen"], runs["shipped"]

    def setting(f: Figures) -> str:
        train = f["train"]
        return f"{' + '.join(train['groups'])}, C {train['C']:g}, grade gap {train['min_grade_gap']:g}"

    def validation(f: Figures) -> str:
        rows = [row for row in chosen["cross_validation"] if row["C"] == f["train"]["C"]
                and row["min_grade_gap"] == f["train"]["min_grade_gap"] and row["groups"] == f["train"]["groups"]
                and row["max_pairs_per_image"] == f["train"]["max_pairs_per_image"]]
        dense = rows[0]["with_grid_labels"]
        return f"{percent(dense['top1_accuracy'])} {interval(dense['wilson_95'])}"

    def cells(f: Figures, headline: bool) -> list[str]:
        dense, physics = f["with_grid_labels"], f["physics_top1"]
        grid = f"{percent(dense['top1_accuracy'])} {interval(dense['wilson_95'])}"
        return [f"{percent(f['top1_accuracy'])} {interval(f['wilson_95'])}", bold(grid) if headline else grid,
                f"{percent(physics['top1_lifted'])} {interval(physics['wilson_95'])}", validation(f)]

    return table(
        [f"setting (test: {chosen['test_images']} images of {chosen['test_objects']} objects not trained on, "
         "seed 000's metric)", "test: recorded labels", "test: recorded + grid labels", "test: physics",
         f"validation: {chosen['selection']['folds']}-fold object-wise, {chosen['train_images']} training images, grid labels"],
        [[f"chosen on the training images: {setting(chosen)}", *cells(chosen, True)],
         [f"shipped model: {setting(shipped)} (its groups once chosen on these test images)", *cells(shipped, False)]])


def rectangle_training(f: Figures) -> str:
    """``/usr/bin/time -v`` of the README's two commands (they write no JSON): figures by hand."""
    data, train = f["dataset_generate"], f["train_rectangle"]
    total_s = data["wall_s"] + train["wall_s"]
    return table([f"training from scratch, {f['workers']} workers", "wall", "user CPU"], [
        [f"`dataset generate`: {data['scenes']} scenes, {count(data['executed_grasps'])} executed grasps",
         minutes(data["wall_s"]), f"{data['user_cpu_s']} s"],
        [f"`train rectangle`: grading ({train['perturbations']} perturbations), features, the fit "
         f"({count(train['pairs'])} pairs, {train['fit_s']} s)", minutes(train["wall_s"]), f"{train['user_cpu_s']} s"],
        [bold("total") + ("; the model written is the shipped `rectangle.npz` byte for byte" if f["identical_to_shipped"] else ""),
         bold(minutes(total_s)), f"{count(data['user_cpu_s'] + train['user_cpu_s'])} s"],
    ])


def minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {round(seconds % 60)} s"


def paired(runs: Runs) -> str:
    """benchmarks/paired.py runs named OTHER.seedS: agile (side a) against OTHER on seed S, pooled over the seeds."""
    others: dict[str, dict[str, Figures]] = {}
    for name, f in runs.items():
        other, seed = name.split(".")
        others.setdefault(other, {})[seed.removeprefix("seed")] = f
    seeds = list(next(iter(others.values())))
    rows = []
    for other, by_seed in others.items():
        a_only, b_only = sum(f["a_only"] for f in by_seed.values()), sum(f["b_only"] for f in by_seed.values())
        first = next(iter(by_seed.values()))
        rows.append([f"{first['a']} vs `{first['b']}`", *(f"{f['a_only']} / {f['b_only']}" for f in by_seed.values()),
                     bold(f"{a_only} / {b_only}, p = {sign_test_p(a_only, b_only):.2g}")])
    first = next(iter(next(iter(others.values())).values()))
    return table([f"`standing`, per object, first attempt: only {first['a']} lifts / only the other lifts",
                  *(f"seed {seed}" for seed in seeds), "pooled, exact sign test"], rows)


def perception_latency(f: Figures) -> str:
    segmenters = f["segmenters"]
    background = next(iter(segmenters.values()))["background_cpu_ms"]
    rows = [["background `mog2`", ms(background["p50_ms"]), ms(background["p95_ms"])]]
    for name, figures in segmenters.items():
        rows.append([f"segmentation `{name}`", ms(figures["segmentation_cpu_ms"]["p50_ms"]), ms(figures["segmentation_cpu_ms"]["p95_ms"])])
        if name == "tabletop":
            both = figures["both_cpu_ms"]
            rows.append([bold("background + `tabletop`") + " (the default config)", bold(ms(both["p50_ms"])), ms(both["p95_ms"])])
    return table([f"CPU per {f['width']}×{f['height']} frame, {f['objects_per_scene']} objects, one core, "
                  f"{f['scenes']} scenes × {f['repeats']}", "p50", "p95"], rows)


def segmentation_eval(runs: Runs) -> str:
    """``grasp-daemon evaluate segmentation --json`` per scenario; the best recall of each in bold."""
    first = next(iter(runs.values()))
    rows = []
    for f in runs.values():
        best = max(score["object_recall"] for score in f["segmenters"])
        for score in f["segmenters"]:
            recall = percent(score["object_recall"])
            scene = f"`{f['scenario']}`" + ("" if f.get("sensor", "ideal") == "ideal" else f", {f['sensor']} sensor")
            rows.append([scene, f"`{score['segmenter']}`", score["objects"],
                         f"{bold(recall) if score['object_recall'] == best else recall} {interval(score['object_recall_ci95'])}",
                         score["over_segmented"], score["under_segmented"], f"{score['segments_per_frame']:.2f}"])
    return table([f"judge preset (seed {first['seed']}, {first['width']}×{first['height']})", "segmenter", "objects",
                  "object recall [95 % CI]", "over-segmented", "under-segmented", "segments a frame"], rows)


def daemon_latency(f: Figures) -> str:
    latency = f["latency_ms"]
    return table([f"one frame at a time, {f['frames']} frames of {f['width']}×{f['height']} ({f['frame_mb']:.2f} MB)", "value"], [
        ["put() → GraspMessage: p50 / p95 / max",
         bold(f"{latency['p50_ms']:.1f}") + f" / {latency['p95_ms']:.1f} / {ms(latency['max_ms'])}"],
        ["the daemon's own total, p50", ms(f["in_daemon_total_p50_ms"])],
        [f"RSS after 10 / {f['frames']} frames (daemon and publisher in one process)",
         f"{f['rss_mb_early']:.0f} / {f['rss_mb_at_end']:.0f} MB"],
    ])


def daemon_throughput(f: Figures) -> str:
    latency, stages = f["latency_ms"], f["in_daemon_p50_ms"]
    backlog = "no backlog" if f["last_third_p50_ms"] <= f["first_third_p50_ms"] else "a growing backlog"
    return table([f"a {f['rate_hz']:g} Hz camera (own process) for {f['seconds']:.0f} s, {f['width']}×{f['height']}", "value"], [
        [f"answered frames of {f['frames']}", bold(f"{f['answered']} ({f['answered_per_s']:.1f} a second)")
         + f"; {f['frames'] - f['answered']} skipped by the newest-frame inbox"],
        ["put() → answer: p50 / p95; p50 of the first / last third",
         f"{latency['p50_ms']:.1f} / {ms(latency['p95_ms'])}; {f['first_third_p50_ms']:.1f} / {ms(f['last_third_p50_ms'])} ({backlog})"],
        [f"in the daemon, wall p50: {' / '.join(stage for stage in stages if stage != 'total')}",
         " / ".join(f"{value:.1f}" for stage, value in stages.items() if stage != "total") + " ms"],
        ["daemon CPU per answered frame", ms(f["cpu_ms_per_answer"])],
    ])


def frame_memory(runs: Runs) -> str:
    first = next(iter(runs.values()))
    return table([f"one background and one scene frame through `{first['config']}` (`{first['detector']}`)", "peak RSS",
                  "after start-up", "CPU for the scene frame"],
                 [[f"{f['width']} × {f['height']}", f"{f['peak_rss_mb']} MB", f"{f['startup_rss_mb']} MB",
                   f"{f['scene_frame_cpu_s']:.2f} s"] for f in runs.values()])


def grasp_cost(f: Figures) -> str:
    rows = []
    for outcome, cost in f["cpu_ms_by_outcome"].items():
        spread = [ms(cost["mean"]), ms(cost["p95"]), ms(cost["max"])] if cost["n"] > 1 else ["", "", ""]
        if outcome == "all":
            rows.append([bold("all"), cost["n"], ms(cost["median"]), bold(spread[0]), *spread[1:]])
        else:
            rows.append([f"`{outcome}`", cost["n"], ms(cost["median"]), *spread])
    return table([f"every `pca` pose on {f['scenes']} scenes of {f['objects_per_scene']} objects, executed by `GraspSimulator` "
                  f"({f['grasps_per_cpu_s']:.0f} a CPU-second)", "n", "median", "mean", "p95", "max"], rows)


def sensor_cost(runs: Runs) -> str:
    """benchmarks/sensor_cost.py per sensor model: one core's CPU per frame, split into renders and the model."""
    rows = [[f"`{f['sensor']}`", f"{f['width']}×{f['height']}", bold(ms(f["frame_cpu_ms"], 0)),
             f"{f['renders']} × {ms(f['render_cpu_ms'], 0)}", ms(f["model_cpu_ms"], 0)] for f in runs.values()]
    frames = {f["frames"] for f in runs.values()}
    return table(["sensor model (docs/sensors.md)", "frame", f"CPU per frame (median of {', '.join(map(str, sorted(frames)))})", "PyBullet renders",
                  "the model's own work"], rows)


def depth_filter_cost(f: Figures) -> str:
    """benchmarks/depth_filter_cost.py: one core's CPU per frame of the chain and of each filter."""
    parts = [("the chain, default settings", "chain_ms"), ("spatial (2 iterations)", "spatial_ms"),
             ("spatial, 1 iteration", "spatial_iterations_1_ms"), ("temporal", "temporal_ms"),
             ("hole filling, nearest", "hole_filling_ms"), ("hole filling, farthest", "hole_filling_farthest_ms"),
             ("hole filling, left", "hole_filling_left_ms")]
    rows = [[name if key != "chain_ms" else bold(name), ms(f[key]["p50_ms"]), ms(f[key]["p95_ms"])]
            for name, key in parts if key in f]
    return table([f"depth filter on {f['frames']} stereo-model frames, {f['width']}×{f['height']} "
                  f"({percent(f['invalid_share'], 0)} holes), one core", "CPU p50", "CPU p95"], rows)


def dataset_speed(f: Figures) -> str:
    """``grasp-daemon dataset generate`` prints these (no JSON writer): figures by hand."""
    return table([f"`dataset generate`, {f['scenes']} scenes of one object, {f['grasps_per_object']} grasps each, "
                  f"{f['width']}×{f['height']}", "value"], [
        [f"labelled grasps; wall with {f['workers']} workers",
         f"{count(f['labelled_grasps'])}; {f['wall_s']} s: " + bold(f"{f['labelled_per_s']} labelled grasps a second")],
        ["CPU per executed grasp", ms(f["cpu_ms_per_grasp"])],
        ["lifted; Cornell rectangles", f"{percent(f['lifted_share'])}; {f['cornell_positive']} positive, {f['cornell_negative']} negative"],
        ["failures", ", ".join(f"{reason} {n}" for reason, n in f["failures"].items())],
    ])


def gate_fuzz(runs: Runs) -> str:
    reasons = list(next(iter(runs.values()))["refused"])
    return table(["seed", "poses", "passed", "unsafe", "refused: " + " / ".join(reasons), "CPU"],
                 [[f["seed"], count(f["poses"]), count(f["passed"]), bold(f["unsafe"]),
                   " / ".join(count(f["refused"][reason]) for reason in reasons),
                   f"{f['cpu_s']:.0f} s ({1000 * f['cpu_s'] / f['poses']:.2f} ms a pose)"] for f in runs.values()])


def soak(runs: Runs) -> str:
    """benchmarks/soak.py's reports, one row each (fuzz, soak or faults)."""
    rows = []
    for f in runs.values():
        alive = "yes" if f["alive_at_end"] else bold("no")
        if f["mode"] == "fuzz":
            errors = dict(f["errors_by_kind"])
            bad = errors.pop("bad_frame", 0)
            answered = f"{count(f['answered_with_poses'])} with poses, {count(bad)} `bad_frame`, {f['unanswered']} unanswered"
            if f["answers_for_another_frame"]:
                answered += f", {f['answers_for_another_frame']} for another frame"
            rows.append([f"`fuzz`, {count(f['frames'])} frames, seed {f['seed']}", answered,
                         f"{sum(errors.values())}, {f['tracebacks_in_log']}", alive, rss_over_frames(f["rss_mb_by_frame"])])
        elif f["mode"] == "soak":
            answers = dict(f["answers_by_kind"])
            poses = answers.pop("poses", 0)
            rows.append([f"`soak`: {count(f['frames_sent'])} valid frames as fast as sent "
                         f"(≈ {f['frames_sent'] / f['wall_s']:.0f} a second, {f['wall_s']:.0f} s)",
                         f"{count(poses)} with poses, {count(f['dropped_newest_wins'])} dropped as newest-wins",
                         f"{sum(answers.values())}, {f['tracebacks_in_log']}", alive, rss_over_frames(f["rss_mb_by_frame"])])
        else:
            rss = f["rss_mb_after_each"]
            growth = span([after - before for before, after in zip(rss, rss[1:])], " MB", 0)
            rows.append([f"`faults`: the router SIGKILLed and restarted {f['restarts']} times, then the camera",
                         f"router back → poses {seconds_span(f['router_back_to_poses_s'])}; camera back → poses "
                         f"{seconds_span(f['camera_back_to_poses_s'])}", f"—, {f['tracebacks_in_log']}", alive,
                         f"{rss[0]:.0f} → {rss[-1]:.0f} MB over the {f['restarts']} restarts (+{growth} each)"])
    return table(["run against a `grasp-daemon run` process", "answered", "other errors, tracebacks", "alive at end", "RSS"], rows)


def rss_over_frames(samples: list[list[float]]) -> str:
    (_, start), *later = samples
    return f"{start:.0f} MB at start, {span([mb for _, mb in later], ' MB', 0)} from frame {count(later[0][0])} on"


def seconds_span(values: list[float | None]) -> str:
    """Times to the next poses; a None is a run that never got them (within the script's minute)."""
    never = values.count(None)
    times = span([v for v in values if v is not None], " s", 2) if never < len(values) else "—"
    return times + (", " + bold(f"{never} never") if never else "")


def mutation(runs: Runs) -> str:
    rows = []
    for modules in runs.values():
        for f in modules:
            mutated = f"`{f['source'].removeprefix('grasp_daemon/')}`"
            if f["functions"]:
                mutated += ": " + ", ".join(f"`{name}`" for name in f["functions"])
            rows.append([f["module"], mutated, f["mutants"], f["killed"], f["equivalent"], f["survived"], bold(percent(f["score"]))])
    return table(["module", "what is mutated", "mutants", "killed", "equivalent", "survived", "score"], rows,
                 "---|---|---:|---:|---:|---:|---:")


def foxglove_overhead(f: Figures) -> str:
    modes, mcap_mb = f["modes"], f["mcap_mb_per_frame"]
    base = modes["disabled"]["loop_mean_ms"]
    rows = []
    for mode, row in modes.items():
        added = "—" if mode == "disabled" else f"+{row['loop_mean_ms'] - base:.3f}"
        compression = mode.partition("MCAP file only (")[2].rstrip(")")
        rows.append([mode, f"{row['loop_mean_ms']:.3f}", f"{row['loop_p95_ms']:.3f}", bold(added) if "client" in mode else added,
                     f"{row['process_mean_ms']:.3f}", f"{mcap_mb[compression]:.2f}" if compression else "—"])
    return table([f"mode, {f['frames']} frames", "loop mean (ms)", "loop p95 (ms)", "added to the loop (ms)", "process mean (ms)",
                  "MCAP MB a frame"], rows)


def ros2_input(f: Figures) -> str:
    rows = [[path, f"{row['mean_ms']:.3f}", f"{row['p50_ms']:.3f}", f"{row['p95_ms']:.3f}",
             bold(f"{row['added_mean_ms']:.3f}") if "added_mean_ms" in row else "—"] for path, row in f.items()]
    return table(["path", "mean ms", "p50 ms", "p95 ms", "added over native (mean)"], rows)


def groups_label(groups: list[str]) -> str:
    return " + ".join(f"`{group}`" for group in groups) + (" only" if len(groups) == 1 else "")


def classifier_training(runs: Runs) -> str:
    """Model JSONs of ``grasp-daemon train shape_context`` (shipped, then one row per other --groups)."""
    first = next(iter(runs.values()))
    rows = [[groups_label(f["groups"]) + (" (shipped)" if index == 0 else ""), f"{f['C']:g}", f"{f['gamma']:g}",
             bold(f"{f['cv_accuracy']:.3f}") if index == 0 else f"{f['cv_accuracy']:.3f}", f.get("support_vectors", "—")]
            for index, f in enumerate(runs.values())]
    indices = first["trained_on"].split(",")[0].rsplit(":", 1)[1]  # "class:cup:0-29,class:bowl:0-29,...": the same for each
    return table([f"training: {first['scenes']} `sorting` scenes of class objects {indices.replace('-', '–')}, "
                  f"{first['views']} segments of {first['objects']} objects", "C", "γ",
                  "CV accuracy (5-fold, grouped by object)", "support vectors"], rows)


def classifier_accuracy(runs: Runs) -> str:
    """``grasp-daemon evaluate classifier --json`` per model and object range (runs "shipped" and "held-out": the shipped model)."""
    classes = ("bowl", "plate")  # the two a round outline confuses
    rows = []
    for name, f in runs.items():
        accuracy = percent(f["accuracy"])
        objects = f"objects {f['indices'].replace('-', '–')}" + (", " + bold("held out") if name == "held-out" else "")
        rows.append([f"{groups_label(f['groups'])}{' (shipped)' if name == 'shipped' else ''}, {objects}", f"{f['views']} ({f['objects']})",
                     bold(accuracy) if name in ("shipped", "held-out") else accuracy, percent(f["object_accuracy"], 0),
                     *(percent(f["per_class_accuracy"][c]) for c in classes)])
    return table(["feature groups", "views (objects)", "accuracy", "object-wise", *classes], rows)


def classifier_latency(f: Figures) -> str:
    cpu = f["classifier_cpu_ms"]
    return table([f"classifier stage CPU, {f['frames']} frames of {f['objects']} objects ({f['segments_per_frame']:.1f} segments), "
                  f"{f['repeats']} runs each, one core", "p50", "p95", "max"],
                 [["`shape_context`", bold(ms(cpu["p50_ms"], 2)), ms(cpu["p95_ms"], 2), ms(cpu["max_ms"], 2)]])


def sorting(runs: Runs) -> str:
    """``grasp-daemon benchmark --scenario sorting --json``, one column per run."""
    reports = list(runs.values())

    def row(label: str, cell: Callable[[Figures], str], headline: bool = False) -> list[str]:
        return [bold(label) if headline else label, *(bold(cell(r)) if headline and i == 0 else cell(r) for i, r in enumerate(reports))]

    def lifted_by_class(r: Figures) -> str:
        return ", ".join(f"{category.removeprefix('class/')} {percent(rates['lifted_per_object'], 0)}"
                         for category, rates in sorted(r["by_category"].items()))

    first = reports[0]
    return table([f"{first['scenes']} seeded tables of {first['objects_per_scene']} class objects, up to {first['max_attempts']} "
                  "attempts each", *(f"`{name}`" for name in runs)], [
        row("sorted into the right bin / lifted",
            lambda r: f"{percent(r['sorting_accuracy'], 0)} ({r['sorted_right']} of {r['sorted_lifted']}) {interval(r['sorting_ci95'])}",
            headline=True),
        row("lifted per object (any attempt)", lambda r: f"{percent(r['lifted_per_object'])} {interval(r['lifted_per_object_ci95'])}"),
        row("first-attempt success", lambda r: f"{percent(r['first_attempt_success_rate'])} {interval(r['first_attempt_ci95'])}"),
        row("lifted, by class", lifted_by_class),
        row("never proposed for", lambda r: percent(r["abstention_rate"])),
        row(f"tables fully cleared; CPU for {first['scenes']} scenes",
            lambda r: f"{percent(r['clearance_rate'], 0)}; {r['cpu_time_s']:.0f} s"),
    ])


def judge(runs: Runs) -> str:
    """The judge's table: every policy's reports joined under one ceiling per set of scenes."""
    from grasp_daemon.sim.benchmark import BenchmarkReport, comparison_markdown, with_ceiling

    reports = [BenchmarkReport.model_validate(report) for figures in runs.values()
               for report in (figures if isinstance(figures, list) else [figures])]
    return comparison_markdown(with_ceiling(reports)).rstrip()


CELLS = {"ideal": "ideal", "stereo": "stereo sensor",
         "stereo-calibration": "stereo, told 3 mm / 0.5° off, pose_uncertainty to match",
         "calibration3": "told 3 mm / 0.5° off, pose_uncertainty to match",
         "calibration5": "told 5 mm / 1.0° off, pose_uncertainty to match"}


def judge_cells(runs: Runs, resolution: str = "320×240") -> str:
    """The judge across cells: each policy's first attempt per object in each cell (run DETECTOR.CELL),
    scenario by scenario, and what share of its ideal-cell rate each other cell keeps.  ``resolution``:
    the frames' (the report does not record it; the commands under the table do)."""
    from grasp_daemon.sim.benchmark import BenchmarkReport

    reports = {run: [BenchmarkReport.model_validate(r) for r in (figures if isinstance(figures, list) else [figures])]
               for run, figures in runs.items()}
    cells = list(dict.fromkeys(run.split(".", 1)[1] for run in runs))
    detectors = list(dict.fromkeys(run.split(".", 1)[0] for run in runs))
    scenarios = list(dict.fromkeys(r.scenario for rs in reports.values() for r in rs))
    first = next(iter(reports.values()))[0]
    rows = []
    for scenario in scenarios:
        for detector in detectors:
            by_cell = {cell: next((r for r in reports.get(f"{detector}.{cell}", []) if r.scenario == scenario), None)
                       for cell in cells}
            ideal = by_cell.get("ideal")
            row = [scenario, f"`{detector}`"]
            for cell, report in by_cell.items():
                if report is None:
                    row.append("")
                    continue
                text = f"{percent(report.first_attempt_success_rate)} {interval(report.first_attempt_ci95)}"
                if cell != "ideal" and ideal is not None and ideal.first_attempt_success_rate > 0:
                    text += f"; {percent(report.first_attempt_success_rate / ideal.first_attempt_success_rate, 0)} of ideal"
                row.append(text)
            rows.append(row)
    header = [f"scenario ({first.scenes} scenes, seed {first.seed}, {first.objects}, {resolution})", "policy",
              *(f"{CELLS.get(cell, cell)}: first attempt [95 % CI]" for cell in cells)]
    ranking = {cell: [r.latency_ms["ranking"].p50 for run, rs in reports.items() if run.endswith(f".{cell}")
                      for r in rs if "ranking" in r.latency_ms] for cell in cells}
    costs = "; ".join(f"{CELLS.get(cell, cell)} {span(values)}" for cell, values in ranking.items() if values)
    return table(header, rows) + (f"\n\nThe robust ranking's p50 per frame, over policies and scenarios: {costs}." if costs else "")


@dataclass(frozen=True)
class Section:
    render: Callable[[Runs], str]
    runs: tuple[str, ...] = ()  # its JSONs are NAME.RUN.json; none: one NAME.json


SECTIONS: dict[str, Section] = {
    "judge": Section(judge, ("pca_blind", "rectangle", "haf", "agile")),
    "scene-census": Section(single(scene_census)),
    "scene-determinism": Section(scene_determinism, ("standing", "sparse", "clutter")),
    "haf-latency": Section(detector_latency, ("run1", "run2", "run3", "tilted")),
    "haf-training": Section(single(haf_training)),
    "rectangle-latency": Section(detector_latency, ("run1", "run2", "run3", "five")),
    "rectangle-top1": Section(rectangle_top1, ("chosen", "shipped")),
    "rectangle-training": Section(single(rectangle_training)),
    "agile-latency": Section(detector_latency, ("run1", "run2", "run3")),
    "paired-standing": Section(paired, ("haf.seed0", "haf.seed3", "rectangle.seed0", "rectangle.seed3")),
    "agile-training": Section(single(agile_training)),
    "perception-latency": Section(single(perception_latency)),
    "segmentation-eval": Section(segmentation_eval, ("sparse", "clutter")),
    "daemon-latency": Section(single(daemon_latency)),
    "daemon-throughput": Section(single(daemon_throughput)),
    "frame-memory": Section(frame_memory, ("640x480", "1920x1080", "4096x4096")),
    "grasp-cost": Section(single(grasp_cost)),
    "sensor-cost": Section(sensor_cost, ("stereo",)),
    "depth-filter-cost": Section(single(depth_filter_cost)),
    "cells": Section(judge_cells, ("rectangle.ideal", "haf.ideal", "haf.stereo", "haf.stereo-calibration", "agile.ideal",
                                   "agile.stereo", "agile.stereo-calibration")),
    "cells640": Section(lambda runs: judge_cells(runs, "640×480"), ("haf.ideal", "haf.stereo", "agile.ideal", "agile.stereo")),
    "heldout": Section(judge_cells, ("agile.ideal", "agile.calibration3", "agile.calibration5", "agile.stereo")),
    "heldout640": Section(lambda runs: judge_cells(runs, "640×480"), ("agile.ideal", "agile.stereo")),
    "segmentation-held-out": Section(segmentation_eval, ("ideal", "stereo")),
    "dataset-speed": Section(single(dataset_speed)),
    "gate-fuzz": Section(gate_fuzz, ("seed0", "seed1")),
    "soak": Section(soak, ("fuzz-seed0", "fuzz-seed1", "soak", "faults")),
    "mutation": Section(mutation, ("others", "ros2")),
    "foxglove-overhead": Section(single(foxglove_overhead)),
    "ros2-input": Section(single(ros2_input)),
    "classifier-training": Section(classifier_training, ("shipped", "outline", "depth")),
    "classifier-accuracy": Section(classifier_accuracy, ("shipped", "outline", "depth", "held-out")),
    "classifier-latency": Section(single(classifier_latency)),
    "sorting": Section(sorting, ("agile", "pca")),
}


def json_paths(results: Path, name: str) -> dict[str, Path]:
    section = SECTIONS[name]
    if not section.runs:
        return {name: results / f"{name}.json"}
    return {run: results / f"{name}.{run}.json" for run in section.runs}


def load(path: Path) -> dict:
    if not path.exists():
        raise SystemExit(f"{path} is missing: run the command that writes it (the line under its table names it)")
    written = json.loads(path.read_text())
    if not isinstance(written, dict) or not {"command", "commit", "date", "figures"} <= written.keys():
        raise SystemExit(f"{path} holds no {{command, commit, date, figures}}: wrap it with `docs_tables.py record`")
    return written


def provenance(envelopes: list[dict]) -> str:
    """The section's last line: each run's commit, date and command, runs of one commit and date together."""
    parts, previous = [], None
    for written in envelopes:
        key = (written.get("recorded_from_docs", False), written["commit"], written["date"])
        if key != previous:
            verb = "recorded" if key[0] else "measured"
            parts.append(f"{verb} at commit `{written['commit']}` on {written['date']}: `{written['command']}`")
        else:
            parts[-1] += f"; `{written['command']}`"
        previous = key
    line = "; ".join(parts) + "."
    return line[0].upper() + line[1:]


def render(name: str, results: Path) -> str:
    envelopes = {run: load(path) for run, path in json_paths(results, name).items()}
    body = SECTIONS[name].render({run: written["figures"] for run, written in envelopes.items()})
    return f"{body}\n\n{provenance(list(envelopes.values()))}"


def section_pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- generated:{name}:begin -->\n)(.*?)(\n<!-- generated:{name}:end -->)", re.S)


def section_text(text: str, name: str) -> str:
    return section_pattern(name).search(text)[2]


def regenerated(texts: dict[Path, str], results: Path) -> dict[Path, str]:
    """Each docs file's text with its registered sections rendered afresh; a section no file has, one two
    files have, or one the registry lacks is an error."""
    in_docs = {path: re.findall(r"<!-- generated:([\w-]+):begin -->", text) for path, text in texts.items()}
    every = [name for names in in_docs.values() for name in names]
    if unknown := sorted(set(every) - SECTIONS.keys()):
        raise SystemExit(f"no render function for the generated section(s) {', '.join(unknown)}: add them to SECTIONS")
    if absent := sorted(SECTIONS.keys() - set(every)):
        raise SystemExit(f"the docs have no generated section {', '.join(absent)}")
    if twice := sorted({name for name in every if every.count(name) > 1}):
        raise SystemExit(f"the generated section(s) {', '.join(twice)} appear more than once in the docs")
    updated = {}
    for path, text in texts.items():
        for name in in_docs[path]:
            text = section_pattern(name).sub(lambda match: match[1] + render(name, results) + match[3], text)
        updated[path] = text
    return updated


def record(path: Path, command: str, commit: str | None, date: str | None, recorded_from_docs: bool) -> None:
    figures = json.loads(path.read_text())
    if isinstance(figures, dict) and "figures" in figures and "command" in figures:
        raise SystemExit(f"{path} already has its envelope")
    written = envelope(command, figures)
    written["commit"], written["date"] = commit or written["commit"], date or written["date"]
    if recorded_from_docs:
        written["recorded_from_docs"] = True
    path.write_text(json.dumps(written, indent=2) + "\n")


def main() -> int:
    arguments = parser(__doc__, figures=False)
    arguments.add_argument("--docs", type=Path, action="append",
                           help="a docs file (repeatable; default docs/benchmarks.md and docs/real_cell.md)")
    arguments.add_argument("--check", action="store_true", help="change nothing; exit 1 when a table differs from its JSON")
    commands = arguments.add_subparsers(dest="action")
    wrap = commands.add_parser("record", help="wrap a JSON of bare figures in place with its command, commit and date")
    wrap.add_argument("file", type=Path)
    wrap.add_argument("--command", required=True, help="the command that wrote the figures")
    wrap.add_argument("--commit", help="the commit it measured (default: HEAD)")
    wrap.add_argument("--date", help="YYYY-MM-DD it was measured (default: today)")
    wrap.add_argument("--recorded-from-docs", action="store_true", help="the figures were copied from the docs' table")
    args = arguments.parse_args()
    if args.action == "record":
        record(args.file, args.command, args.commit, args.date, args.recorded_from_docs)
        return 0
    paths = args.docs or [REPO / "docs" / "benchmarks.md", REPO / "docs" / "real_cell.md"]
    texts = {path: path.read_text() for path in paths}
    updated = regenerated(texts, paths[0].parent / "results")
    if args.check:
        changed = [f"{path.name}: {name}" for path, text in texts.items()
                   for name in re.findall(r"<!-- generated:([\w-]+):begin -->", text)
                   if section_text(updated[path], name) != section_text(text, name)]
        if changed:
            print(f"these tables differ from their JSON: {', '.join(changed)} (run benchmarks/docs_tables.py)",
                  file=sys.stderr)
            return 1
        return 0
    for path, text in updated.items():
        path.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
