"""The ``grasp-daemon`` command line."""

from __future__ import annotations

import functools
import json
import logging
import os
import sys
from pathlib import Path

import click

from grasp_daemon.config import ConfigError, DaemonConfig, ZenohSettings, load_and_resolve, load_config
from grasp_daemon.hookspecs import ObserverStartError
from grasp_daemon.install.extras import MissingExtra, missing_extra_message, missing_optional_module, require_simulator
from grasp_daemon.install.resources import default_config_path
from grasp_daemon.training_cli import allow_held_out_option, refuse_held_out
from grasp_daemon.transport import TransportError

DEFAULT_CONFIG = str(default_config_path())


def _setup_logging(level: str) -> None:
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def client_settings(config: DaemonConfig, connect: tuple[str, ...], listen: tuple[str, ...]) -> ZenohSettings:
    """Zenoh settings for a tool that talks to the daemon: connect where the daemon listens
    (or to the router it connects to), unless endpoints are given; with the config's TLS and
    user/password settings.

    A tool that only connects is a Zenoh *client*: the peer or router it connects to routes
    for it, so a camera and a recorder both connected to the daemon hear each other.  Two
    *peers* that do not listen never do (peers route only their own traffic)."""
    daemon = config.zenoh
    security = {"tls": daemon.tls, "auth": daemon.auth, "multicast_scouting": False}
    if listen:
        return ZenohSettings(mode="peer", connect=list(connect), listen=list(listen), **security)
    if connect:
        return ZenohSettings(mode="client", connect=list(connect), **security)
    targets = [endpoint.replace("0.0.0.0", "127.0.0.1") for endpoint in daemon.listen] or daemon.connect
    return ZenohSettings(mode="client", connect=targets, **security)


def _config_or_defaults(path: str | None) -> DaemonConfig:
    return DaemonConfig() if path is None else load_config(path)


