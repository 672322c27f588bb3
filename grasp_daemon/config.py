"""The daemon's YAML config: its pydantic model, loading, and errors that name file and field.

One line selects each stage (``detector: pca``); each stage's parameters live
under ``params.<kind>.<name>`` so swapping the detector touches one line and
keeps every detector's settings.  The ``zenoh`` section becomes Zenoh's own config
here (``zenoh_config``), so a setting Zenoh refuses is a config error.
"""

from __future__ import annotations

import importlib.util
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from grasp_daemon.grasp_filter import GraspFilterConfig
from grasp_daemon.grasping.robustness import RobustnessSettings
from grasp_daemon.perception.depth_filter import DepthFilterSettings
from grasp_daemon.cameras.realsense import RealSenseSettings
from grasp_daemon.install.extras import missing_extra_message
from grasp_daemon.plugins import RegisteredStage, unavailable_hint
from grasp_daemon.protocol import DEFAULT_MAX_FRAME_PIXELS, DEFAULT_MIN_VALID_DEPTH
from grasp_daemon.ros2.discovery import ROS_NAME
from grasp_daemon.ros2.input import Ros2InputSettings
from grasp_daemon.ros2.publisher import Ros2Settings
from grasp_daemon.stages import STAGE_KINDS, StageParams
from grasp_daemon.types import GripperLimits, PoseUncertainty


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def _readable_file(path: Path | None) -> Path | None:
    if path is not None and not (path.is_file() and os.access(path, os.R_OK)):
        raise ValueError(f"{path}: no such file, or not readable by this user")
    return path


class TlsSettings(_Section):
    """TLS for ``tls/`` endpoints (Zenoh ``transport/link/tls``); PEM files."""

    root_ca_certificate: Path = Field(description="CA that signed the other side's certificate")
    certificate: Path = Field(description="this side's certificate (presented when listening and, with mutual, connecting)")
    private_key: Path = Field(description="this side's private key")
    mutual: bool = Field(default=True, description="require a certificate signed by root_ca_certificate from every remote")

    @field_validator("root_ca_certificate", "certificate", "private_key")
    @classmethod
    def _files(cls, value: Path) -> Path:
        return _readable_file(value)


class UserPasswordSettings(_Section):
    """Zenoh user/password authentication (``transport/auth/usrpwd``)."""

    user: str | None = Field(default=None, description="this side's user name (to authenticate to a router)")
    password_file: Path | None = Field(default=None, description="file holding this side's password on its first line")
    dictionary_file: Path | None = Field(
        default=None, description="who may connect: one user:password per line (the listening side)"
    )

    @field_validator("password_file", "dictionary_file")
    @classmethod
    def _files(cls, value: Path | None) -> Path | None:
        return _readable_file(value)

    @model_validator(mode="after")
    def _pair(self) -> "UserPasswordSettings":
        if (self.user is None) != (self.password_file is None):
            raise ValueError("user and password_file go together")
        if self.user is None and self.dictionary_file is None:
            raise ValueError("set user + password_file, dictionary_file, or both")
        return self

    def password(self) -> str | None:
        return None if self.password_file is None else self.password_file.read_text().splitlines()[0].strip()


class ZenohSettings(_Section):
    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = Field(default_factory=list, description="endpoints such as tcp/127.0.0.1:7447")
    connect: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    tls: TlsSettings | None = Field(default=None, description="required by tls/ and quic/ endpoints")
    auth: UserPasswordSettings | None = None
    access_control: dict[str, Any] | None = Field(
        default=None, description="Zenoh's access_control section, passed through (which remote may put/subscribe which keys)"
    )

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for endpoint in value:
            if "/" not in endpoint:
                raise ValueError(f"endpoint {endpoint!r} must look like tcp/HOST:PORT")
        return value

    @model_validator(mode="after")
    def _tls_for_tls_endpoints(self) -> "ZenohSettings":
        secure = [e for e in self.listen + self.connect if e.split("/", 1)[0] in ("tls", "quic")]
        if secure and self.tls is None:
            raise ValueError(f"endpoint {secure[0]!r} needs zenoh.tls (root_ca_certificate, certificate, private_key)")
        return self


