"""Plugin discovery: the built-in plugins, the entry-point group, and stage lookup."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import pluggy

from grasp_daemon import hookspecs
from grasp_daemon.stages import STAGE_KINDS, StageSpec

ENTRY_POINT_GROUP = "grasp_daemon"

DEFAULT_PLUGINS: tuple[str, ...] = (
    "grasp_daemon_plugins.background_mog2",
    "grasp_daemon_plugins.segmentation_tabletop",
    "grasp_daemon_plugins.segmentation_convexity",
    "grasp_daemon_plugins.segmentation_kmeans",
    "grasp_daemon_plugins.detector_pca",
    "grasp_daemon_plugins.agile",
    "grasp_daemon_plugins.executor_publish",
    "grasp_daemon_plugins.executor_pybullet",
)


class PluginError(Exception):
    """A plugin could not be loaded, or two plugins claim the same stage name."""


@dataclass(frozen=True)
class RegisteredStage:
    spec: StageSpec
    plugin: str  # the module or distribution it came from


def make_plugin_manager(extra_plugins: tuple[object, ...] = ()) -> pluggy.PluginManager:
    """A plugin manager with the built-ins, every installed entry point and ``extra_plugins``."""
    manager = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    manager.add_hookspecs(hookspecs)
    for module_name in DEFAULT_PLUGINS:
        manager.register(importlib.import_module(module_name), name=module_name)
    manager.load_setuptools_entrypoints(ENTRY_POINT_GROUP)
    for plugin in extra_plugins:
        manager.register(plugin)
    return manager


def registered_stages(manager: pluggy.PluginManager) -> dict[tuple[str, str], RegisteredStage]:
    """Every stage the plugins offer, keyed by ``(kind, name)``."""
    stages: dict[tuple[str, str], RegisteredStage] = {}
    for impl in manager.hook.grasp_daemon_register_stages.get_hookimpls():
        plugin_name = manager.get_name(impl.plugin) or repr(impl.plugin)
        for spec in impl.function() or []:
            if spec.kind not in STAGE_KINDS:
                raise PluginError(f"plugin {plugin_name}: unknown stage kind {spec.kind!r}")
            key = (spec.kind, spec.name)
            if key in stages:
                raise PluginError(
                    f"{spec.kind} {spec.name!r} is registered by both {stages[key].plugin} and {plugin_name}"
                )
            stages[key] = RegisteredStage(spec=spec, plugin=plugin_name)
    return stages
