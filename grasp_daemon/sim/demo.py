"""``grasp-daemon demo``: the daemon, the simulated camera and a pose printer, wired over Zenoh.

The daemon runs in this process; the camera runs as a ``grasp-daemon sim-camera``
subprocess (rendering gets the second core); poses are printed by a plain Zenoh
subscriber, exactly what another process on the robot would see.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import click

from grasp_daemon.config import ZenohSettings, load_config, resolve
from grasp_daemon.daemon import Daemon
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.sim.cell_error import CellError
from grasp_daemon.transport import open_session
from grasp_daemon.types import ExecutionResult, GraspMessage

DRAIN_S = 3.0  # wait for the last frame's poses after the camera stops


def free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def format_pose_line(message: GraspMessage) -> list[str]:
    lines = []
    for rank, pose in enumerate(message.poses):
        x, y, z = pose.position
        lines.append(
            f"frame {message.frame_id:>3} #{rank} segment {pose.segment_id:>2}  "
            f"position ({x:+.3f}, {y:+.3f}, {z:+.3f}) m  width {pose.width * 100:4.1f} cm  "
            f"score {pose.score:6.3f}  {pose.detector}"
        )
    if not message.poses:
        lines.append(f"frame {message.frame_id:>3}: no grasp")
    return lines


SORTING_OBJECTS = "class:cup,class:bowl,class:plate,class:bottle,class:box"  # tuning indices 0-39


def sorts_into_bins(config) -> bool:
    """Whether a config's pybullet executor has bins (config/sorting.yaml): the demo then sorts a mixed table."""
    return bool(config.params.get("executor", {}).get("pybullet", {}).get("bins"))


def run_demo(config_path: Path, frames: int, num_objects: int, object_spec: str, seed: int, executor: str,
             scenario: str | None = None, width: int = 320, height: int = 240, cell_error: CellError | None = None,
             sensor: str = "ideal") -> bool:
    """Returns True when frames were processed and poses published.  With an executor that
    moves things (``pybullet``) the camera clears the table: each frame shows the world as the
    last grasp left it (lifted objects gone, pushed or toppled ones where they came to rest).
    ``cell_error``: the camera tells the daemon a calibration this far off (:mod:`grasp_daemon.sim.cell_error`);
    ``sensor``: the camera's depth sensor model (:mod:`grasp_daemon.sim.sensors`)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    config = load_config(config_path)
    config = config.model_copy(update={
        "zenoh": ZenohSettings(mode="peer", listen=[endpoint], multicast_scouting=False),
        "executor": executor,
    })
    clear = executor != "publish"
    manager = make_plugin_manager()
    daemon = Daemon(resolve(config, registered_stages(manager), str(config_path)), config_path, manager)
    daemon_thread = threading.Thread(target=daemon.run, kwargs={"install_signal_handlers": False}, name="daemon")
    daemon_thread.start()
    if not daemon.wait_ready(30):
        daemon.stop()
        raise click.ClickException("daemon did not become ready within 30 s")

    printed = {"messages": 0, "poses": 0, "lifted": 0, "attempts": 0}
    lock = threading.Lock()

    def on_grasps(sample) -> None:
        message = GraspMessage.model_validate_json(sample.payload.to_bytes())
        with lock:
            printed["messages"] += 1
            printed["poses"] += len(message.poses)
            for line in format_pose_line(message):
                click.echo(line)

    def on_execution(sample) -> None:
        result = ExecutionResult.model_validate_json(sample.payload.to_bytes())
        with lock:
            printed["attempts"] += 1
            printed["lifted"] += result.success
            label = f" [{result.pose.object_class} {result.pose.class_probability:.2f}]" if result.pose.object_class else ""
            placed = f", into bin {result.placed_in}" if result.placed_in else ""
            click.echo(
                f"  attempt {printed['attempts']}: frame {result.pose.frame_id} segment {result.pose.segment_id}{label} -> "
                f"{result.object_name or 'nothing'}: {'LIFTED' if result.success else 'failed'} ({result.reason}{placed}, "
                f"{result.wall_time_s * 1000:.0f} ms)"
            )

    session = open_session(ZenohSettings(mode="peer", connect=[endpoint]))
    subscribers = [
        session.declare_subscriber(config.keys.grasps, on_grasps),
        session.declare_subscriber(config.keys.executions, on_execution),
    ]
    camera = [
        sys.executable, "-m", "grasp_daemon.cli", "--log-level", "warning", "sim-camera",
        "--config", str(config_path), "--connect", endpoint, "--frames", str(frames),
        "--objects", object_spec, "--seed", str(seed), "--width", str(width), "--height", str(height), "--rate", "2",
    ]
    camera += ["--num-objects", str(num_objects)] if scenario is None else ["--scenario", scenario]
    camera += cell_error.options() if cell_error is not None else []
    camera += ["--sensor", sensor]
    if clear:
        # A grasp carried to a bin takes several simulated seconds more than a lift.
        camera += ["--clear", "--execution-timeout", "20" if sorts_into_bins(config) else "3"]
    started = time.monotonic()
    try:
        subprocess.run(camera, check=True, timeout=600)
        time.sleep(DRAIN_S)
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()
        session.close()
        daemon.stop()
        daemon_thread.join(timeout=10)
    status = daemon.status()
    total = status.latency.get("total")
    summary = (
        f"demo: {status.frames_received} frames received, {status.frames_processed} processed, "
        f"{status.frames_dropped} dropped, {status.errors} errors; {printed['poses']} poses in "
        f"{printed['messages']} messages from detector {status.detector}"
    )
    if clear:
        summary += f"; {printed['lifted']} lifted in {printed['attempts']} attempts"
        if scenario is None:
            summary += f" ({num_objects} objects on the table)"
    if total:
        summary += f"; pipeline p50 {total.p50_ms:.0f} ms"
    click.echo(summary + f"; {time.monotonic() - started:.1f} s")
    return status.frames_processed > 0 and printed["poses"] > 0
