"""The data types that flow between stages, defined once and used everywhere.

Wire-facing types (frame header, scene description, grasp pose, execution
result, status, error) are pydantic models: they validate what arrives and
generate the JSON schemas in ``docs/``.  In-process types that carry numpy
arrays (frame, segment, scene cloud, stage inputs) are frozen dataclasses.

Conventions (see ``docs/protocol.md``):

* Camera frame: OpenCV pinhole, x right, y down, z forward.  ``depth`` is the
  z coordinate in the camera frame, not the length of the ray.
* Robot base frame: z up, metres.  ``camera_to_base`` maps camera-frame points
  to base-frame points: ``p_base = T @ [p_cam, 1]``.
* Gripper frame of a grasp pose: z axis = approach (the direction the hand
  moves towards the object), x axis = closing axis (the fingers move along
  it), y = z × x.  ``orientation`` is that frame's rotation as a quaternion,
  ``[x, y, z, w]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from grasp_daemon.geometry import gripper_quaternion, orthonormal_axes

PROTOCOL_VERSION = "grasp-daemon/rgbd/1"

ColorEncoding = Literal["rgb8", "bgr8"]
DepthEncoding = Literal["16UC1", "32FC1"]

INT64_MAX = 2**63 - 1  # ids and stamps are int64 on the wire (ROS 2, MCAP)
COLOR_CHANNELS = 3
DEPTH_BYTES_PER_PIXEL = {"16UC1": 2, "32FC1": 4}
DEPTH_DTYPES = {"16UC1": np.dtype("<u2"), "32FC1": np.dtype("<f4")}


class _Strict(BaseModel):
    """Base for wire models: unknown fields are errors, not silently dropped."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class _Wire(_Strict):
    """Base for what arrives from the network: no NaN or inf in any float (see also
    ``protocol.decode_header``, which validates the JSON in strict mode: no coercion)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


MAX_FOCAL_PX = 1e6
MAX_TRANSLATION_M = 100.0  # camera_to_base translation: a camera farther than this from the base is a unit slip


def _finite(values: list[float], what: str) -> list[float]:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{what} must be finite numbers")
    return values


class Intrinsics(_Wire):
    """Pinhole intrinsics in pixels (the header checks cx, cy against the image size)."""

    fx: float = Field(gt=0, le=MAX_FOCAL_PX)
    fy: float = Field(gt=0, le=MAX_FOCAL_PX)
    cx: float
    cy: float


class SceneObject(_Wire):
    """One object of a simulated scene, as the simulator placed it."""

    name: str
    urdf: str = Field(description="URDF path relative to pybullet_data, or absolute")
    position: list[float] = Field(min_length=3, max_length=3, description="base frame, m")
    orientation: list[float] = Field(min_length=4, max_length=4, description="quaternion xyzw")
    scale: float = Field(default=1.0, gt=0)
    aabb_min: list[float] = Field(min_length=3, max_length=3, description="axis-aligned bounds, base frame")
    aabb_max: list[float] = Field(min_length=3, max_length=3)
    mass: float | None = Field(default=None, gt=0, description="kg; None: the URDF's")
    lateral_friction: float | None = Field(default=None, ge=0, description="None: the URDF's")
    inertia_diagonal: list[float] | None = Field(
        default=None, min_length=3, max_length=3, description="kg m², in the inertial frame; None: PyBullet's"
    )


class SceneDescription(_Wire):
    """What the simulator knows about the scene: ground truth for tests and the executor."""

    source: str = "pybullet"
    seed: int | None = Field(default=None, ge=-INT64_MAX - 1, le=INT64_MAX)
    table_height: float = Field(description="z of the table top in the base frame, m")
    objects: list[SceneObject] = Field(default_factory=list)


def check_camera_to_base(value: list[list[float]]) -> list[list[float]]:
    """A 4x4 rigid transform (rotation, no reflection, metres), or ValueError saying what is wrong."""
    if len(value) != 4 or any(len(row) != 4 for row in value):
        raise ValueError("camera_to_base must be 4x4")
    _finite([v for row in value for v in row], "camera_to_base")
    matrix = np.asarray(value)
    if not np.allclose(matrix[3], [0, 0, 0, 1], atol=1e-6):
        raise ValueError("camera_to_base last row must be [0, 0, 0, 1]")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-3):
        raise ValueError("camera_to_base rotation part is not orthonormal")
    if np.linalg.det(rotation) < 0:
        # The classic OpenGL-vs-OpenCV slip (one axis flipped): a mirrored world, wrong poses.
        raise ValueError("camera_to_base rotation is a reflection (determinant -1), not a rotation")
    if np.linalg.norm(matrix[:3, 3]) > MAX_TRANSLATION_M:
        raise ValueError(f"camera_to_base translation is more than {MAX_TRANSLATION_M:g} m from the base (metres expected)")
    return value


class FrameHeader(_Wire):
    """The JSON header at the front of every frame sample (docs/protocol.md)."""

    protocol: Literal["grasp-daemon/rgbd/1"] = PROTOCOL_VERSION
    frame_id: int = Field(ge=0, le=INT64_MAX, description="increasing per publisher")
    stamp_ns: int = Field(ge=0, le=INT64_MAX, description="capture time, ns since the Unix epoch")
    width: int = Field(gt=0, le=8192)
    height: int = Field(gt=0, le=8192)
    color_encoding: ColorEncoding = "rgb8"
    depth_encoding: DepthEncoding = "16UC1"
    intrinsics: Intrinsics
    camera_to_base: list[list[float]] = Field(description="4x4 row-major homogeneous transform")
    background: bool = Field(
        default=False, description="true when the frame shows the empty workspace (for background models)"
    )
    scene: SceneDescription | None = None

    @field_validator("camera_to_base")
    @classmethod
    def _check_transform(cls, value: list[list[float]]) -> list[list[float]]:
        return check_camera_to_base(value)

    @model_validator(mode="after")
    def _check_principal_point(self) -> "FrameHeader":
        # Off-centre is fine, but a principal point beyond one image size off the image is an error.
        cx, cy = self.intrinsics.cx, self.intrinsics.cy
        if not (-self.width <= cx <= 2 * self.width and -self.height <= cy <= 2 * self.height):
            raise ValueError(f"intrinsics cx, cy ({cx:g}, {cy:g}) are far outside the {self.width}x{self.height} image")
        return self

    @property
    def color_nbytes(self) -> int:
        return self.width * self.height * COLOR_CHANNELS

    @property
    def depth_nbytes(self) -> int:
        return self.width * self.height * DEPTH_BYTES_PER_PIXEL[self.depth_encoding]


@dataclass(frozen=True, eq=False)
class Frame:
    """One decoded RGB-D frame.  ``color`` is always RGB; ``depth`` is always float32 metres,
    with 0 where the sensor gave no value (NaN, inf and 0 on the wire all become 0)."""

    header: FrameHeader
    color: np.ndarray  # (H, W, 3) uint8, RGB
    depth: np.ndarray  # (H, W) float32, metres, 0 = missing
    # (H, W) bool: the pixels whose depth the sensor measured in this frame.  None: every pixel
    # with depth > 0 (a frame as decoded).  Set by the depth filter chain, whose hole filling
    # and temporal persistence give depth to pixels that were not measured
    # (grasp_daemon/perception/depth_filter.py).
    measured: np.ndarray | None = None

    def measured_mask(self) -> np.ndarray:
        """(H, W) bool: ``measured``, or where depth > 0 when the frame has none."""
        return self.depth > 0 if self.measured is None else self.measured

    @property
    def frame_id(self) -> int:
        return self.header.frame_id

    @property
    def camera_to_base(self) -> np.ndarray:
        return np.asarray(self.header.camera_to_base, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class ForegroundMask:
    """Output of the background stage."""

    mask: np.ndarray  # (H, W) bool, True = foreground (may belong to an object)
    depth: np.ndarray  # (H, W) float32 metres, smoothed and hole-filled
    learned: bool  # False while the model has not seen a background yet: mask is then all True


@dataclass(frozen=True, eq=False)
class TablePlane:
    """Plane ``normal · p + offset = 0`` in the base frame, normal pointing up (towards the camera)."""

    normal: np.ndarray  # (3,) unit
    offset: float
    hull: np.ndarray  # (K, 2) convex hull of the table points, in plane coordinates (base x, y)

    def height_of(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset

    def z_at(self, xy) -> float:
        """z of the plane above the base-frame point ``xy``."""
        nx, ny, nz = self.normal
        if abs(nz) < 1e-6:
            raise ValueError("the table plane is vertical")
        return float(-(nx * xy[0] + ny * xy[1] + self.offset) / nz)


@dataclass(frozen=True, eq=False)
class SceneCloud:
    """The whole frame as a point cloud in the base frame (for collision checks)."""

    points: np.ndarray  # (N, 3) float64
    normals: np.ndarray  # (N, 3) float64, unit, facing the camera
    pixels: np.ndarray  # (N, 2) int32 (u, v) of each point


@dataclass(frozen=True, eq=False)
class OrganizedCloud:
    """The frame's (smoothed) depth image as one base-frame point and normal per pixel.

    Computed once by the segmentation stage (``grasp_daemon/perception/organized.py``) and
    handed on, so a detector needing a pixel's 3-D point or normal looks it up
    instead of back-projecting or estimating normals again.
    """

    points: np.ndarray  # (H, W, 3) float32, base frame; 0 where not valid
    normals: np.ndarray  # (H, W, 3) float32, unit, facing the camera; 0 where not valid
    valid: np.ndarray  # (H, W) bool: the pixel has depth


@dataclass(frozen=True, eq=False)
class Segment:
    """One object hypothesis above the table."""

    segment_id: int
    points: np.ndarray  # (N, 3) float64, base frame
    normals: np.ndarray  # (N, 3) float64, unit, facing the camera
    colors: np.ndarray  # (N, 3) uint8 RGB
    pixels: np.ndarray  # (N, 2) int32 (u, v)
    mask: np.ndarray  # (H, W) bool
    bbox: tuple[int, int, int, int]  # (u_min, v_min, u_max, v_max), inclusive pixel bounds

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Output of the segmentation stage."""

    segments: tuple[Segment, ...]
    scene: SceneCloud
    table: TablePlane | None
    organized: OrganizedCloud | None = None  # every pixel's point and normal, when the segmenter made them