config_option = click.option(
    "--config", "config_path", type=click.Path(dir_okay=False), default=None,
    help="daemon config whose zenoh settings and keys to use",
)
connect_option = click.option("--connect", multiple=True, help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
listen_option = click.option("--listen", multiple=True, help="Zenoh endpoint to listen on")


def cell_error_options(command):
    """``--calibration-error`` and ``--intrinsics-error``: frames tell the daemon a camera calibration off the truth."""
    command = click.option(
        "--intrinsics-error", "intrinsics_error", default=None, type=float, metavar="PERCENT",
        help="tell the daemon fx, fy scaled by 1 ± PERCENT/100 (sign drawn per scene)")(command)
    return click.option(
        "--calibration-error", "calibration_error", default=None, metavar="T_MM,R_DEG",
        help="tell the daemon a camera_to_base T mm and R degrees off the true one (direction drawn per scene, "
             "camera-side: told = true @ error)")(command)


def cell_error_from(calibration_error: str | None, intrinsics_error: float | None):
    """The CellError the options ask for (None: tell the truth); a bad value ends with a message naming its option."""
    from grasp_daemon.sim.cell_error import CellError  # the simulator package: only once needs_simulator passed

    try:
        return CellError.from_options(calibration_error, intrinsics_error)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None


def with_pose_uncertainty(config, text: str):
    """``config`` with ``gripper.pose_uncertainty`` from ``--pose-uncertainty T_MM,R_DEG`` (a bad value names the option)."""
    from grasp_daemon.config import PoseUncertaintySettings
    from grasp_daemon.sim.cell_error import parse_calibration_error

    try:
        translation_mm, rotation_deg = parse_calibration_error(text)
    except ValueError as exc:
        raise click.UsageError(str(exc).replace("--calibration-error", "--pose-uncertainty")) from None
    try:
        uncertainty = PoseUncertaintySettings(translation_m=translation_mm / 1000.0, rotation_deg=rotation_deg)
    except ValueError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise click.UsageError(f"--pose-uncertainty {text!r}: gripper.pose_uncertainty {problems}") from None
    gripper = config.gripper.model_copy(update={"pose_uncertainty": uncertainty})
    return config.model_copy(update={"gripper": gripper})


# The names of grasp_daemon.sim.sensors.SENSORS (that package needs pybullet; the CLI loads without it).
SENSOR_NAMES = ("ideal", "kinect", "stereo")


def sensor_option(command):
    """``--sensor NAME``: every frame the command renders goes through that depth sensor model."""
    return click.option(
        "--sensor", "sensor_name", default="ideal", show_default=True, type=click.Choice(SENSOR_NAMES),
        help="depth sensor model of the simulated camera (docs/sensors.md): ideal is PyBullet's exact depth; "
             "kinect and stereo are noisy with invalid pixels, their noise seeded per scene and frame")(command)


class _Group(click.Group):
    """Turns the errors a user can act on into one-line messages instead of tracebacks."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except (ConfigError, TransportError, MissingExtra, ObserverStartError) as exc:
            raise click.ClickException(str(exc)) from None
        except ModuleNotFoundError as exc:  # e.g. a plugin's train command that needs the simulator
            if (module := missing_optional_module(exc)) is None:
                raise
            what = " ".join(filter(None, (ctx.command_path, ctx.invoked_subcommand)))
            raise click.ClickException(missing_extra_message(what, module)) from None


def needs_simulator(command):
    """A command that needs pybullet ends at once with one line naming grasp-daemon[sim] when it
    is missing, before it opens sessions or writes files."""

    @functools.wraps(command)
    def guarded(*args, **kwargs):
        require_simulator(click.get_current_context().command_path)
        return command(*args, **kwargs)

    return guarded


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--log-level", default="info", type=click.Choice(["debug", "info", "warning", "error"]), show_default=True)
@click.version_option(package_name="grasp-daemon")
def main(log_level: str) -> None:
    """Grasp poses for unseen objects from RGB-D frames over Zenoh."""
    _setup_logging(log_level)


@main.command()
@click.option("--config", "config_path", required=True, type=click.Path(dir_okay=False))
def run(config_path: str) -> None:
    """Run the daemon until SIGTERM; SIGHUP reloads the config."""
    from grasp_daemon.daemon import Daemon

    daemon = Daemon.from_config_file(config_path)
    daemon.run()
    if daemon.stage_abandoned:
        # The session is closed; interpreter teardown with a thread still inside a plugin can
        # take seconds or hang, and SIGTERM must end the process within 2 s.
        logging.shutdown()
        os._exit(0)


@main.command("check-config")
@click.argument("path", type=click.Path(dir_okay=False))
def check_config(path: str) -> None:
    """Check a config: every problem names the file, the field and what is wrong."""
    from grasp_daemon.plugins import make_plugin_manager, registered_stages

    try:
        resolved = load_and_resolve(path, registered_stages(make_plugin_manager()))
    except ConfigError as exc:
        click.echo(str(exc), err=True)
        sys.exit(1)
    stages = ", ".join(f"{kind} {resolved.stages[kind].spec.name}" for kind in resolved.stages)
    click.echo(f"{path}: ok ({stages})")


@main.command()
def plugins() -> None:
    """List every stage plugin installed, built-in or from the grasp_daemon entry-point group."""
    from grasp_daemon.plugins import make_plugin_manager, registered_stages, unavailable_plugins

    stages = registered_stages(make_plugin_manager())
    for (kind, name), registered in sorted(stages.items()):
        click.echo(f"{kind:<13} {name:<12} {registered.plugin:<45} {registered.spec.summary}")
    for plugin in unavailable_plugins():
        click.echo(f"{'unavailable':<26} {plugin.reason}")


@main.command("sim-camera")
@config_option
@connect_option
@listen_option
@click.option("--key", default=None, help="frames key (default: the config's keys.frames)")
@click.option("--objects", "object_spec", default="random:0-399", show_default=True, help="object SPEC, e.g. random:0-399 or duck_vhacd.urdf")
@click.option("--num-objects", default=None, type=click.IntRange(0, 20), help="[default: 3, or the scenario's]")
@click.option("--scenario", default=None, help="a benchmark scenario preset (sparse, clutter, standing, isolated) instead of "
              "3 upright objects at scale 0.7")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--width", default=640, show_default=True, type=click.IntRange(16, 4096))
@click.option("--height", default=480, show_default=True, type=click.IntRange(16, 4096))
@click.option("--rate", "rate_hz", default=2.0, show_default=True, type=click.FloatRange(0.01, 100))
@click.option("--frames", default=None, type=click.IntRange(1), help="stop after this many frames (default: run until Ctrl-C)")
@click.option("--background-frames", default=2, show_default=True, type=click.IntRange(0), help="empty-table frames sent first")
@click.option("--depth-encoding", default="16UC1", show_default=True, type=click.Choice(["16UC1", "32FC1"]))
@click.option("--clear/--no-clear", default=False, show_default=True, help="remove objects the executor lifted")
@click.option("--execution-timeout", "execution_timeout_s", default=3.0, show_default=True, type=click.FloatRange(0.1, 600),
              help="with --clear: seconds to wait for a frame's execution before deciding the executor has nothing left "
              "to try (carrying to a bin takes longer than a lift)")
@cell_error_options
@sensor_option
@needs_simulator
def sim_camera(config_path, connect, listen, key, object_spec, num_objects, scenario, seed, width, height, rate_hz, frames,
               background_frames, depth_encoding, clear, execution_timeout_s, calibration_error, intrinsics_error,
               sensor_name) -> None:
    """Publish RGB-D frames of a simulated tabletop (PyBullet TinyRenderer)."""
    from grasp_daemon.sim.camera import run_sim_camera
    from grasp_daemon.sim.scenarios import scenario_scene_spec
    from grasp_daemon.sim.scene import CameraSpec, SceneSpec

    config = _config_or_defaults(config_path)
    cell_error = cell_error_from(calibration_error, intrinsics_error)
    camera = CameraSpec(width=width, height=height)
    try:
        if scenario is not None:
            spec = scenario_scene_spec(scenario, object_spec, seed, camera, count=num_objects)
        else:
            spec = SceneSpec.from_object_spec(object_spec, 3 if num_objects is None else num_objects, seed, camera=camera)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    summary = run_sim_camera(
        client_settings(config, connect, listen),
        key=key or config.keys.frames,
        spec=spec,
        frames=frames,
        rate_hz=rate_hz,
        background_frames=background_frames,
        depth_encoding=depth_encoding,
        clear_key=config.keys.executions if clear else None,
        grasps_key=config.keys.grasps,
        execution_timeout_s=execution_timeout_s,
        progress=sys.stderr.isatty(),
        cell_error=cell_error,
        sensor=sensor_name,
    )
    click.echo(summary, err=True)


@main.command()
@config_option
@connect_option
@listen_option
@click.option("--wait", default=2.5, show_default=True, type=click.FloatRange(0.1, 60),
              help="seconds to wait for each daemon's status message")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object per daemon instead of a table")
def status(config_path, connect, listen, wait, as_json) -> None:
    """List every running daemon reachable from here (their liveliness tokens) with its last status."""
    from grasp_daemon.service.registry import list_daemons
    from grasp_daemon.transport import open_session

    session = open_session(client_settings(_config_or_defaults(config_path), connect, listen))
    try:
        daemons = list_daemons(session, wait)
    finally:
        session.close()
    if as_json:
        for daemon in daemons:
            click.echo(json.dumps({"name": daemon.name, "status_key": daemon.status_key, "status": daemon.status}))
        return
    if not daemons:
        click.echo("no daemon found")
        return
    click.echo(f"{'name':<20} {'state':<8} {'detector':<10} {'processed':>9} {'errors':>6} {'last frame':>10}  status key")
    for daemon in daemons:
        last = daemon.status or {}
        age = last.get("last_frame_age_s")
        click.echo(f"{daemon.name:<20} {last.get('state', '(none)'):<8} {last.get('detector', '-'):<10} "
                   f"{last.get('frames_processed', '-'):>9} {last.get('errors', '-'):>6} "
                   f"{'-' if age is None else f'{age:.1f} s':>10}  {daemon.status_key}")


@main.command()
@config_option
@connect_option
@listen_option
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="MCAP file to write")
@click.option("--frames", default=None, type=click.IntRange(1), help="stop after this many frames")
@click.option("--duration", default=None, type=click.FloatRange(0), help="stop after this many seconds")
def record(config_path, connect, listen, out, frames, duration) -> None:
    """Record frames from the frames key into an MCAP file (Ctrl-C ends it)."""
    from grasp_daemon.watch.recording import record as record_frames

    config = _config_or_defaults(config_path)
    try:
        count = record_frames(client_settings(config, connect, listen), config.keys.frames, out, frames, duration,
                              progress=True)
    except KeyboardInterrupt:
        count = None
    click.echo(f"recorded {count if count is not None else 'some'} frames to {out}", err=True)


@main.command()
@config_option
@connect_option
@listen_option
@click.argument("path", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--rate", default=1.0, show_default=True, type=click.FloatRange(0), help="speed factor, 0 = as fast as possible")
@click.option("--loops", default=1, show_default=True, type=click.IntRange(1))
@click.option("--overlay", "overlay_dir", default=None, type=click.Path(file_okay=False, path_type=Path),
              help="write DIR/<index>.png for each replayed frame with the daemon's poses drawn on it")
@click.option("--answer-timeout", default=10.0, show_default=True, type=click.FloatRange(0),
              help="with --overlay: seconds to wait after the last frame for the daemon's answers")
def replay(config_path, connect, listen, path, rate, loops, overlay_dir, answer_timeout) -> None:
    """Publish a recording's frames on the frames key, with their recorded timing."""
    from grasp_daemon.watch.recording import replay as replay_frames

    config = _config_or_defaults(config_path)
    settings = client_settings(config, connect, listen)
    overlay = None
    if overlay_dir is not None:
        from grasp_daemon.watch.snapshot import OverlayWriter

        overlay = OverlayWriter(settings, config.keys.grasps, overlay_dir)
    try:
        count = replay_frames(settings, config.keys.frames, path, rate, loops, progress=True,
                              on_publish=None if overlay is None else overlay.published)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    finally:
        if overlay is not None:
            written, answered = overlay.finish(answer_timeout)
    click.echo(f"replayed {count} frames from {path}", err=True)
    if overlay is not None:
        click.echo(f"wrote {written} pictures to {overlay_dir} ({answered} frames answered by the daemon)", err=True)


@main.command()
@config_option
@connect_option
@listen_option
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="PNG file to write")
@click.option("--timeout", default=10.0, show_default=True, type=click.FloatRange(0),
              help="seconds to wait for a frame and the daemon's answer")