# A lost link (router or daemon restarted) is retried at least every second, so
# traffic flows again within about a second of the other end being back.
RECONNECT_PERIOD_MAX_MS = 1000


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(settings.mode))
    config.insert_json5("listen/endpoints", json.dumps(settings.listen))
    config.insert_json5("connect/endpoints", json.dumps(settings.connect))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    config.insert_json5(
        "connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": RECONNECT_PERIOD_MAX_MS, "period_increase_factor": 2})
    )
    if settings.tls is not None:
        tls = settings.tls
        for key, value in {
            "root_ca_certificate": str(tls.root_ca_certificate),
            "listen_certificate": str(tls.certificate),
            "listen_private_key": str(tls.private_key),
            "connect_certificate": str(tls.certificate),
            "connect_private_key": str(tls.private_key),
            "enable_mtls": tls.mutual,
        }.items():
            config.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    if settings.auth is not None:
        auth = settings.auth
        for key, value in {"user": auth.user, "password": auth.password(), "dictionary_file":
                           None if auth.dictionary_file is None else str(auth.dictionary_file)}.items():
            if value is not None:
                config.insert_json5(f"transport/auth/usrpwd/{key}", json.dumps(value))
    if settings.access_control is not None:
        config.insert_json5("access_control", json.dumps(settings.access_control))
    if settings.mode == "client":
        # A client has no link without its router/daemon: wait for it (retrying) instead of
        # failing at once, so the processes of a topology can be started in any order.
        config.insert_json5("connect/timeout_ms", "-1")
    return config


def check_zenoh_settings(settings: ZenohSettings) -> str | None:
    """Zenoh's own objection to the settings (e.g. a malformed access_control section), or None."""
    try:
        zenoh_config(settings)
    except zenoh.ZError as exc:
        return str(exc).split(" at /")[0]
    return None


class Keys(_Section):
    frames: str = "camera/rgbd"
    grasps: str = "grasp_daemon/grasps"
    executions: str = "grasp_daemon/executions"
    status: str = "grasp_daemon/status"
    errors: str = "grasp_daemon/errors"
    alive: str = "grasp_daemon/alive"


class PoseUncertaintySettings(_Section):
    """How well the cell knows where its camera is: a careful ChArUco hand-eye calibration is about
    2 mm / 0.2°, a quick one 3 mm / 0.5° (docs/robustness.md)."""

    translation_m: float = Field(default=0.0, ge=0, le=0.05, description="calibration translation error, m")
    rotation_deg: float = Field(default=0.0, ge=0, le=10, description="calibration rotation error (about the camera), degrees")


class GripperSettings(_Section):
    max_opening: float = Field(default=0.08, gt=0, le=0.5, description="m")
    finger_depth: float = Field(default=0.04, gt=0, le=0.2, description="m")
    pose_uncertainty: PoseUncertaintySettings = Field(
        default=PoseUncertaintySettings(),
        description="the cell's calibration accuracy: detectors keep this much clearance, openings grow by it "
                    "and poses are ranked by how well they tolerate it")

    def limits(self) -> GripperLimits:
        uncertainty = PoseUncertainty(translation_m=self.pose_uncertainty.translation_m,
                                      rotation_deg=self.pose_uncertainty.rotation_deg)
        return GripperLimits(max_opening=self.max_opening, finger_depth=self.finger_depth, pose_uncertainty=uncertainty)


