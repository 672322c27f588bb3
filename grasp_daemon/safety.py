"""The safety gate: the one check every pose passes before it is published or executed.

A detector is swappable code and may hand back anything that looks like a
:class:`GraspPose`, including ones built with ``model_construct`` (no
validation): NaN positions, a quaternion pointing elsewhere than ``approach``,
a string for a width.  The gate reads each pose defensively, refuses anything
it cannot vouch for, and *rebuilds* every pose it lets through from the checked
numbers, so what leaves is a validated pose whose quaternion is derived from
the very axes that passed the approach-cone check.  Then the grasp filter's
workspace, opening and cone checks (``grasp_filter.drop_reason``) apply.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any, Iterable, Literal

import numpy as np
from pydantic import ValidationError

from grasp_daemon.geometry import gripper_rotation, matrix_from_quaternion
from grasp_daemon.grasp_filter import DROP_REASONS, GraspFilterConfig, drop_reason
from grasp_daemon.types import GraspPose

GateReason = Literal["malformed", "not_finite", "bad_axes", "orientation_mismatch"]
GATE_REASONS: tuple[GateReason, ...] = ("malformed", "not_finite", "bad_axes", "orientation_mismatch")
REASONS = (*GATE_REASONS, *DROP_REASONS)

# The quaternion may differ from the frame its axes span by rounding, not by intent.
ORIENTATION_TOLERANCE_DEG = 1.0
UNIT_TOLERANCE = 0.01  # |norm - 1| accepted for approach, closing axis and quaternion
PERPENDICULAR_TOLERANCE = 0.05  # |approach · closing| accepted (GraspPose's own bound)


class _Refused(Exception):
    def __init__(self, reason: GateReason):
        self.reason = reason


def _vector(value: Any, length: int) -> np.ndarray:
    """A real-valued vector of ``length``, or refusal (strings, bools, nested lists are malformed)."""
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise _Refused("malformed")
    if not all(isinstance(v, Real) and not isinstance(v, bool) for v in value):
        raise _Refused("malformed")
    vector = np.array([float(v) for v in value], dtype=np.float64)
    if not np.all(np.isfinite(vector)):
        raise _Refused("not_finite")
    return vector


def _number(value: Any) -> float:
    if not isinstance(value, Real) or isinstance(value, bool):
        raise _Refused("malformed")
    number = float(value)
    if not math.isfinite(number):
        raise _Refused("not_finite")
    return number


def _integer(value: Any) -> int:
    if not isinstance(value, Integral) or isinstance(value, bool):
        raise _Refused("malformed")
    return int(value)


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise _Refused("bad_axes")
    return vector / norm


def _rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cosine = (float(np.trace(a.T @ b)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cosine))))


@dataclass(frozen=True)
class SafetyGate:
    """Bounds from the config: the grasp filter's box and cone, and the gripper's opening."""

    grasp_filter: GraspFilterConfig
    max_opening: float

    def check(self, pose: Any) -> tuple[GraspPose | None, str | None]:
        """``(rebuilt pose, None)`` for a safe pose, ``(None, reason)`` otherwise (a reason in ``REASONS``)."""
        try:
            safe = self._rebuild(pose)
        except _Refused as refused:
            return None, refused.reason
        reason = drop_reason(safe, self.grasp_filter, self.max_opening)
        return (safe, None) if reason is None else (None, reason)

    def admit(self, poses: Iterable[Any]) -> tuple[list[GraspPose], dict[str, int]]:
        """The safe poses, rebuilt, in their original order, and how many each check refused
        (every reason present, zero included; a pose counts once, under its first failing check)."""
        kept: list[GraspPose] = []
        refused = dict.fromkeys(REASONS, 0)
        for pose in poses:
            safe, reason = self.check(pose)
            if safe is not None:
                kept.append(safe)
            else:
                refused[reason] += 1
        return kept, refused

    def _rebuild(self, pose: Any) -> GraspPose:
        if not isinstance(pose, GraspPose):
            raise _Refused("malformed")
        fields = pose.__dict__  # model_construct may leave fields out: read, don't trust
        try:
            position = _vector(fields["position"], 3)
            approach = _vector(fields["approach"], 3)
            closing = _vector(fields["closing_axis"], 3)
            quaternion = _vector(fields["orientation"], 4)
            width = _number(fields["width"])
            score = _number(fields["score"])
            frame_id = _integer(fields["frame_id"])
            stamp_ns = _integer(fields["stamp_ns"])
            segment_id = _integer(fields["segment_id"])
            detector = fields["detector"]
            extras = fields.get("extras", {})
            object_class = fields.get("object_class")
            class_probability = fields.get("class_probability")
            if class_probability is not None:
                class_probability = _number(class_probability)
        except KeyError:
            raise _Refused("malformed") from None
        if not isinstance(detector, str) or not isinstance(extras, dict) or not isinstance(object_class, (str, type(None))):
            raise _Refused("malformed")
        try:  # extras go out as JSON: NaN would become null, objects would not serialise at all
            extras = json.loads(json.dumps(extras, allow_nan=False))
        except (TypeError, ValueError, RecursionError):
            raise _Refused("malformed") from None
        approach, closing, quaternion = _unit(approach), _unit(closing), _unit(quaternion)
        if abs(float(approach @ closing)) > PERPENDICULAR_TOLERANCE:
            raise _Refused("bad_axes")
        axes = gripper_rotation(approach, closing)
        if _rotation_angle_deg(matrix_from_quaternion(quaternion), axes) > ORIENTATION_TOLERANCE_DEG:
            raise _Refused("orientation_mismatch")
        try:
            return GraspPose.from_axes(
                position, axes[:, 2], axes[:, 0], width=width, score=score, detector=detector,
                frame_id=frame_id, stamp_ns=stamp_ns, segment_id=segment_id, extras=extras,
                object_class=object_class, class_probability=class_probability,
            )
        except (ValidationError, ValueError):  # e.g. a negative width or frame id
            raise _Refused("malformed") from None