@click.option("--background", "include_background", is_flag=True, help="accept an empty-table (background) frame too")
def snapshot(config_path, connect, listen, out, timeout, include_background) -> None:
    """Take the next frame and the daemon's poses for it; write them drawn on the image as a PNG."""
    from grasp_daemon.watch.drawing import write_png
    from grasp_daemon.watch.snapshot import SnapshotTimeout, picture, take_snapshot

    config = _config_or_defaults(config_path)
    try:
        shot = take_snapshot(client_settings(config, connect, listen), config.keys, timeout, include_background)
        write_png(out, picture(shot.frame, shot.message))
    except (SnapshotTimeout, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    poses = shot.message.poses
    best = f"; best score {poses[0].score:.3f}, width {poses[0].width * 100:.1f} cm" if poses else ""
    click.echo(f"wrote {out}: frame {shot.frame.frame_id}, {len(poses)} poses{best}", err=True)


@main.command()
@click.option("--config", "config_path", default=DEFAULT_CONFIG, show_default=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--frames", default=20, show_default=True, type=click.IntRange(1), help="most object frames to publish")
@click.option("--num-objects", default=5, show_default=True, type=click.IntRange(1, 10))
@click.option("--objects", "object_spec", default=None,
              help="object SPEC [default: random:0-399; with a sorting config (executor bins): the class objects]")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--executor", default="pybullet", show_default=True, help="executor plugin (publish: only print poses)")
@click.option("--scenario", default=None,
              help="a benchmark scenario preset for the table (instead of --num-objects) [sorting config: sorting]")
@cell_error_options
@sensor_option
@needs_simulator
def demo(config_path, frames, num_objects, object_spec, seed, executor, scenario, calibration_error, intrinsics_error,
         sensor_name) -> None:
    """Clear a simulated table: daemon, simulated camera and gripper, printing every pose and attempt.

    With a config whose pybullet executor has bins (config/sorting.yaml) it sorts a mixed table of
    class objects into the bins, at 640 x 480 (the classifier's training views)."""
    from grasp_daemon.config import load_config
    from grasp_daemon.sim.demo import SORTING_OBJECTS, run_demo, sorts_into_bins

    cell_error = cell_error_from(calibration_error, intrinsics_error)
    sorting = sorts_into_bins(load_config(config_path))
    size = {"width": 640, "height": 480} if sorting else {}
    ok = run_demo(Path(config_path), frames=frames, num_objects=num_objects,
                  object_spec=object_spec or (SORTING_OBJECTS if sorting else "random:0-399"),
                  seed=seed, executor=executor, scenario=scenario or ("sorting" if sorting else None),
                  cell_error=cell_error, sensor=sensor_name, **size)
    sys.exit(0 if ok else 1)


@main.command()
@click.option("--detector", default=None, help="detector plugin to benchmark")
@click.option("--detectors", default=None, help="several, comma-separated (same scenes and seeds for each), e.g. pca,blind")
@click.option("--scenario", "scenarios", default="sparse", show_default=True,
              help="scenario preset(s), comma-separated: sparse, clutter, standing, isolated, sorting")
@click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False),
              help=f"daemon config for the other stages and params (default: {DEFAULT_CONFIG} if present)")
