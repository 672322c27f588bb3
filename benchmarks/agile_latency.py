"""CPU time of the ``agile`` detector stage per frame, on one core, and where it goes.

Scenes of random_urdfs 000-399 are rendered and segmented first (mog2 + ``--segmenter``,
by default convexity as in config/agile.yaml; not timed); then the detector runs on each frame, timed with ``time.process_time`` (CPU
time: robust to the other jobs of a shared machine).  The process is pinned to one core.

    .venv/bin/python benchmarks/agile_latency.py --scenes 20 --profile

``--config`` takes the detector's parameters from a daemon config (as the judge runs it);
``--compare OTHER`` also times the detector of another config, frame by frame interleaved
with the first on the same inputs, so a loaded machine slows both alike (an A/B).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import time

import numpy as np

from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.camera import frame_payload
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene
from grasp_daemon.types import DetectionInput, GripperLimits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--objects-per-scene", type=int, default=3)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--segmenter", default="convexity", help="segmentation plugin before the detector")
    parser.add_argument("--num-samples", type=int, help="override the detector's num_samples")
    parser.add_argument("--model", default=None,
                        help="grasp classifier as in params, for both configs (none: geometric only); "
                        "by default each config's own, or the shipped one without --config")
    parser.add_argument("--profile", action="store_true", help="print the functions that take the time")
    parser.add_argument("--profile-lines", type=int, default=18, help="lines of the profile printed")
    parser.add_argument("--config", help="take agile's parameters from this daemon config (else the defaults)")
    parser.add_argument("--compare", help="a second config whose agile is timed interleaved with the first")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    stages = registered_stages(make_plugin_manager())
    background_spec = stages[("background", "mog2")].spec
    segmenter_spec = stages[("segmentation", args.segmenter)].spec
    detector_spec = stages[("detector", "agile")].spec
    segmenter = segmenter_spec.factory(segmenter_spec.params())
    def configured(path: str | None):
        overrides = {"model": "default"}
        if path is not None:
            from grasp_daemon.config import load_config

            overrides = {**overrides, **(load_config(path).params.get("detector", {}).get("agile") or {})}
        if args.model is not None:
            overrides["model"] = None if args.model == "none" else args.model
        if args.num_samples is not None:
            overrides["num_samples"] = args.num_samples
        params = detector_spec.params(**overrides)
        return params, detector_spec.factory(params)

    detector_params, detector = configured(args.config)
    other = configured(args.compare)[1] if args.compare else None
    camera = CameraSpec(width=args.width, height=args.height)
    inputs = []
    for seed in range(args.scenes):
        with TabletopScene(SceneSpec.from_object_spec("random:0-399", args.objects_per_scene, seed, camera=camera)) as scene:
            background = decode_frame(frame_payload(scene.render_background(), 0, 0, "16UC1", True, None))
            frame = decode_frame(frame_payload(scene.render(), 1, 0, "16UC1", False, None))
        model = background_spec.factory(background_spec.params())
        model.apply(background)
        foreground = model.apply(frame)
        segmentation = segmenter.segment(frame, foreground)
        inputs.append(DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=GripperLimits()))

    profiler = cProfile.Profile(time.process_time)
    detector_ms, poses, other_ms = [], [], []
    for detection_input in inputs:
        if other is not None:
            started = time.process_time()
            other.detect(detection_input)
            other_ms.append((time.process_time() - started) * 1e3)
        started = time.process_time()
        if args.profile:
            profiler.enable()
        found = detector.detect(detection_input)
        if args.profile:
            profiler.disable()
        detector_ms.append((time.process_time() - started) * 1e3)
        poses.append(len(found))
    print(f"agile (num_samples {detector_params.num_samples}, after {args.segmenter}): {args.scenes} scenes x {args.objects_per_scene} objects, "
          f"{args.width}x{args.height}, one core, detector CPU ms p50 {np.percentile(detector_ms, 50):.1f}, "
          f"p95 {np.percentile(detector_ms, 95):.1f}; {np.mean(poses):.1f} poses per frame"
          + (f" [{args.config}]" if args.config else ""))
    if other is not None:
        print(f"interleaved, {args.compare}: p50 {np.percentile(other_ms, 50):.1f}, p95 {np.percentile(other_ms, 95):.1f}")
    if args.profile:
        report = io.StringIO()
        pstats.Stats(profiler, stream=report).sort_stats("cumulative").print_stats(r"agile|cKDTree|unique", args.profile_lines)
        print(report.getvalue())


if __name__ == "__main__":
    main()
