"""Classifier ``shape_context``: what a segment is, from its outline's shape contexts and its depth profile.

Modules: ``outline`` (contour -> resampled points), ``descriptor`` (log-polar shape-context
histograms, bag of codebook words), ``depth_profile`` (heights inside the outline), ``features``
(a segment's feature vector), ``model`` (the plain-array RBF SVM with probabilities),
``classifier`` (the stage), ``training`` (rendered views, grid search, evaluation) and
``commands`` (``train shape_context``, ``evaluate classifier``).
"""

from __future__ import annotations

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import StageSpec
from grasp_daemon_plugins.shape_context.classifier import ShapeContextClassifier, ShapeContextParams


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec("classifier", "shape_context", ShapeContextParams, ShapeContextClassifier,
                  "labels each segment cup, bowl, plate, bottle or box (shape contexts + depth profile, RBF SVM)")
    ]


@hookimpl
def grasp_daemon_register_commands(cli) -> None:
    from grasp_daemon_plugins.shape_context.commands import add_commands

    add_commands(cli)
