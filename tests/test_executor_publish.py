"""The built-in stages register under their config names; executor publish moves nothing."""

from __future__ import annotations

from synthetic import SMALL_BOX, render

from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.stages import ExecutionInput


def test_the_built_in_stages_are_registered():
    stages = registered_stages(make_plugin_manager())

    for key in [("background", "mog2"), ("segmentation", "tabletop"), ("detector", "pca"), ("executor", "publish")]:
        assert key in stages


def test_publish_executes_nothing():
    spec = registered_stages(make_plugin_manager())[("executor", "publish")].spec
    executor = spec.factory(spec.params())

    assert executor.execute(ExecutionInput(frame=render([SMALL_BOX]), segments=(), poses=(), table=None)) == []
    executor.close()
