"""CPU time of the rectangle detector stage per frame, and where it goes.

Renders seeded tabletops (3 objects of random:0-399 by default, 640×480), runs the
real background and segmentation stages, then times only ``detect`` with
``time.thread_time`` (CPU time of this thread: steady while other jobs share the
cores; the stage is single-threaded numpy/OpenCV, but open3d's FPFH may use more
threads, which thread time does not count, so the wall time is printed too).

    .venv/bin/python benchmarks/rectangle_latency.py --scenes 20 --profile

A speed-only change must leave the poses as they were: ``--dump-poses F`` writes every
frame's poses (JSON), ``--compare-poses F`` says which frames' poses differ from such a
file in any bit; ``--repeat R`` times each frame R times and keeps its fastest (steadier
when comparing two versions of the code than one pass).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import time

import numpy as np

from grasp_daemon.config import load_config, resolve
from grasp_daemon.pipeline import Pipeline
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.protocol import decode_frame
from grasp_daemon.sim.camera import frame_payload
from grasp_daemon.sim.scene import CameraSpec, SceneSpec, TabletopScene
from grasp_daemon.types import DetectionInput


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="config/rectangle.yaml")
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--objects", default="random:0-399")
    parser.add_argument("--objects-per-scene", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0, help="scenes are seeds first-seed, first-seed + 1, ...")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--profile", action="store_true", help="print cProfile's top functions of the detect calls (thread CPU time)")
    parser.add_argument("--repeat", type=int, default=1, help="time each frame this many times, keep the fastest")
    parser.add_argument("--dump-poses", metavar="FILE", help="write every frame's poses here (JSON)")
    parser.add_argument("--compare-poses", metavar="FILE", help="report the frames whose poses differ from this dump")
    args = parser.parse_args()

    config = load_config(args.config)
    resolved = resolve(config, registered_stages(make_plugin_manager()), args.config)
    camera = CameraSpec(width=args.width, height=args.height)
    cpu_ms, wall_ms, segments, poses = [], [], [], []
    # The profile counts this thread's CPU time too, so its shares hold on a loaded machine.
    profile = cProfile.Profile(time.thread_time) if args.profile else None
    for seed in range(args.first_seed, args.first_seed + args.scenes):
        pipeline = Pipeline.build(resolved)
        with TabletopScene(SceneSpec.from_object_spec(args.objects, args.objects_per_scene, seed, camera=camera)) as scene:
            # Fixed stamps: a frame's poses carry its stamp, and dumps of two runs must compare equal.
            background = decode_frame(frame_payload(scene.render_background(), 0, 2 * seed, "16UC1", True, None))
            frame = decode_frame(frame_payload(scene.render(), 1, 2 * seed + 1, "16UC1", False, None))
        pipeline.perceive(background)
        foreground = pipeline.background.apply(frame)
        segmentation = pipeline.segmenter.segment(frame, foreground)
        inputs = DetectionInput(frame=frame, foreground=foreground, segmentation=segmentation, gripper=config.gripper.limits())
        if seed == args.first_seed:
            pipeline.detector.detect(inputs)  # imports and first-call set-up are not a frame's cost
        if profile:
            profile.enable()
        best_cpu = best_wall = float("inf")
        for _ in range(max(1, args.repeat)):
            cpu, wall = time.thread_time(), time.perf_counter()
            found = pipeline.detector.detect(inputs)
            best_cpu = min(best_cpu, (time.thread_time() - cpu) * 1000)
            best_wall = min(best_wall, (time.perf_counter() - wall) * 1000)
        cpu_ms.append(best_cpu)
        wall_ms.append(best_wall)
        poses.append([pose.model_dump(mode="json") for pose in found])
        if profile:
            profile.disable()
        segments.append(len(segmentation.segments))
        pipeline.close()
    cpu, wall = np.array(cpu_ms), np.array(wall_ms)
    print(f"{args.scenes} frames {args.width}x{args.height}, {np.mean(segments):.1f} segments per frame")
    print(f"detector CPU (thread) ms: p50 {np.percentile(cpu, 50):.1f}  p95 {np.percentile(cpu, 95):.1f}  max {cpu.max():.1f}")
    print(f"detector wall ms:         p50 {np.percentile(wall, 50):.1f}  p95 {np.percentile(wall, 95):.1f}")
    if args.dump_poses:
        with open(args.dump_poses, "w") as out:
            json.dump(poses, out)
    if args.compare_poses:
        with open(args.compare_poses) as reference_file:
            reference = json.load(reference_file)
        differ = [i for i, (a, b) in enumerate(zip(reference, poses)) if a != b]
        if len(reference) != len(poses):
            print(f"the dump has {len(reference)} frames, this run {len(poses)}")
        print(f"poses identical in {len(poses) - len(differ)} of {len(poses)} frames"
              + (f"; they differ in frames {differ}" if differ else "")
              + f" ({sum(map(len, poses))} poses here, {sum(map(len, reference))} in the dump)")
    if profile:
        out = io.StringIO()
        stats = pstats.Stats(profile, stream=out)
        stats.sort_stats("tottime").print_stats(15)
        stats.sort_stats("cumulative").print_stats(r"rectangle|geometry|types", 25)
        stats.print_callees("_pose")
        print(out.getvalue())


if __name__ == "__main__":
    main()
