"""What a stage is: the five stage interfaces and the description a plugin registers.

A plugin registers :class:`StageSpec` objects through the
``grasp_daemon_register_stages`` hook (``grasp_daemon/hookspecs.py``).  The
config names one spec per stage kind; the daemon validates the config's
``params`` with the spec's pydantic model and calls ``factory(params)`` to get
the stage object.  Stage objects keep their own state (a background model
learns across frames) and are rebuilt on a config reload.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Callable, Literal

from pydantic import BaseModel, ConfigDict

from grasp_daemon.types import (
    DetectionInput,
    ExecutionResult,
    ForegroundMask,
    Frame,
    GraspPose,
    Segment,
    SegmentClass,
    Segmentation,
    TablePlane,
)

StageKind = Literal["background", "segmentation", "classifier", "detector", "executor"]
STAGE_KINDS: tuple[StageKind, ...] = ("background", "segmentation", "classifier", "detector", "executor")


class StageParams(BaseModel):
    """Base for a stage's parameter model: a misspelt field is an error."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class BackgroundModel(abc.ABC):
    """Splits a frame into foreground (maybe an object) and background."""

    @abc.abstractmethod
    def apply(self, frame: Frame) -> ForegroundMask: ...


class Segmenter(abc.ABC):
    """Finds the objects: one :class:`~grasp_daemon.types.Segment` per object."""

    @abc.abstractmethod
    def segment(self, frame: Frame, foreground: ForegroundMask) -> Segmentation: ...


class Classifier(abc.ABC):
    """Says what each segment is: a class name and its probability.  Optional (``classifier: none``)."""

    @abc.abstractmethod
    def classify(self, frame: Frame, segmentation: Segmentation) -> tuple[SegmentClass, ...]:
        """One :class:`~grasp_daemon.types.SegmentClass` per segment it could label (it may skip some)."""


class Detector(abc.ABC):
    """Proposes grasp poses in the base frame, best first.  ``name`` fills ``GraspPose.detector``."""

    name: str = "detector"

    @abc.abstractmethod
    def detect(self, inputs: DetectionInput) -> list[GraspPose]: ...


@dataclass(frozen=True)
class ExecutionInput:
    frame: Frame
    segments: tuple[Segment, ...]
    poses: tuple[GraspPose, ...]  # filtered, best first
    table: TablePlane | None  # from the segmentation, None when no table was found


class Executor(abc.ABC):
    """Acts on the filtered poses.  Returns one result per grasp it executed (may be none)."""

    @abc.abstractmethod
    def execute(self, inputs: ExecutionInput) -> list[ExecutionResult]: ...

    def close(self) -> None:
        """Release resources (simulators, hardware links) on shutdown or reload."""


@dataclass(frozen=True)
class StageSpec:
    """A stage implementation a plugin offers: ``kind``/``name`` are what the config writes."""

    kind: StageKind
    name: str
    params: type[StageParams]
    factory: Callable[[StageParams], BackgroundModel | Segmenter | Classifier | Detector | Executor]
    summary: str = ""
