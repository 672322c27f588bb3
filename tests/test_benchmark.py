"""The benchmark clears real simulated tables with the daemon's pipeline and writes the promised JSON."""

from __future__ import annotations

import json
import subprocess
import sys

from grasp_daemon.benchmark import scene_seeds, wilson_interval

REQUIRED = {
    "detector", "objects", "scenes", "seed", "attempts", "first_attempt_success_rate", "success_rate",
    "success_rate_ci95", "clearance_rate", "attempts_per_object", "latency_ms", "peak_rss_mb", "failures",
}


def run_benchmark(tmp_path, name: str, objects: str) -> dict:
    out = tmp_path / f"{name}.json"
    run = subprocess.run(
        [sys.executable, "-m", "grasp_daemon.cli", "--log-level", "warning", "benchmark", "--detector", "pca",
         "--objects", objects, "--scenes", "2", "--objects-per-scene", "2", "--seed", "3",
         "--max-attempts", "2", "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert "success rate" in run.stdout
    return json.loads(out.read_text())


def test_benchmark_writes_every_field_and_repeats_with_the_same_seed(tmp_path):
    first = run_benchmark(tmp_path, "first", "random:0-399")
    assert REQUIRED <= set(first)
    assert first["detector"] == "pca" and first["scenes"] == 2 and first["seed"] == 3
    assert first["attempts"] >= 1
    assert 0 <= first["success_rate"] <= 1 and 0 <= first["first_attempt_success_rate"] <= 1
    low, high = first["success_rate_ci95"]
    assert low <= first["success_rate"] <= high
    for stage in ("segmentation", "detector", "executor", "total"):
        assert set(first["latency_ms"][stage]) == {"p50", "p95", "max"}
    assert first["peak_rss_mb"] > 0
    attempts_by_reason = sum(first["failures"].values())
    assert attempts_by_reason >= first["attempts"] - first["successes"]
    second = run_benchmark(tmp_path, "second", "random:0-399")
    outcome = ("attempts", "successes", "success_rate", "first_attempt_success_rate", "clearance_rate", "failures")
    assert {k: first[k] for k in outcome} == {k: second[k] for k in outcome}


def test_benchmark_refuses_a_bad_object_spec(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "grasp_daemon.cli", "benchmark", "--detector", "pca", "--objects", "random:12-x"],
        capture_output=True, text=True, timeout=120,
    )
    assert run.returncode != 0 and "random:12-x" in run.stderr


def test_scene_seeds_are_fixed_numbers():
    assert scene_seeds(0, 3) == scene_seeds(0, 3)
    assert len(set(scene_seeds(0, 50))) == 50


def test_wilson_interval_brackets_the_rate():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    low, high = wilson_interval(8, 10)
    assert low < 0.8 < high and high < 1
    assert wilson_interval(10, 10)[1] == 1.0
