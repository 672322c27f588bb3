"""CPU time of one frame through a sensor model, split into PyBullet's renders and the model's own work:

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/sensor_cost.py --sensor stereo --width 640 --height 480 --frames 20

Every figure is the median over ``--frames`` frames of one scene (6 ``random:0-399`` objects, the
default camera pose), after one warm-up frame (the dot pattern and the table's views are made once).
OpenCV runs on one thread, so the figures are one core's.  ``--json OUT`` figures:
{"sensor", "width", "height", "frames", "frame_cpu_ms", "render_cpu_ms", "renders", "model_cpu_ms"}:
``render_cpu_ms`` is one ``render_view`` of the sensor's camera, ``model_cpu_ms`` the frame less its renders.
"""

from __future__ import annotations

import statistics
import time

import cv2

from grasp_daemon.sim.scene import SceneSpec, TabletopScene
from grasp_daemon.sim.sensors import Optics, sensor_spec

from _toolkit import parser, write_json

RENDERS = {"ideal": 1, "kinect": 2, "stereo": 2}  # the view, and the right imager or the projector (kinect: 1.4x as wide)


def median_cpu_ms(work, frames: int) -> float:
    times = []
    for _ in range(frames):
        started = time.process_time()
        work()
        times.append(time.process_time() - started)
    return 1000 * statistics.median(times)


def main() -> None:
    arguments = parser(__doc__)
    arguments.add_argument("--sensor", default="stereo", choices=sorted(RENDERS))
    arguments.add_argument("--width", type=int, default=640)
    arguments.add_argument("--height", type=int, default=480)
    arguments.add_argument("--fov", type=float, default=58.0, help="vertical field of view, degrees")
    arguments.add_argument("--frames", type=int, default=20)
    arguments.add_argument("--seed", type=int, default=0)
    args = arguments.parse_args()
    cv2.setNumThreads(1)
    sensor = sensor_spec(args.sensor).model_copy(update={"optics": Optics(width=args.width, height=args.height, fov_deg=args.fov)})
    spec = SceneSpec.from_object_spec("random:0-399", 6, args.seed)
    with TabletopScene(spec) as scene:
        camera = sensor.camera(spec.camera)
        scene.render(sensor)  # warm-up
        frame_ms = median_cpu_ms(lambda: scene.render(sensor), args.frames)
        render_ms = median_cpu_ms(lambda: scene.render_view(camera), args.frames)
    renders = RENDERS[args.sensor]
    model_ms = frame_ms - renders * render_ms
    print(f"{args.sensor} {args.width}x{args.height}: {frame_ms:.0f} ms CPU per frame (median of {args.frames}) = "
          f"{renders} PyBullet renders of {render_ms:.0f} ms + {model_ms:.0f} ms of the model")
    write_json(args.json, {"sensor": args.sensor, "width": args.width, "height": args.height, "frames": args.frames,
                           "frame_cpu_ms": round(frame_ms, 1), "render_cpu_ms": round(render_ms, 1), "renders": renders,
                           "model_cpu_ms": round(model_ms, 1)})


if __name__ == "__main__":
    main()
