"""The safety gate: arbitrary poses in (any detector, validated or not), nothing unsafe out."""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grasp_daemon.config import load_and_resolve
from grasp_daemon.grasp_filter import GraspFilterConfig
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.pipeline import Pipeline
from grasp_daemon.plugins import make_plugin_manager, registered_stages
from grasp_daemon.safety import SafetyGate
from grasp_daemon.stages import Detector, StageParams, StageSpec
from grasp_daemon.types import GraspPose
from conftest import write_config
from synthetic import SMALL_BOX, render

LIMITS = GraspFilterConfig(workspace_min=[0.2, -0.5, 0.55], workspace_max=[1.0, 0.5, 1.2], max_approach_angle_deg=30.0)
MAX_OPENING = 0.08
GATE = SafetyGate(LIMITS, MAX_OPENING)


def quaternion_matrix(q) -> np.ndarray:
    """Rotation of a unit quaternion [x, y, z, w], written out here so the test does not trust the gate's helper."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def assert_safe(pose: GraspPose) -> None:
    """What a robot needs of a published pose, checked from the JSON a consumer would read."""
    wire = json.loads(pose.model_dump_json())
    json.dumps(pose.model_dump(), allow_nan=False)  # no NaN/inf anywhere, extras included (they'd go out as null)
    numbers = [*wire["position"], *wire["orientation"], *wire["approach"], *wire["closing_axis"], wire["width"], wire["score"]]
    assert all(isinstance(v, float | int) and math.isfinite(v) for v in numbers), wire
    position, q = np.array(wire["position"]), np.array(wire["orientation"])
    approach, closing = np.array(wire["approach"]), np.array(wire["closing_axis"])
    assert np.all(position >= LIMITS.workspace_min) and np.all(position <= LIMITS.workspace_max), wire
    assert 0 <= wire["width"] <= MAX_OPENING, wire
    assert abs(np.linalg.norm(q) - 1) < 1e-6 and abs(np.linalg.norm(approach) - 1) < 1e-6, wire
    assert abs(approach @ closing) < 1e-6, wire
    # The quaternion's z axis is where the hand moves, its x axis where the fingers close.
    rotation = quaternion_matrix(q)
    assert np.allclose(rotation[:, 2], approach, atol=1e-6) and np.allclose(rotation[:, 0], closing, atol=1e-6), wire
    assert math.degrees(math.acos(np.clip(-rotation[2, 2], -1, 1))) <= LIMITS.max_approach_angle_deg + 1e-9, wire


anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.booleans(),
    st.none(),
    st.text(max_size=3),
)
poison = st.sampled_from([float("nan"), float("inf"), -float("inf"), "1", None, True, 2**64, [1.0]])
component = st.one_of(st.floats(-2, 2), st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1.0, -1.0]))


def vector(length: int):
    return st.one_of(st.lists(component, min_size=length, max_size=length), st.lists(anything, max_size=length + 1), anything)


@st.composite
def arbitrary_pose(draw) -> GraspPose:
    """A pose as a buggy or hostile detector could build it: model_construct skips every validator."""
    fields = {
        "position": draw(st.one_of(st.lists(st.floats(-0.2, 1.4), min_size=3, max_size=3), vector(3))),
        "orientation": draw(vector(4)),
        "approach": draw(vector(3)),
        "closing_axis": draw(vector(3)),
        "width": draw(st.one_of(st.floats(-0.1, 0.2), anything)),
        "score": draw(st.one_of(st.floats(-10, 10), anything)),
        "detector": draw(st.one_of(st.just("test"), anything)),
        "frame_id": draw(st.one_of(st.integers(0, 100), anything)),
        "stamp_ns": draw(st.one_of(st.integers(0, 100), anything)),
        "segment_id": draw(st.one_of(st.integers(-1, 5), anything)),
        "extras": draw(st.one_of(st.just({}), st.dictionaries(st.text(max_size=2), anything, max_size=2))),
    }
    dropped = draw(st.sets(st.sampled_from(sorted(fields)), max_size=1))
    return GraspPose.model_construct(**{k: v for k, v in fields.items() if k not in dropped})


@st.composite
def plausible_pose(draw) -> GraspPose:
    """A valid pose near the limits: tilted up to 45°, around the workspace box, up to 12 cm wide."""
    tilt, heading, roll = draw(st.floats(0, 45)), draw(st.floats(0, 360)), draw(st.floats(0, 360))
    t, h, r = np.radians([tilt, heading, roll])
    approach = np.array([np.sin(t) * np.cos(h), np.sin(t) * np.sin(h), -np.cos(t)])
    first = np.cross(approach, [1.0, 0.0, 0.0]) if abs(approach[0]) < 0.9 else np.cross(approach, [0.0, 1.0, 0.0])
    first /= np.linalg.norm(first)
    closing = np.cos(r) * first + np.sin(r) * np.cross(approach, first)
    low, high = np.array(LIMITS.workspace_min) - 0.05, np.array(LIMITS.workspace_max) + 0.05
    position = [draw(st.floats(float(a), float(b))) for a, b in zip(low, high)]
    return GraspPose.from_axes(
        np.array(position), approach, closing,
        width=draw(st.floats(0, 0.12)), score=draw(st.floats(-5, 5)), detector="test", frame_id=1, stamp_ns=2, segment_id=0,
    )


@st.composite
def tampered_pose(draw) -> GraspPose:
    """A plausible pose with one thing wrong: the quaternion of another frame, or one field poisoned."""
    pose = draw(plausible_pose())
    field = draw(st.sampled_from(["orientation", "position", "approach", "closing_axis", "width", "score", "frame_id", "extras"]))
    current = getattr(pose, field)
    if field == "orientation" and draw(st.booleans()):
        other = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)))
        value = [float(v) for v in other / np.linalg.norm(other)]
    elif isinstance(current, list) and draw(st.booleans()):
        value = [*current]
        value[draw(st.integers(0, len(value) - 1))] = draw(st.one_of(poison, component))
    else:
        value = {"x": draw(poison)} if field == "extras" else draw(st.one_of(poison, anything))
    return GraspPose.model_construct(**{**pose.__dict__, field: value})


EXAMPLES = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@EXAMPLES
@given(st.lists(st.one_of(plausible_pose(), tampered_pose(), arbitrary_pose()), max_size=8))
def test_nothing_unsafe_leaves_the_gate(poses):
    kept, refused = GATE.admit(poses)
    for pose in kept:
        assert_safe(pose)
    assert len(kept) + sum(refused.values()) == len(poses)


@EXAMPLES
@given(tampered_pose())
def test_a_pose_with_one_thing_wrong_is_refused_or_still_safe(pose):
    safe, reason = GATE.check(pose)
    assert (safe is None) != (reason is None)
    if safe is not None:
        assert_safe(safe)


def down_pose(**change) -> GraspPose:
    pose = GraspPose.from_axes(np.array([0.5, 0.0, 0.7]), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]),
                               width=0.05, score=1.0, detector="test", frame_id=1, stamp_ns=2, segment_id=0)
    return GraspPose.model_construct(**{**pose.__dict__, **change})


def test_safe_poses_pass_unchanged():
    kept, refused = GATE.admit([down_pose()])
    assert [pose.model_dump() for pose in kept] == [down_pose().model_dump()]
    assert sum(refused.values()) == 0


def test_each_unsafe_pose_is_refused_with_its_reason():
    # approach straight down but the quaternion turns the hand upside down (the hole of issue 10)
    cases = {
        "orientation_mismatch": down_pose(orientation=[0.0, 0.0, 0.0, 1.0]),
        "not_finite": down_pose(position=[0.5, float("nan"), 0.7]),
        "malformed": down_pose(width="0.05"),
        "bad_axes": down_pose(approach=[0.0, 0.0, -2.0]),
        "outside_workspace": down_pose(position=[0.5, 0.0, 0.5]),
        "too_wide": down_pose(width=0.09),
        "approach_angle": GraspPose.from_axes(np.array([0.5, 0.0, 0.7]), np.array([0.0, 0.7, -0.7]), np.array([1.0, 0.0, 0.0]),
                                              width=0.05, score=1.0, detector="test", frame_id=1, stamp_ns=2, segment_id=0),
    }
    for reason, pose in cases.items():
        assert GATE.check(pose) == (None, reason), reason
    assert GATE.check(down_pose(score=float("inf")))[1] == "not_finite"


class ListDetector(Detector):
    """Returns the poses it was given, as a detector built without validation might."""

    poses: list = []

    def __init__(self, params):
        pass

    def detect(self, inputs):
        return list(self.poses)


class ListDetectorPlugin:
    @hookimpl
    def grasp_daemon_register_stages(self):
        return [StageSpec("detector", "list", StageParams, ListDetector, "returns its poses")]


def test_pipeline_publishes_only_what_passes_the_gate_best_first(tmp_path):
    # Tied to no segment (-1), so the robust ranking leaves the scores as they are.
    ListDetector.poses = [
        down_pose(score=float("nan"), segment_id=-1),  # would sort anywhere and print as null
        down_pose(score=0.2, segment_id=-1),
        down_pose(orientation=[0.0, 0.0, 0.0, 1.0], score=5.0, segment_id=-1),
        down_pose(score=0.9, segment_id=-1),
    ]
    manager = make_plugin_manager((ListDetectorPlugin(),))
    config = write_config(tmp_path / "c.yaml", "tcp/127.0.0.1:7447", detector="list", max_poses=1)
    pipeline = Pipeline.build(load_and_resolve(config, registered_stages(manager)))
    pipeline.perceive(render(frame_id=0, background=True))
    message = pipeline.perceive(render([SMALL_BOX], frame_id=1)).message
    assert [pose.score for pose in message.poses] == [0.9]
    assert message.filtered_out["not_finite"] == 1 and message.filtered_out["orientation_mismatch"] == 1


# -- each check at its edge, one field at a time (fast, so a broken check is named at once) ----------------------


def turned_about_z(degrees: float) -> list[float]:
    """down_pose's quaternion, turned by ``degrees`` about the vertical (the axes stay those of down_pose)."""
    half = math.radians(degrees) / 2
    turn = np.array([0.0, 0.0, math.sin(half), math.cos(half)])  # [x, y, z, w]
    x, y, z, w = down_pose().orientation
    a, b, c, d = turn  # Hamilton product turn * q, written out
    return [d * x + a * w + b * z - c * y, d * y - a * z + b * w + c * x, d * z + a * y - b * x + c * w,
            d * w - a * x - b * y - c * z]