class FoxgloveSettings(_Section):
    """The Foxglove live view (docs/foxglove.md): a WebSocket server and/or an MCAP file.

    Needs the ``foxglove`` extra (foxglove-sdk) only when enabled."""

    enabled: bool = False
    host: str = Field(default="127.0.0.1", description="address the WebSocket server binds (0.0.0.0: every interface)")
    port: int = Field(default=8765, ge=0, le=65535, description="WebSocket port (0: any free port)")
    serve: bool = Field(default=True, description="serve the WebSocket protocol (false: only write the MCAP file)")
    mcap: Path | None = Field(
        default=None, description="also write every channel to this MCAP file (a name with a time suffix if it exists)"
    )
    mcap_compression: Literal["zstd", "lz4", "none"] = Field(
        default="zstd", description="chunk compression of the MCAP file (zstd compresses on its own threads, lz4 and "
        "none on the processing loop's: see docs/benchmarks.md)"
    )
    base_frame: str = Field(default="base_link", description="frame id of the robot base in the 3-D panel")
    camera_frame: str = Field(default="camera", description="frame id of the camera (optical: x right, y down, z forward)")
    max_cloud_points: int = Field(default=20000, ge=100, le=2_000_000, description="the scene cloud is subsampled to this")

    @model_validator(mode="after")
    def _sdk_installed(self) -> "FoxgloveSettings":
        if self.enabled and importlib.util.find_spec("foxglove") is None:
            raise ValueError(missing_extra_message("foxglove.enabled", "foxglove"))
        return self


DEFAULT_NAME = "grasp_daemon"
NAME_PLACEHOLDER = "{name}"


def _expand_name(data: Any) -> Any:
    """``{name}`` in the keys and the ROS 2 topics becomes the daemon's name (before validation)."""
    if not isinstance(data, dict):
        return data
    name = data.get("name", DEFAULT_NAME)
    if not isinstance(name, str) or not ROS_NAME.fullmatch(name):
        return data  # the name field's own check reports it
    def replaced(value: Any) -> Any:  # strings, also inside nested sections such as ros2_input.tf
        if isinstance(value, str):
            return value.replace(NAME_PLACEHOLDER, name)
        return {field: replaced(item) for field, item in value.items()} if isinstance(value, dict) else value

    expanded = dict(data)
    for section in ("keys", "ros2", "ros2_input"):
        if isinstance(data.get(section), dict):
            expanded[section] = replaced(data[section])
    return expanded


class DaemonConfig(_Section):
    name: str = Field(
        default=DEFAULT_NAME,
        description="this daemon's name (one per camera): its ROS 2 node name, its status entry, and {name} in keys and topics",
    )
    # The daemon listens where the other tools connect by default.
    zenoh: ZenohSettings = ZenohSettings(listen=[DEFAULT_ENDPOINT])
    keys: Keys = Keys()
    background: str = "mog2"
    segmentation: str = "tabletop"
    classifier: str = Field(default="none", description="labels each segment with a class (none: no labels)")
    detector: str = "pca"
    executor: str = "publish"
    params: dict[str, dict[str, dict[str, Any]]] = Field(
        default_factory=dict, description="params.<stage kind>.<plugin name>: that plugin's parameters"
    )
    gripper: GripperSettings = GripperSettings()
    grasp_filter: GraspFilterConfig = GraspFilterConfig()
    ranking: RobustnessSettings = Field(
        default=RobustnessSettings(), description="every detector's poses ranked by robust quality (docs/robustness.md)")
    ros2: Ros2Settings = Ros2Settings()
    foxglove: FoxgloveSettings = FoxgloveSettings()
    input: Literal["native", "ros2", "realsense"] = Field(
        default="native", description="native: frames on keys.frames (docs/protocol.md); ros2: ros2_input's camera topics; "
        "realsense: a RealSense camera or recording read directly (docs/realsense.md)"
    )
    ros2_input: Ros2InputSettings = Ros2InputSettings()
    realsense: RealSenseSettings = Field(default=RealSenseSettings(), description="input: realsense (docs/realsense.md)")
    max_poses: int = Field(default=10, ge=1, le=1000, description="poses published per frame, best first")
    status_period_s: float = Field(default=1.0, gt=0, le=60)
    frame_deadline_s: float = Field(
        default=2.0, gt=0, le=3600, description="a frame longer than this in background..filter is a stage_timeout"
    )
    executor_deadline_s: float = Field(
        default=30.0, gt=0, le=3600, description="an executor call longer than this is a stage_timeout"
    )
    min_valid_depth: float = Field(default=DEFAULT_MIN_VALID_DEPTH, ge=0, le=1)
    depth_filter: DepthFilterSettings = Field(
        default=DepthFilterSettings(), description="depth pre-processing before the background stage "
        "(docs/perception/depth_filter.md); off by default"
    )
    max_frame_pixels: int = Field(
        default=DEFAULT_MAX_FRAME_PIXELS, ge=1, le=8192 * 8192, description="larger frames are refused as bad_frame"
    )

    @model_validator(mode="before")
    @classmethod
    def _names_in_keys(cls, data: Any) -> Any:
        return _expand_name(data)

    @field_validator("name")
    @classmethod
    def _name(cls, value: str) -> str:
        if not ROS_NAME.fullmatch(value):
            raise ValueError(f"{value!r} is not a valid name: letters, digits and _, not starting with a digit "
                             "(it is a ROS node name and part of Zenoh keys)")
        return value

    @model_validator(mode="after")
    def _ros2_camera_placed(self) -> "DaemonConfig":
        if self.input == "ros2" and self.ros2_input.camera_to_base is None and self.ros2_input.tf is None:
            raise ValueError("input: ros2 needs ros2_input.camera_to_base (the camera optical frame in the base frame, 4x4) "
                             "or ros2_input.tf (base_frame, camera_frame: read it from /tf_static)")
        if self.input == "realsense":
            if self.realsense.camera_to_base is None:
                raise ValueError("input: realsense needs realsense.camera_to_base (the camera optical frame in the base "
                                 "frame, 4x4)")
            if importlib.util.find_spec("pyrealsense2") is None:
                raise ValueError(missing_extra_message("input: realsense", "pyrealsense2"))
        return self

    @field_validator("params")
    @classmethod
    def _param_kinds(cls, value: dict[str, Any]) -> dict[str, Any]:
        for kind in value:
            if kind not in STAGE_KINDS:
                raise ValueError(f"unknown stage kind {kind!r} (kinds: {', '.join(STAGE_KINDS)})")
        return value

    def stage_name(self, kind: str) -> str:
        return getattr(self, kind)


