"""The hooks a grasp-daemon plugin can implement.  This module is the whole plugin API.

A plugin is a module (or object) with functions marked ``@hookimpl``::

    from grasp_daemon.hookspecs import hookimpl
    from grasp_daemon.stages import Detector, StageParams, StageSpec

    class MyParams(StageParams):
        threshold: float = 0.5

    class MyDetector(Detector):
        name = "mine"
        def __init__(self, params: MyParams): self.params = params
        def detect(self, inputs): return []

    @hookimpl
    def grasp_daemon_register_stages():
        return [StageSpec("detector", "mine", MyParams, MyDetector, "my detector")]

Built-in plugins are listed in ``grasp_daemon.plugins.DEFAULT_PLUGINS``; a
third-party package adds its module to the ``grasp_daemon`` entry-point group::

    [project.entry-points.grasp_daemon]
    mine = "my_package.my_plugin"

and ``grasp-daemon plugins`` lists it.  Then ``detector: mine`` in the config
selects it, and ``params.detector.mine`` holds its parameters.
"""

from __future__ import annotations

import pluggy

from grasp_daemon.stages import StageSpec
from grasp_daemon.types import ErrorReport, PipelineResult

PROJECT_NAME = "grasp_daemon"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)


class ObserverStartError(RuntimeError):
    """An observer from ``grasp_daemon_observers`` could not start (a port taken, a file not
    writable): the message names the setting and the problem; the daemon does not start."""


hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def grasp_daemon_register_stages() -> list[StageSpec]:
    """Return the stage implementations this plugin offers.

    Each :class:`~grasp_daemon.stages.StageSpec` names its stage kind
    (``background``, ``segmentation``, ``classifier``, ``detector`` or ``executor``), the name
    the config selects it by, its pydantic parameter model and a factory that
    builds the stage object from validated parameters.  Names must be unique
    per kind across all plugins.

    A ``classifier`` (:class:`~grasp_daemon.stages.Classifier`) runs between the
    segmentation and the detector: it labels segments with a class and a probability,
    which the pipeline copies onto every pose of that segment (``GraspPose.object_class``,
    ``class_probability``).  ``classifier: none`` (the default) labels nothing.
    """


@hookspec
def grasp_daemon_frame_processed(result: PipelineResult) -> None:
    """Called after every processed frame with its segments, poses and executions.

    Runs in the processing loop: keep it fast, and do not block.  An exception
    here is logged and reported like a failing stage.
    """


@hookspec
def grasp_daemon_observers(config) -> list[object]:
    """Return the observers a daemon starting with ``config`` (a DaemonConfig) should have.

    Each observer is an object with ``@hookimpl`` methods (``grasp_daemon_frame_processed``,
    ``grasp_daemon_error``); the daemon registers it for the life of its Zenoh session and,
    when stopping, unregisters it and calls its ``close()`` if it has one.  Use this for
    observers that need the config (a port, a file), such as the Foxglove live view; return
    ``[]`` when the config does not ask for yours.  Raise :class:`ObserverStartError` naming the
    setting when yours cannot start: the daemon does not start (``grasp-daemon run`` says why in one line).
    """


@hookspec
def grasp_daemon_error(report: ErrorReport) -> None:
    """Called for every error the daemon reports on its errors key."""


@hookspec
def grasp_daemon_register_commands(cli) -> None:
    """Add commands to the ``grasp-daemon`` command line (a :class:`click.Group`).

    A detector that learns adds its trainer under the ``train`` group and its
    evaluation under ``evaluate``, so ``grasp-daemon train NAME`` and
    ``grasp-daemon evaluate NAME`` work without the core knowing the detector::

        @hookimpl
        def grasp_daemon_register_commands(cli):
            @cli.commands["train"].command("mine")
            def train_mine(): ...
    """