def without(field: str) -> GraspPose:
    return GraspPose.model_construct(**{k: v for k, v in down_pose().__dict__.items() if k != field})


def test_every_field_is_read_as_the_type_a_robot_needs():
    refused = {
        "malformed": [
            down_pose(position=[0.5, 0.0]), down_pose(position=[0.5, 0.0, 0.7, 1.0]), down_pose(position=np.array([0.5, 0.0, 0.7])),
            down_pose(position=[0.5, True, 0.7]), down_pose(position=[0.5, "0", 0.7]), down_pose(orientation=[0.0, 1.0, 0.0]),
            down_pose(width=True), down_pose(width="0.05"), down_pose(width=None), down_pose(score=False),
            down_pose(frame_id=1.0), down_pose(frame_id=True), down_pose(stamp_ns="2"), down_pose(segment_id=0.5),
            down_pose(frame_id=-1), down_pose(width=-0.01),  # numbers, but not valid ones
            down_pose(detector=7), down_pose(extras=[1]), down_pose(extras={"a": float("nan")}), down_pose(extras={"a": object()}),
            without("width"), without("position"), without("detector"), without("segment_id"),
            {"position": [0.5, 0.0, 0.7]}, None,
        ],
        "not_finite": [
            down_pose(position=[0.5, 0.0, float("inf")]), down_pose(approach=[0.0, -float("inf"), -1.0]),
            down_pose(width=float("nan")), down_pose(score=-float("inf")),
        ],
    }
    for reason, poses in refused.items():
        for pose in poses:
            assert GATE.check(pose) == (None, reason), pose
    kept = [
        down_pose(position=(1, 0, 1)),  # a tuple of ints is a position too
        down_pose(frame_id=np.int64(3), stamp_ns=np.uint32(9)),  # numpy integers are integers
        down_pose(width=0, score=np.float32(0.5)),
        down_pose(extras={"inliers": [1, 2], "note": "x"}),
        without("extras"),
    ]
    safe = [GATE.check(pose)[0] for pose in kept]
    assert None not in safe
    assert (safe[0].position, type(safe[0].position[0])) == ([1.0, 0.0, 1.0], float)
    assert (safe[1].frame_id, safe[1].stamp_ns, safe[2].width, safe[2].score) == (3, 9, 0.0, 0.5)
    assert (safe[3].extras, safe[4].extras) == ({"inliers": [1, 2], "note": "x"}, {})