@click.option("--objects", "object_spec", default="random:0-399", show_default=True,
              help="object SPEC: random:0-399, standing:0-39, class:cup (class:NAME[:N-M]), or URDF names (tune only on random:0-399, standing:0-39 and class:NAME:0-39)")
@click.option("--scenes", default=100, show_default=True, type=click.IntRange(1))
@click.option("--objects-per-scene", default=None, type=click.IntRange(1, 20), help="override the scenario's count")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--max-attempts", default=3, show_default=True, type=click.IntRange(1),
              help="a scene's attempts: this many per object placed (the executor chooses what to try)")
@click.option("--width", default=320, show_default=True, type=click.IntRange(16, 4096))
@click.option("--height", default=240, show_default=True, type=click.IntRange(16, 4096))
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1), help="worker processes, whole scenes each")
@click.option("--graspable", "fill_graspable", is_flag=True,
              help="run the graspable search for these scenes (cached on disk) and report the ceiling")
@click.option("--cache", "cache_dir", default=None, type=click.Path(file_okay=False, path_type=Path),
              help="graspable cache directory (default: ~/.cache/grasp-daemon/graspable)")
@click.option("--json", "json_out", default=None, type=click.Path(dir_okay=False, path_type=Path), help="write the report(s) here")
@click.option("--markdown", "markdown_out", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="write the comparison table here")
@click.option("--docs", "docs_out", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="replace the judge section of this Markdown file (docs/benchmarks.md) with the comparison")
@click.option("--plugin", "plugin_modules", multiple=True,
              help="import this module as a stage plugin too (a detector of your own; repeatable, workers import it by name)")