@dataclass(frozen=True)
class SegmentClass:
    """What the classifier stage says a segment is."""

    segment_id: int
    object_class: str
    probability: float  # of that class, in [0, 1]


@dataclass(frozen=True, eq=False)
class DetectionInput:
    """Everything a detector may use.  Image-space detectors read ``frame``,
    ``foreground`` and each segment's ``mask``; point-cloud detectors read each
    segment's ``points``/``normals`` and ``segmentation.scene`` for collisions."""

    frame: Frame
    foreground: ForegroundMask
    segmentation: Segmentation
    gripper: "GripperLimits"

    @property
    def segments(self) -> tuple[Segment, ...]:
        return self.segmentation.segments


@dataclass(frozen=True)
class PoseUncertainty:
    """How well the cell knows where the camera is (its hand-eye calibration): a grasp seen in the
    frame may really be off by ``translation_m`` plus a rotation of ``rotation_deg`` about the camera."""

    translation_m: float = 0.0
    rotation_deg: float = 0.0


@dataclass(frozen=True)
class GripperLimits:
    """What every detector must respect; the grasp filter enforces it again."""

    max_opening: float = 0.08  # m
    finger_depth: float = 0.04  # m, how far the fingers reach past the palm
    pose_uncertainty: PoseUncertainty = PoseUncertainty()

    def clearance_for(self, distance_to_camera: float) -> float:
        """How far a grasp may be from where it was seen, at this distance from the camera, m."""
        return self.pose_uncertainty.translation_m + math.radians(self.pose_uncertainty.rotation_deg) * distance_to_camera