def test_axes_and_quaternion_are_unit_to_one_percent_and_come_out_exactly_unit():
    assert GATE.check(down_pose(approach=[0.0, 0.0, -1.0099]))[0].approach == [0.0, 0.0, -1.0]
    assert GATE.check(down_pose(approach=[0.0, 0.0, -0.9901]))[0].approach == [0.0, 0.0, -1.0]
    assert GATE.check(down_pose(closing_axis=[1.0099, 0.0, 0.0]))[0].closing_axis == [1.0, 0.0, 0.0]
    assert GATE.check(down_pose(orientation=[1.0099 * v for v in down_pose().orientation]))[0].orientation == down_pose().orientation
    for pose in (down_pose(approach=[0.0, 0.0, -1.0101]), down_pose(approach=[0.0, 0.0, -0.9899]),
                 down_pose(closing_axis=[1.0101, 0.0, 0.0]), down_pose(orientation=[0.9899 * v for v in down_pose().orientation])):
        assert GATE.check(pose) == (None, "bad_axes")


def test_axes_may_be_off_perpendicular_by_0_05_and_leave_exactly_perpendicular():
    def tilted_closing(dot: float, scale: float = 1.0) -> GraspPose:
        return down_pose(closing_axis=[scale * math.sqrt(1 - dot * dot), 0.0, -scale * dot])  # approach is (0, 0, -1)

    for dot in (0.049, -0.049):
        safe, reason = GATE.check(tilted_closing(dot))
        assert reason is None and safe.closing_axis == [1.0, 0.0, 0.0] and safe.orientation == down_pose().orientation
    assert GATE.check(tilted_closing(0.0499, scale=1.009))[1] is None  # the bound is on the unit axes' product
    assert GATE.check(tilted_closing(0.05))[1] is None  # a product of exactly 0.05 is within the bound
    for dot in (0.051, -0.051):
        assert GATE.check(tilted_closing(dot)) == (None, "bad_axes")