@cell_error_options
@sensor_option
@click.option("--pose-uncertainty", "pose_uncertainty", default=None, metavar="T_MM,R_DEG",
              help="configure the daemon for this calibration accuracy (gripper.pose_uncertainty), e.g. the "
                   "--calibration-error it is told through")
@needs_simulator
def benchmark(detector, detectors, scenarios, config_path, object_spec, scenes, objects_per_scene, seed, max_attempts,
              width, height, workers, fill_graspable, cache_dir, json_out, markdown_out, docs_out, plugin_modules,
              calibration_error, intrinsics_error, sensor_name, pose_uncertainty) -> None:
    """Clear simulated tables with the real pipeline and the PyBullet gripper; report per-object rates and latency."""
    from grasp_daemon.sim.benchmark import (
        Benchmark, comparison_markdown, format_table, graspable_ceiling, replace_docs_section, with_ceiling, write_reports,
    )
    from grasp_daemon.sim.graspable import default_cache_dir

    names = [name.strip() for name in ",".join(filter(None, [detector, detectors])).split(",") if name.strip()]
    scenario_names = [name.strip() for name in scenarios.split(",") if name.strip()]
    if not names and not fill_graspable:
        raise click.UsageError("name a detector (--detector NAME or --detectors a,b) or ask for --graspable")
    cell_error = cell_error_from(calibration_error, intrinsics_error)
    if config_path is None and Path(DEFAULT_CONFIG).exists():
        config_path = DEFAULT_CONFIG
    base = _config_or_defaults(config_path).model_copy(update={"executor": "pybullet"})
    if pose_uncertainty is not None:
        base = with_pose_uncertainty(base, pose_uncertainty)
    try:
        runners = {
            (scenario, name): Benchmark(base.model_copy(update={"detector": name}), object_spec, scenes, objects_per_scene, seed,
                                        max_attempts, width, height, source=config_path or "<defaults>",
                                        scenario=scenario, workers=workers, plugins=plugin_modules, cell_error=cell_error,
                                        sensor=sensor_name)
            for scenario in scenario_names for name in names
        }
        ceilings = {
            scenario: graspable_ceiling(base, scenario, object_spec, scenes, seed, objects_per_scene, cache_dir or default_cache_dir(),
                                        compute=fill_graspable, workers=workers, progress=True, source=config_path or "<defaults>")
            for scenario in scenario_names
        }
    except (ValueError, ImportError) as exc:  # a bad object SPEC, scenario, config or plugin module
        raise click.ClickException(str(exc)) from None
    reports = []
    for (scenario, name), runner in runners.items():
        ceiling = ceilings[scenario]
        reports.append(runner.run(progress=True, graspable=None if ceiling is None else ceiling.verdicts))
    reports = with_ceiling(reports)  # one ceiling per scenario: the search or any detector's first-attempt lift
    for report in reports:
        click.echo(format_table(report) + "\n")
    table = comparison_markdown(reports, {s: c.rates for s, c in ceilings.items() if c is not None}, scenario_names)
    click.echo(table)
    if json_out is not None:
        write_reports(reports, json_out)
        click.echo(f"wrote {json_out}", err=True)
    if markdown_out is not None:
        markdown_out.write_text(table)
        click.echo(f"wrote {markdown_out}", err=True)
    if docs_out is not None:
        command = " ".join(["grasp-daemon", *sys.argv[1:]]) if sys.argv else "grasp-daemon benchmark"
        section = f"Generated by `{command}`.\n\n{table}"
        docs_out.write_text(replace_docs_section(docs_out.read_text() if docs_out.exists() else "", section))
        click.echo(f"wrote the judge section of {docs_out}", err=True)


