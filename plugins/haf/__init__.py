"""Detector ``haf``: Height Accumulated Features, one module per idea.

grid (height grids per approach and roll), features (HAF from integral images),
classifier (F-score selection + RBF SVM), model (the shipped arrays), search
(candidates, neighbourhood score, pose geometry), detector (the stage),
training (``grasp-daemon train haf``: physics labels, then fit).
"""

from __future__ import annotations

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import StageSpec


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    from grasp_daemon_plugins.haf.detector import HafDetector, HafParams

    return [
        StageSpec(
            kind="detector",
            name="haf",
            params=HafParams,
            factory=HafDetector,
            summary="Height Accumulated Features: height grids per approach, RBF SVM per closing rotation",
        )
    ]


@hookimpl
def grasp_daemon_register_commands(cli) -> None:
    from grasp_daemon_plugins.haf.training import add_train_command

    add_train_command(cli.commands["train"])
