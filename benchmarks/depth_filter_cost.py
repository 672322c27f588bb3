"""Time per frame of the depth filter chain (``depth_filter:`` in the config) on simulated stereo frames:

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/depth_filter_cost.py --frames 60

Renders ``--renders`` frames of a seeded tabletop of 6 ``random:0-399`` objects through the ``stereo``
sensor model at 640x480 (the scene's default camera), then runs the chain with its default settings
(``enabled: true``, everything else as shipped) over ``--frames`` frames, cycling through the
renders with increasing ids and stamps 1/30 s apart, so the temporal filter keeps its history.  One
core (pinned), OpenCV on one thread; the CPU time of each ``DepthFilterChain.apply`` call (median,
p95, max, and the wall time's median), and of each filter alone.  ``--json OUT`` figures: {"width", "height", "frames", "renders",
"invalid_share", "chain_ms": {p50_ms, p95_ms, max_ms, wall_p50_ms}, "spatial_ms", "temporal_ms", "hole_filling_ms",
"spatial_iterations_1_ms", "hole_filling_farthest_ms", "hole_filling_left_ms"}.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from _toolkit import percentiles, pin_to_one_core, parser, write_json


def timed(function, frames) -> dict[str, float]:
    """CPU time of this thread per call (on a shared machine the wall time also counts the other
    processes' turns on the core), and the wall time's median beside it."""
    cpu, wall = [], []
    for frame in frames:
        started, started_wall = time.thread_time(), time.perf_counter()
        function(frame)
        cpu.append((time.thread_time() - started) * 1e3)
        wall.append((time.perf_counter() - started_wall) * 1e3)
    return {**percentiles(cpu), "wall_p50_ms": round(float(np.median(wall)), 3)}


def main() -> None:
    arguments = parser(__doc__)
    arguments.add_argument("--frames", type=int, default=60, help="frames timed (at least 50 for the docs figure)")
    arguments.add_argument("--renders", type=int, default=6, help="distinct stereo frames rendered (cycled)")
    arguments.add_argument("--seed", type=int, default=0)
    args = arguments.parse_args()
    pin_to_one_core()
    cv2.setNumThreads(1)

    from grasp_daemon.perception.depth_filter import (
        DepthFilterChain, DepthFilterSettings, HoleFillingSettings, SpatialFilter, SpatialFilterSettings,
        TemporalFilter, TemporalFilterSettings, fill_holes,
    )
    from grasp_daemon.protocol import decode_frame
    from grasp_daemon.sim.camera import frame_payload
    from grasp_daemon.sim.scene import SceneSpec, TabletopScene
    from grasp_daemon.sim.sensors import Optics, sensor_spec

    spec = SceneSpec.from_object_spec("random:0-399", 6, args.seed)
    camera = spec.camera
    sensor = sensor_spec("stereo").model_copy(update={"optics": Optics(width=camera.width, height=camera.height,
                                                                       fov_deg=camera.fov_deg)})
    with TabletopScene(spec) as scene:
        renders = [scene.render(sensor, np.random.default_rng(index)) for index in range(args.renders)]
    frames = [decode_frame(frame_payload(renders[index % len(renders)], index, index * 33_333_333, "16UC1", False, None))
              for index in range(args.frames)]
    height, width = frames[0].depth.shape

    chain = DepthFilterChain(DepthFilterSettings(enabled=True))
    chain.apply(frames[0])  # warm-up: buffers
    chain = DepthFilterChain(DepthFilterSettings(enabled=True))
    figures = {
        "width": width, "height": height, "frames": len(frames), "renders": len(renders),
        "invalid_share": round(float(np.mean([np.mean(f.depth <= 0) for f in frames])), 4),
        "chain_ms": timed(chain.apply, frames),
    }
    spatial = SpatialFilter(SpatialFilterSettings())
    figures["spatial_ms"] = timed(lambda f: spatial.apply(f.depth), frames)
    once = SpatialFilter(SpatialFilterSettings(iterations=1))
    figures["spatial_iterations_1_ms"] = timed(lambda f: once.apply(f.depth), frames)
    temporal = TemporalFilter(TemporalFilterSettings())
    figures["temporal_ms"] = timed(lambda f: temporal.apply(f, f.depth), frames)
    for mode, key in (("nearest", "hole_filling_ms"), ("farthest", "hole_filling_farthest_ms"), ("left", "hole_filling_left_ms")):
        settings = HoleFillingSettings(mode=mode)
        figures[key] = timed(lambda f: fill_holes(f.depth, settings), frames)
    for name, value in figures.items():
        print(f"{name}: {value}")
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