class ConfigError(Exception):
    """Every problem of one config, each naming the file, the field and the problem."""

    def __init__(self, source: str, problems: list[tuple[str, str]]):
        self.source = source
        self.problems = problems
        super().__init__("\n".join(f"{source}: {field}: {problem}" for field, problem in problems))


@dataclass(frozen=True)
class ResolvedConfig:
    """A config whose stage names exist and whose stage params are validated."""

    config: DaemonConfig
    stage_params: dict[str, StageParams]  # kind -> validated params of the selected plugin
    stages: dict[str, RegisteredStage]  # kind -> selected stage
    source: str


def _pydantic_problems(error: ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    problems = []
    for item in error.errors():
        field = ".".join(str(part) for part in (prefix, *item["loc"]) if part != "") or "(top level)"
        message = "unknown field (misspelt?)" if item["type"] == "extra_forbidden" else item["msg"]
        if item["type"] not in ("extra_forbidden", "missing") and "input" in item:
            message += f" (got {item['input']!r})"
        problems.append((field, message))
    return problems


def _read_yaml(path: str | Path) -> Any:
    source = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(source, [("(file)", f"cannot read: {exc.strerror}")]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "(file)"
        raise ConfigError(source, [(where, f"not valid YAML: {getattr(exc, 'problem', exc)}")]) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(source, [("(top level)", f"must be a mapping, got {type(data).__name__}")])
    return data


# Sections a config file must write out in full: they bound where the arm may go and who may
# talk to the daemon, so a missing one must not quietly become a built-in default
# (`: > config.yaml; systemctl reload` would otherwise widen the workspace).
REQUIRED_IN_FILE: dict[str, tuple[str, ...]] = {
    "zenoh": ("mode", "listen", "connect"),
    "keys": tuple(Keys.model_fields),
    "gripper": ("max_opening", "finger_depth"),  # pose_uncertainty defaults to an exactly known calibration
    "grasp_filter": tuple(GraspFilterConfig.model_fields),
}


def missing_settings(data: dict[str, Any]) -> list[tuple[str, str]]:
    """The required sections and settings the file leaves out, one problem each."""
    problems = []
    for section, fields in REQUIRED_IN_FILE.items():
        if section not in data:
            problems.append((section, f"missing section (must be written out: {', '.join(fields)}; see config/default.yaml)"))
        elif isinstance(data[section], dict):
            problems.extend((f"{section}.{name}", "missing (must be written out, no built-in default)")
                            for name in fields if name not in data[section])
    return problems


def _validate(data: dict[str, Any]) -> tuple[DaemonConfig | None, list[tuple[str, str]]]:
    problems = missing_settings(data)
    try:
        config = DaemonConfig.model_validate(data)
    except ValidationError as exc:
        return None, problems + _pydantic_problems(exc)
    return (None if problems else config), problems


def load_config(path: str | Path) -> DaemonConfig:
    """The config file's daemon settings, without checking stage names against the plugins."""
    config, problems = _validate(_read_yaml(path))
    if problems:
        raise ConfigError(str(path), problems)
    return config


def _check_stages(
    stage_names: dict[str, Any], params: Any, registry: dict[tuple[str, str], RegisteredStage]
) -> tuple[list[tuple[str, str]], dict[str, RegisteredStage], dict[str, StageParams]]:
    """Problems with the stage selection and params, the selected stages and their validated params."""
    problems: list[tuple[str, str]] = []
    stages: dict[str, RegisteredStage] = {}
    stage_params: dict[str, StageParams] = {}

    def installed(kind: str) -> str:
        return ", ".join(sorted(n for k, n in registry if k == kind)) or "none"

    for kind, name in stage_names.items():
        if not isinstance(name, str):
            continue  # already reported by the model
        if (kind, name) in registry:
            stages[kind] = registry[(kind, name)]
        else:
            problems.append((kind, f"unknown {kind} plugin {name!r} (installed: {installed(kind)}){unavailable_hint(name)}"))
    for kind, by_name in (params if isinstance(params, dict) else {}).items():
        for name, values in (by_name if isinstance(by_name, dict) else {}).items():
            if (kind, name) not in registry:
                if kind in STAGE_KINDS:
                    problems.append((f"params.{kind}.{name}",
                                     f"no {kind} plugin named {name!r} (installed: {installed(kind)}){unavailable_hint(name)}"))
                continue
            try:
                validated = registry[(kind, name)].spec.params.model_validate(values or {})
            except ValidationError as exc:
                problems.extend(_pydantic_problems(exc, f"params.{kind}.{name}"))
                continue
            if name == stage_names.get(kind):
                stage_params[kind] = validated
    for kind, stage in stages.items():
        if kind not in stage_params and not any(field.startswith(f"params.{kind}.{stage.spec.name}") for field, _ in problems):
            try:
                stage_params[kind] = stage.spec.params()
            except ValidationError as exc:
                problems.extend(_pydantic_problems(exc, f"params.{kind}.{stage.spec.name}"))
    return problems, stages, stage_params


def resolve(config: DaemonConfig, registry: dict[tuple[str, str], RegisteredStage], source: str) -> ResolvedConfig:
    """Check a parsed config's stage names against the installed plugins and validate their params."""
    problems, stages, stage_params = _check_stages(
        {kind: config.stage_name(kind) for kind in STAGE_KINDS}, config.params, registry
    )
    if objection := check_zenoh_settings(config.zenoh):
        problems.append(("zenoh", f"refused by Zenoh: {objection}"))
    if problems:
        raise ConfigError(source, problems)
    return ResolvedConfig(config=config, stage_params=stage_params, stages=stages, source=source)


def load_and_resolve(path: str | Path, registry: dict[tuple[str, str], RegisteredStage]) -> ResolvedConfig:
    """Load and fully check a config file, reporting every problem at once."""
    data = _read_yaml(path)
    config, problems = _validate(data)
    if problems:
        defaults = DaemonConfig.model_fields
        names = {kind: data.get(kind, defaults[kind].default) for kind in STAGE_KINDS}
        raise ConfigError(str(path), problems + _check_stages(names, data.get("params"), registry)[0])
    return resolve(config, registry, str(path))