Vector3 = list[float]


def _unit(value: list[float], what: str) -> list[float]:
    _finite(value, what)
    norm = math.sqrt(sum(v * v for v in value))
    if not 0.99 < norm < 1.01:
        raise ValueError(f"{what} must be a unit vector (norm {norm:.3f})")
    return value


class GraspPose(_Strict):
    """One grasp in the robot base frame (docs/protocol.md)."""

    model_config = ConfigDict(extra="forbid", frozen=True, json_schema_extra={"title": "GraspPose"})

    position: Vector3 = Field(min_length=3, max_length=3, description="grasp centre between the fingertips, m")
    orientation: list[float] = Field(
        min_length=4, max_length=4, description="quaternion xyzw of the gripper frame (z=approach, x=closing)"
    )
    approach: Vector3 = Field(min_length=3, max_length=3, description="unit vector the hand moves along")
    closing_axis: Vector3 = Field(min_length=3, max_length=3, description="unit vector the fingers close along")
    width: float = Field(ge=0, allow_inf_nan=False, description="opening width needed, m")
    score: float = Field(allow_inf_nan=False, description="detector's confidence; higher is better")
    detector: str
    frame_id: int = Field(ge=0, le=INT64_MAX, description="id of the frame the grasp was detected in")
    stamp_ns: int = Field(ge=0, le=INT64_MAX, description="that frame's timestamp")
    segment_id: int = Field(description="segment the grasp belongs to, -1 if none")
    extras: dict[str, Any] = Field(default_factory=dict, description="detector-specific details")
    object_class: str | None = Field(
        default=None, description="what the classifier stage says the pose's segment is (null: no classifier, or no label)"
    )
    class_probability: float | None = Field(
        default=None, ge=0, le=1, allow_inf_nan=False, description="the classifier's probability of object_class"
    )

    @field_validator("position")
    @classmethod
    def _check_position(cls, value: list[float]) -> list[float]:
        return _finite(value, "position")

    @field_validator("orientation")
    @classmethod
    def _check_orientation(cls, value: list[float]) -> list[float]:
        return _unit(value, "orientation")

    @field_validator("approach")
    @classmethod
    def _check_approach(cls, value: list[float]) -> list[float]:
        return _unit(value, "approach")

    @field_validator("closing_axis")
    @classmethod
    def _check_closing(cls, value: list[float]) -> list[float]:
        return _unit(value, "closing_axis")

    @model_validator(mode="after")
    def _check_axes(self) -> "GraspPose":
        dot = sum(a * b for a, b in zip(self.approach, self.closing_axis))
        if abs(dot) > 0.05:
            raise ValueError(f"approach and closing_axis must be perpendicular (dot {dot:.3f})")
        return self

    def grasp_key(self) -> tuple:
        """Identity of the grasp itself: poses within about a millimetre and a degree share it."""
        return (
            tuple(round(v, 3) for v in self.position),
            tuple(round(v, 2) for v in self.approach),
            tuple(round(v, 2) for v in self.closing_axis),
        )

    @classmethod
    def from_axes(
        cls,
        position: np.ndarray,
        approach: np.ndarray,
        closing_axis: np.ndarray,
        **fields: Any,
    ) -> "GraspPose":
        """Build a pose from numpy axes; closing_axis is made exactly perpendicular to approach."""
        approach_u, closing_u = orthonormal_axes(approach, closing_axis)
        return cls(
            position=[float(v) for v in position],
            orientation=[float(v) for v in gripper_quaternion(approach_u, closing_u)],
            approach=[float(v) for v in approach_u],
            closing_axis=[float(v) for v in closing_u],
            **fields,
        )