@main.group()
def dataset() -> None:
    """Labelled grasp data from simulated tabletops (docs/dataset.md)."""


@dataset.command("generate")
@click.option("--objects", "object_spec", required=True,
              help="object SPEC of tuning objects: random:0-399, standing:0-39, class:NAME:0-39, or URDFs of your own")
@click.option("--scenes", required=True, type=click.IntRange(1, 10000), help="scenes = images, numbered 0..N-1")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="dataset directory")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(1), help="worker processes, whole scenes each")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0))
@click.option("--objects-per-scene", default=1, show_default=True, type=click.IntRange(1, 20))
@click.option("--grasps-per-object", default=100, show_default=True, type=click.IntRange(1, 100000))
@click.option("--width", default=640, show_default=True, type=click.IntRange(16, 4096))
@click.option("--height", default=480, show_default=True, type=click.IntRange(16, 4096))
@click.option("--overwrite", is_flag=True, help="replace a dataset previously generated in OUT")
@click.option("--top-down-share", default=None, type=click.FloatRange(0, 1),
              help="share of grasps approaching straight down [default: the sampling's, 0.5]; 1 for rectangle "
                   "training data (only near-vertical grasps get a rectangle)")
@cell_error_options
@sensor_option
@allow_held_out_option
@needs_simulator
def dataset_generate(object_spec, scenes, out, workers, seed, objects_per_scene, grasps_per_object, width, height,
                     overwrite, top_down_share, allow_held_out, calibration_error, intrinsics_error, sensor_name) -> None:
    """Sample grasps on simulated scenes, execute each in PyBullet, write Cornell-format and 6-DoF labels."""
    from pydantic import ValidationError

    from grasp_daemon.sim.dataset import DatasetSpec, SamplingParams, generate

    refuse_held_out(object_spec, allow_held_out)
    cell_error = cell_error_from(calibration_error, intrinsics_error)
    try:
        sampling = SamplingParams() if top_down_share is None else SamplingParams(top_down_share=top_down_share)
        spec = DatasetSpec(objects=object_spec, scenes=scenes, seed=seed, objects_per_scene=objects_per_scene,
                           grasps_per_object=grasps_per_object, width=width, height=height, sampling=sampling,
                           cell_error=cell_error, sensor=sensor_name)
        report = generate(spec, out, workers=workers, progress=True, overwrite=overwrite)
    except ValidationError as exc:
        raise click.ClickException("; ".join(error["msg"] for error in exc.errors())) from None
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(report.format())


@main.group()
def train() -> None:
    """Train a learned stage from labelled data: ``grasp-daemon train NAME --help``."""


@main.group()
def evaluate() -> None:
    """Evaluate a stage offline: ``grasp-daemon evaluate NAME --help``."""


@evaluate.command("segmentation")
@click.option("--segmenter", "segmenters", multiple=True, default=("tabletop",), show_default=True,
              help="segmentation plugin to judge (repeat for several; all see the same frames)")
@click.option("--scenario", default="sparse", show_default=True, type=click.Choice(["sparse", "clutter", "standing", "isolated"]),
              help="the benchmark's scenario preset (grasp_daemon/sim/scenarios.py)")
@click.option("--objects", "object_spec", default="random:0-399", show_default=True, help="object SPEC (tuning objects only)")
@click.option("--scenes", default=100, show_default=True, type=click.IntRange(1))
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--width", default=640, show_default=True, type=click.IntRange(16, 4096))
@click.option("--height", default=480, show_default=True, type=click.IntRange(16, 4096))
@click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False),
              help="take the background and segmenter params from this daemon config (default: each plugin's defaults)")
