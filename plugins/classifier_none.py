"""Classifier ``none``: labels nothing, so poses carry no ``object_class`` (the default)."""

from __future__ import annotations

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import Classifier, StageParams, StageSpec
from grasp_daemon.types import Frame, SegmentClass, Segmentation


class NoParams(StageParams):
    pass


class NoClassifier(Classifier):
    def __init__(self, params: NoParams):
        self.params = params

    def classify(self, frame: Frame, segmentation: Segmentation) -> tuple[SegmentClass, ...]:
        return ()


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [StageSpec("classifier", "none", NoParams, NoClassifier, "labels nothing (poses carry no object_class)")]