def test_the_quaternion_may_differ_from_the_axes_by_one_degree():
    assert GATE.check(down_pose(orientation=turned_about_z(0.9)))[0].orientation == down_pose().orientation
    assert GATE.check(down_pose(orientation=turned_about_z(-0.9)))[1] is None
    for degrees in (1.1, -1.1, 90.0, 180.0):
        assert GATE.check(down_pose(orientation=turned_about_z(degrees))) == (None, "orientation_mismatch"), degrees


def test_admit_counts_every_reason_and_keeps_the_order():
    poses = [down_pose(score=0.1), None, down_pose(width=0.09), down_pose(score=0.3), down_pose(width=float("nan")), None]
    kept, refused = GATE.admit(poses)
    assert [pose.score for pose in kept] == [0.1, 0.3]
    assert refused == {"malformed": 2, "not_finite": 1, "bad_axes": 0, "orientation_mismatch": 0,
                       "outside_workspace": 0, "too_wide": 1, "approach_angle": 0}
    assert GATE.admit([]) == ([], refused | {"malformed": 0, "not_finite": 0, "too_wide": 0})


def test_half_a_turn_between_quaternion_and_axes_is_refused_where_rounding_leaves_acos_range():
    # Found by search: for these axes, the cosine of the angle between the frames rounds to -1.0000000000000002.
    upside_down = down_pose(approach=[-0.4709236251475196, 0.388541780964582, -0.792001403864153],
                            closing_axis=[0.8595340422976048, 0.0, -0.5110784970349851],
                            orientation=[-0.047201392126228564, -0.9962100901265355, -0.021633319479840405, 0.06978169100637552])
    assert GATE.check(upside_down) == (None, "orientation_mismatch")


def test_a_wrong_type_is_named_before_the_geometry_and_missing_extras_are_none():
    for wrong_type in (down_pose(detector=7, approach=[0.0, 0.0, -2.0]), down_pose(extras=[1], approach=[0.0, 0.0, -2.0])):
        assert GATE.check(wrong_type) == (None, "malformed")  # not bad_axes: the first failing check counts
    bare = down_pose(extras={"a": 1})
    del bare.__dict__["extras"]  # as a detector may build it: model_construct's default gone too
    safe, reason = GATE.check(bare)
    assert reason is None and safe.extras == {}