@click.option("--json", "json_out", default=None, type=click.Path(dir_okay=False, path_type=Path), help="write the report here")
@allow_held_out_option
@sensor_option
@needs_simulator
def evaluate_segmentation(segmenters, scenario, object_spec, scenes, seed, width, height, config_path, json_out,
                          allow_held_out, sensor_name) -> None:
    """Judge segmenters against the simulator's true object masks: recall, over/under-segmentation, CPU time."""
    from grasp_daemon.sim.segmentation_judge import format_report, judge, make_stages

    refuse_held_out(object_spec, allow_held_out)
    try:
        stages, make_background = make_stages(list(segmenters), _config_or_defaults(config_path))
        report = judge(stages, make_background, scenario, object_spec, scenes, seed, width, height, progress=True,
                       sensor=sensor_name)
    except ValueError as exc:  # an unknown segmenter, a bad object SPEC or bad params
        raise click.ClickException(str(exc)) from None
    click.echo(format_report(report))
    if json_out is not None:
        json_out.write_text(report.model_dump_json(indent=2) + "\n")
        click.echo(f"wrote {json_out}", err=True)


def _distances(_ctx, _param, value: str) -> tuple[float, ...]:
    try:
        distances = tuple(float(part) for part in value.split(","))
    except ValueError:
        raise click.BadParameter(f"expected metres separated by commas, got {value!r}") from None
    if not all(0.1 < distance < 2.0 for distance in distances):
        raise click.BadParameter("distances must lie between the cameras' near (0.1 m) and far (2.0 m) planes")
    return distances


@evaluate.command("sensor")
@click.option("--sensor", "sensor_name", default="stereo", show_default=True, help="sensor model (grasp_daemon/sim/sensors)")
@click.option("--distances", default="0.4,0.5,0.6,0.7,0.8,0.9,1.0", show_default=True, callback=_distances,
              help="camera heights above the bare table, m")
@click.option("--scenes", default=3, show_default=True, type=click.IntRange(1), help="scenes of objects for the invalid shares")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--objects", "object_spec", default="random:0-399", show_default=True, help="object SPEC (tuning objects only)")
@click.option("--json", "json_out", default=None, type=click.Path(dir_okay=False, path_type=Path), help="write the report here")
@allow_held_out_option
@needs_simulator
def evaluate_sensor(sensor_name, distances, scenes, seed, object_spec, json_out, allow_held_out) -> None:
    """A sensor model's depth: RMS on a bare table against the truth and the model's formula, invalid shares, CPU time."""
    from grasp_daemon.sim.sensors.evaluate import evaluate_sensor as evaluate_sensor_model

    refuse_held_out(object_spec, allow_held_out)
    try:
        report = evaluate_sensor_model(sensor_name, distances, scenes, seed, object_spec, progress=True)
    except ValueError as exc:  # an unknown sensor or a bad object SPEC
        raise click.ClickException(str(exc)) from None
    click.echo(report.format())
    if json_out is not None:
        json_out.write_text(report.model_dump_json(indent=2) + "\n")
        click.echo(f"wrote {json_out}", err=True)


@main.command()
@click.option("--mount", required=True, type=click.Choice(["to-hand", "in-hand"]),
              help="to-hand: the camera is fixed in the cell, the gripper holds the board; "
                   "in-hand: the camera is on the wrist, the board is fixed in the cell")
@click.option("--robot-poses", "robot_poses", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="JSON/YAML list of base_T_gripper 4x4 (metres), one per image in name order, or of "
                   "{image: NAME, base_T_gripper: 4x4}")
@click.option("--images", "images_dir", default=None, type=click.Path(file_okay=False, path_type=Path),
              help="directory of colour images, one per robot pose")
@click.option("--intrinsics", "intrinsics_path", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="the colour camera's intrinsics: JSON/YAML with fx, fy, cx, cy (and dist), a frame header, or K")
@click.option("--board", "board_text", default="7x5,0.04,0.03,DICT_5X5_100", show_default=True,
              help="ChArUco board: SQUARES_XxSQUARES_Y,SQUARE_M,MARKER_M[,DICTIONARY]")
@click.option("--method", default="best", show_default=True,
              type=click.Choice(["best", "tsai", "park", "horaud", "andreff", "daniilidis"]),
              help="OpenCV hand-eye method (best: the one the views agree with most), then refined")