class GraspMessage(_Strict):
    """One message on ``grasp_daemon/grasps`` per processed frame: its poses, best first."""

    frame_id: int
    stamp_ns: int
    detector: str
    poses: list[GraspPose]
    filtered_out: dict[str, int] = Field(
        default_factory=dict, description="detector poses the grasp filter dropped, by reason"
    )
    latency_ms: dict[str, float] = Field(description="per-stage processing time for this frame")


ExecutionReason = Literal[
    "lifted",
    "collision_on_approach",
    "closed_on_nothing",
    "slipped_during_lift",
    "out_of_reach",
]


class ExecutionResult(_Strict):
    """One executed grasp, published on ``grasp_daemon/executions``."""

    pose: GraspPose
    success: bool
    reason: ExecutionReason
    object_name: str | None = Field(default=None, description="object lifted or touched, if known")
    world: Literal["scene_description", "segments"] = Field(description="what the simulated world came from")
    sim_time_s: float = Field(ge=0)
    wall_time_s: float = Field(ge=0)
    executor: str
    world_after: SceneDescription | None = Field(
        default=None,
        description="the described world as the gripper left it (a lifted object taken away, pushed or "
        "toppled ones where they came to rest, ones knocked off the table gone); None for a segments world",
    )
    placed_in: str | None = Field(
        default=None,
        description="the bin the lifted object was carried to and landed in (executor bins configured and one takes the "
        "pose's object_class); null: no bins, no bin for that class, or it came to rest outside the bin",
    )


class StageLatency(_Strict):
    p50_ms: float
    p95_ms: float
    max_ms: float

    @classmethod
    def of(cls, values_ms) -> "StageLatency":
        values = np.asarray(values_ms, dtype=np.float64)
        return cls(
            p50_ms=round(float(np.percentile(values, 50)), 3),
            p95_ms=round(float(np.percentile(values, 95)), 3),
            max_ms=round(float(values.max()), 3),
        )


class DaemonStatus(_Strict):
    """Published every second on ``grasp_daemon/status``."""

    state: Literal["ok", "stalled"] = Field(
        description="stalled while a frame has been in the stages for longer than frame_deadline_s"
    )
    last_frame_age_s: float | None = Field(description="seconds since the last frame was answered; null before the first")
    uptime_s: float
    frames_received: int
    frames_processed: int
    frames_dropped: int
    errors: int
    detector: str
    latency: dict[str, StageLatency]
    input_problem: str | None = Field(
        default=None, description="why the frame source gives no frames now (input: realsense: a missing camera or "
        "recording, retried); null while it works")


class ErrorReport(_Strict):
    """Published on ``grasp_daemon/errors`` for every rejected frame or failed stage."""

    kind: Literal["bad_frame", "stage_failed", "stage_timeout", "config_rejected", "executor_failed", "input_unavailable"]
    frame_id: int | None = Field(description="id of the frame, when it could be read")
    stage: str | None = None
    message: str
    stamp_ns: int


@dataclass(frozen=True, eq=False)
class PipelineResult:
    """What one frame produced."""

    frame: Frame
    segmentation: Segmentation
    message: GraspMessage
    executions: tuple[ExecutionResult, ...] = field(default=())
    executor_ms: float | None = None  # set once the executor has run
    classes: tuple[SegmentClass, ...] = field(default=())  # the classifier stage's labels
