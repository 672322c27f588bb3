"""Executor ``publish``: executes nothing.

The daemon always publishes the filtered poses on its grasps key whatever the
executor; this executor is for running the daemon as a pure perception
service, where a robot elsewhere picks the poses up.  It returns no
execution results.
"""

from __future__ import annotations

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import ExecutionInput, Executor, StageParams, StageSpec
from grasp_daemon.types import ExecutionResult


class PublishParams(StageParams):
    """No parameters."""


class PublishExecutor(Executor):
    def __init__(self, params: PublishParams):
        self.params = params

    def execute(self, inputs: ExecutionInput) -> list[ExecutionResult]:
        return []


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="executor",
            name="publish",
            params=PublishParams,
            factory=PublishExecutor,
            summary="moves nothing: the poses are only published",
        )
    ]