@click.option("--skip-missing", is_flag=True, help="leave out images in which the board is not found (default: stop)")
@click.option("--write-config", "write_config", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="set ros2_input.camera_to_base in this config (to-hand), keeping the rest of the file")
@click.option("--json", "json_out", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="write the solution and residuals here")
@click.option("--sim", is_flag=True, help="check the calibration in the simulator: a rendered board, the true camera known")
@click.option("--views", default=12, show_default=True, type=click.IntRange(3, 200), help="--sim: robot poses")
@click.option("--seed", default=0, show_default=True, type=int, help="--sim: the poses' seed")
@click.option("--width", default=1280, show_default=True, type=click.IntRange(64, 4096), help="--sim: image width")
@click.option("--height", default=720, show_default=True, type=click.IntRange(64, 4096), help="--sim: image height")
def calibrate(mount, robot_poses, images_dir, intrinsics_path, board_text, method, skip_missing, write_config,
              json_out, sim, views, seed, width, height) -> None:
    """Hand-eye calibration from a ChArUco board: the camera's transform and each view's residual (docs/calibration.md)."""
    from grasp_daemon.calibration.board import BoardError, BoardSpec
    from grasp_daemon.calibration.hand_eye import CalibrationError
    from grasp_daemon.calibration.inputs import calibrate_from_files, format_matrix, write_camera_to_base

    try:
        board = BoardSpec.parse(board_text)
    except BoardError as exc:
        raise click.BadParameter(str(exc), param_hint="--board") from None
    if write_config is not None and mount == "in-hand":
        raise click.UsageError("--write-config: in-hand, camera_to_base changes with every robot pose "
                               "(base_T_gripper @ gripper_T_camera); the config holds one fixed transform")
    if sim:
        if robot_poses or images_dir or intrinsics_path:
            raise click.UsageError("--sim renders its own views: leave out --robot-poses, --images and --intrinsics")
        require_simulator(f"{click.get_current_context().command_path} --sim")
        from grasp_daemon.sim.calibration import run_sim_calibration

        try:
            result = run_sim_calibration(mount, views, seed, width, height, board=board)
        except (BoardError, CalibrationError) as exc:
            raise click.ClickException(str(exc)) from None
        solution, report = result.solution, result.to_dict()
        reprojection = dict(zip((r.view for r in solution.residuals), result.reprojection_px))
    else:
        missing = [name for name, value in (("--robot-poses", robot_poses), ("--images", images_dir),
                                            ("--intrinsics", intrinsics_path)) if value is None]
        if missing:
            raise click.UsageError(f"missing {', '.join(missing)} (or --sim for the simulator check)")
        try:
            solution, detections = calibrate_from_files(
                mount, robot_poses, images_dir, intrinsics_path, board, skip_missing, method,
                warn=lambda message: click.echo(message, err=True))
        except (BoardError, CalibrationError) as exc:
            raise click.ClickException(str(exc)) from None
        report = {"mount": mount, "board": str(board), "robot_poses": str(robot_poses), "images": str(images_dir),
                  "reprojection_error_px": {name: d.reprojection_error_px for name, d in detections.items()},
                  "solution": solution.to_dict()}
        reprojection = {name: d.reprojection_error_px for name, d in detections.items()}
    click.echo(f"{'view':<24} {'residual mm':>11} {'residual deg':>12} {'reproj px':>9}")
    for residual in solution.residuals:
        click.echo(f"{residual.view:<24} {residual.translation_mm:>11.2f} {residual.rotation_deg:>12.3f} "
                   f"{reprojection.get(residual.view, float('nan')):>9.2f}")
    click.echo(f"method {solution.method}; residual RMS {solution.rms_translation_mm:.2f} mm, "
               f"{solution.rms_rotation_deg:.3f}°; max {solution.max_translation_mm:.2f} mm, {solution.max_rotation_deg:.3f}°")
    if sim:
        click.echo(f"error against the simulator's true camera: {report['translation_error_m'] * 1000:.2f} mm, "
                   f"{report['rotation_error_deg']:.3f}° ({views} views at {width}x{height}, seed {seed})")
    name = "camera_to_base" if mount == "to-hand" else "gripper_T_camera"
    click.echo(f"{name}: {format_matrix(solution.camera_transform)}")
    if write_config is not None:
        try:
            write_camera_to_base(write_config, solution.camera_transform)
        except CalibrationError as exc:
            raise click.ClickException(str(exc)) from None
        click.echo(f"wrote ros2_input.camera_to_base into {write_config}", err=True)
    if json_out is not None:
        json_out.write_text(json.dumps(report, indent=2) + "\n")
        click.echo(f"wrote {json_out}", err=True)


@main.command()
@click.option("--out", default="docs", show_default=True, type=click.Path(file_okay=False, path_type=Path))
def schema(out: Path) -> None:
    """Write the JSON schemas of the published messages into OUT."""
    from grasp_daemon.formats.schemas import write_schemas

    for path in write_schemas(out):
        click.echo(path)


def _add_plugin_commands() -> None:
    """Plugins add their own subcommands (``train NAME``, ``evaluate NAME``) through a hook."""
    from grasp_daemon.plugins import make_plugin_manager

    make_plugin_manager().hook.grasp_daemon_register_commands(cli=main)


_add_plugin_commands()

if __name__ == "__main__":
    main()
