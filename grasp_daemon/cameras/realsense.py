"""Frames straight from an Intel RealSense camera, or a recording of one (``input: realsense``).

A reader thread runs the SDK (pyrealsense2, the ``realsense`` extra): it starts a
``rs.pipeline`` on the configured device (or plays a ``.bag``/``.db3`` recording), applies the
SDK's own post-processing filters to depth, aligns depth to colour (or colour to depth), and hands
each frame to ``deliver`` as a :class:`RealSenseFrame`; the pipeline thread turns that into the
project's :class:`~grasp_daemon.types.Frame` (:meth:`RealSenseFrame.to_frame`), so it meets the
same depth rules as every other frame.

A camera that is missing, unplugged or silent, and a recording that cannot be opened, is one
``report`` (one log line, one ``input_unavailable`` error) naming the serial or the file and the
problem; the thread then retries every ``retry_period_s`` without reporting again until frames have
flowed (``problem`` holds the latest reason meanwhile), and logs once when they do.

pyrealsense2 is imported here only, when the reader starts: the core imports without it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from grasp_daemon.protocol import FrameError, describe_validation, frame_from_images
from grasp_daemon.types import Frame, FrameHeader, Intrinsics, check_camera_to_base

log = logging.getLogger("grasp_daemon.realsense")

SILENT_S = 2.0  # a started camera silent this long is treated as lost (and reopened)
POLL_MS = 200  # the reader waits for frames this long at a time, so that close() is quick


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StreamMode(_Settings):
    width: int = Field(default=848, ge=1, le=8192)
    height: int = Field(default=480, ge=1, le=8192)
    fps: int = Field(default=30, ge=1, le=300)


class ColorMode(StreamMode):
    format: Literal["rgb8", "bgr8"] = Field(default="rgb8", description="the colour stream's format (both become RGB)")


class PlaybackSettings(_Settings):
    file: Path = Field(description="a .bag (RealSense Viewer, rs-record) or .db3 recording to play instead of a device")
    repeat: bool = Field(default=False, description="start again at the end of the file")
    real_time: bool = Field(
        default=True,
        description="play at the recorded rate (frames the pipeline is too slow for are dropped, as from a camera); "
        "false: the next frame is read only once the pipeline has taken the last one (every frame processed)",
    )


class DecimationSettings(_Settings):
    magnitude: int = Field(default=2, ge=1, le=8, description="rs.decimation_filter filter_magnitude")


class SpatialSettings(_Settings):
    magnitude: int = Field(default=2, ge=1, le=5, description="filter_magnitude (iterations)")
    smooth_alpha: float = Field(default=0.5, ge=0.25, le=1.0, description="filter_smooth_alpha")
    smooth_delta: float = Field(default=20, ge=1, le=50, description="filter_smooth_delta")
    holes_fill: int = Field(default=0, ge=0, le=5, description="holes_fill (0 none ... 5 unlimited)")


class TemporalSettings(_Settings):
    smooth_alpha: float = Field(default=0.4, ge=0.0, le=1.0, description="filter_smooth_alpha")
    smooth_delta: float = Field(default=20, ge=1, le=100, description="filter_smooth_delta")
    persistence: int = Field(default=3, ge=0, le=8, description="holes_fill: the persistence mode, 0 off ... 8 always")


class HoleFillingSettings(_Settings):
    mode: int = Field(default=1, ge=0, le=2,
                      description="holes_fill: 0 fill from left, 1 farthest from around, 2 nearest from around")


class PostProcessingSettings(_Settings):
    """The SDK's depth filters, applied in the SDK's recommended order before alignment
    (decimation, then spatial and temporal in the disparity domain, then hole filling); each is off
    unless given."""

    decimation: DecimationSettings | None = None
    spatial: SpatialSettings | None = None
    temporal: TemporalSettings | None = None
    hole_filling: HoleFillingSettings | None = None


class RealSenseSettings(_Settings):
    serial: str | None = Field(default=None, description="the camera's serial number (null: the first device found)")
    depth_mode: StreamMode = StreamMode()
    color_mode: ColorMode = ColorMode()
    align_to_color: bool = Field(
        default=True,
        description="true: depth aligned to colour (frames in the colour camera's intrinsics); false: colour aligned to depth",
    )
    playback: PlaybackSettings | None = Field(default=None, description="play a recording instead of a device")
    post_processing: PostProcessingSettings = PostProcessingSettings()
    camera_to_base: list[list[float]] | None = Field(
        default=None,
        description="4x4 row-major transform of the camera optical frame (of the stream frames are aligned to) "
        "into the base frame (required with input: realsense)",
    )
    background_frames: int = Field(default=0, ge=0, le=10000,
                                   description="the first N frames show the empty workspace (teach the background model)")
    retry_period_s: float = Field(default=2.0, gt=0, le=600,
                                  description="how often a missing camera or recording is tried again")

    @field_validator("camera_to_base")
    @classmethod
    def _transform(cls, value: list[list[float]] | None) -> list[list[float]] | None:
        return None if value is None else check_camera_to_base(value)

    @field_validator("serial", mode="before")
    @classmethod
    def _serial_digits(cls, value: Any) -> Any:
        """YAML reads an unquoted serial as a number; it means the same digits."""
        return str(value) if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else value

    @model_validator(mode="after")
    def _device_or_file(self) -> "RealSenseSettings":
        if self.playback is not None and self.serial is not None:
            raise ValueError("give serial (a device) or playback (a file), not both")
        return self

    @property
    def source(self) -> str:
        """What the log lines name: the file, the serial, or the first device."""
        if self.playback is not None:
            return f"RealSense recording {self.playback.file}"
        return f"RealSense camera {self.serial}" if self.serial else "RealSense camera (first device found)"


@dataclass(frozen=True, eq=False)
class RealSenseFrame:
    """One aligned colour + depth pair as the SDK gave it (copied out of its buffers)."""

    color: np.ndarray  # (H, W, 3) uint8, RGB
    depth: np.ndarray  # (H, W) uint16, depth units
    depth_scale: float  # metres per depth unit
    intrinsics: tuple[float, float, float, float]  # fx, fy, cx, cy of the stream both are aligned to
    stamp_ns: int
    camera_to_base: list[list[float]]
    background: bool = False
    source: str = "RealSense"

    def to_frame(self, frame_id: int, min_valid_depth: float, max_frame_pixels: int) -> Frame:
        height, width = self.depth.shape
        if width * height > max_frame_pixels:
            raise FrameError(f"{self.source}: {width}x{height} pixels exceed max_frame_pixels {max_frame_pixels}", frame_id)
        if self.color.shape[:2] != (height, width):
            raise FrameError(f"{self.source}: colour is {self.color.shape[1]}x{self.color.shape[0]}, depth "
                             f"{width}x{height} after alignment", frame_id)
        fx, fy, cx, cy = self.intrinsics
        try:
            header = FrameHeader(frame_id=frame_id, stamp_ns=max(0, self.stamp_ns), width=width, height=height,
                                 color_encoding="rgb8", depth_encoding="32FC1",
                                 intrinsics=Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy),
                                 camera_to_base=self.camera_to_base, background=self.background)
        except ValidationError as exc:
            raise FrameError(f"{self.source}: {describe_validation(exc)} (intrinsics {self.intrinsics})", frame_id) from None
        depth_m = self.depth.astype(np.float32) * np.float32(self.depth_scale)  # 0 stays 0: no measurement
        return frame_from_images(header, self.color, depth_m, min_valid_depth)


class SourceUnavailable(Exception):
    """The camera or the recording cannot give frames now (the message names it and why)."""


class RealSenseInput:
    """Reads frames on its own thread until :meth:`close`; hands each to ``deliver``.

    ``report(message)`` is called once per outage; ``wait_taken(timeout)`` (playback with
    ``real_time: false``) blocks until the pipeline took the last delivered frame."""

    def __init__(self, settings: RealSenseSettings, deliver: Callable[[RealSenseFrame], None],
                 report: Callable[[str], None], wait_taken: Callable[[float], bool] | None = None):
        if settings.camera_to_base is None:
            raise ValueError("input: realsense needs realsense.camera_to_base")
        self.settings = settings
        self._deliver = deliver
        self._report = report
        self._wait_taken = wait_taken
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.problem: str | None = None  # the current one, reported once; None while frames flow
        self.frames = 0  # delivered so far (background_frames counts these)
        self.opened = 0  # successful starts (a retry that worked adds one)
        self.finished = False  # a recording without repeat has been played to its end

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="realsense", daemon=True)
        self._thread.start()

    def close(self, timeout: float = 0.5) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    # --- the reader thread -----------------------------------------------------------------

    def _run(self) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError as exc:  # config validation checks this first; a broken install lands here
            self._problem(f"{self.settings.source}: pyrealsense2 cannot be imported ({exc})")
            return
        while not self._stop.is_set():
            try:
                self._stream(rs)
            except SourceUnavailable as exc:
                self._problem(str(exc))
            except Exception as exc:  # the SDK raises RuntimeError for nearly everything; outlive anything
                self._problem(f"{self.settings.source}: {type(exc).__name__}: {exc}")
            if self.finished:
                return
            self._stop.wait(self.settings.retry_period_s)

    def _problem(self, message: str) -> None:
        """One report per outage (the status shows the latest problem while it lasts)."""
        reported, self.problem = self.problem is not None, message
        if not reported:
            self._report(f"{message}; retrying every {self.settings.retry_period_s:g} s")

    def _recovered(self) -> None:
        if self.problem is not None:
            log.info("%s: frames again", self.settings.source)
            self.problem = None

    def _stream(self, rs: Any) -> None:
        s = self.settings
        pipeline = rs.pipeline()
        profile = self._start(rs, pipeline)
        try:
            device = profile.get_device()
            playback = device.as_playback() if s.playback is not None else None
            if playback is not None:
                playback.set_real_time(s.playback.real_time)
            depth_scale = device.first_depth_sensor().get_depth_scale()
            filters = depth_filters(rs, s.post_processing)
            align = rs.align(rs.stream.color if s.align_to_color else rs.stream.depth)
            self.opened += 1
            log.info("%s: streaming (depth scale %.6g m)", s.source, depth_scale)
            last_frame = time.monotonic()
            while not self._stop.is_set():
                ok, frames = pipeline.try_wait_for_frames(POLL_MS)
                if not ok:
                    if playback is not None and playback.current_status() == rs.playback_status.stopped:
                        log.info("%s: played to its end after %d frames", s.source, self.frames)
                        self.finished = True
                        return
                    if time.monotonic() - last_frame > SILENT_S:
                        raise SourceUnavailable(f"{s.source}: no frames for {SILENT_S:g} s "
                                                "(unplugged, or the USB link dropped)")
                    continue
                last_frame = time.monotonic()
                frame = self._convert(rs, frames, filters, align, depth_scale)
                if frame is None:
                    continue
                self._recovered()
                self._deliver(frame)
                self.frames += 1
                if playback is not None and not s.playback.real_time and self._wait_taken is not None:
                    while not self._stop.is_set() and not self._wait_taken(0.2):
                        pass
                    last_frame = time.monotonic()  # waiting for the pipeline is not the camera's silence
        finally:
            try:
                pipeline.stop()
            except RuntimeError:
                pass  # never started, or already stopped by the SDK

    def _start(self, rs: Any, pipeline: Any) -> Any:
        s = self.settings
        config = rs.config()
        if s.playback is not None:
            path = s.playback.file
            if not path.is_file():
                raise SourceUnavailable(f"{s.source}: no such file")
            config.enable_device_from_file(str(path), repeat_playback=s.playback.repeat)
            # a recording has the streams it has: take them as recorded
        else:
            # Asked first: pipeline.start() waits 15 s for a missing device, holding Python's GIL throughout.
            serials = [device.get_info(rs.camera_info.serial_number) for device in rs.context().query_devices()]
            if not serials:
                raise SourceUnavailable(f"{s.source}: no RealSense device connected (check the USB cable and the udev rules)")
            if s.serial is not None:
                if s.serial not in serials:
                    raise SourceUnavailable(f"{s.source}: no device with this serial is connected (connected: "
                                            f"{', '.join(serials)}; rs-enumerate-devices lists them)")
                config.enable_device(s.serial)
            d, c = s.depth_mode, s.color_mode
            config.enable_stream(rs.stream.depth, d.width, d.height, rs.format.z16, d.fps)
            config.enable_stream(rs.stream.color, c.width, c.height, getattr(rs.format, c.format), c.fps)
        try:
            return pipeline.start(config)
        except RuntimeError as exc:
            raise SourceUnavailable(f"{s.source}: {_sdk_problem(str(exc), s)}") from None

    def _convert(self, rs: Any, frames: Any, filters: list, align: Any, depth_scale: float) -> RealSenseFrame | None:
        s = self.settings
        if not frames.get_depth_frame() or not frames.get_color_frame():
            return None
        for sdk_filter in filters:  # on depth, before alignment, as the SDK recommends (colour passes through)
            frames = sdk_filter.process(frames).as_frameset()
        aligned = align.process(frames)
        depth, color = aligned.get_depth_frame(), aligned.get_color_frame()
        if not depth or not color:
            return None
        target = color if s.align_to_color else depth
        intr = target.profile.as_video_stream_profile().intrinsics
        color_pixels = np.asanyarray(color.get_data())
        if color.profile.format() == rs.format.bgr8:
            color_pixels = color_pixels[:, :, ::-1]
        elif color.profile.format() != rs.format.rgb8:
            raise SourceUnavailable(f"{s.source}: colour stream format {color.profile.format()} "
                                    "is not supported (record rgb8 or bgr8)")
        return RealSenseFrame(
            color=np.array(color_pixels, dtype=np.uint8), depth=np.array(np.asanyarray(depth.get_data()), dtype=np.uint16),
            depth_scale=float(depth_scale), intrinsics=(intr.fx, intr.fy, intr.ppx, intr.ppy),
            stamp_ns=_stamp_ns(color), camera_to_base=s.camera_to_base,
            background=self.frames < s.background_frames, source=s.source,
        )


def depth_filters(rs: Any, settings: PostProcessingSettings) -> list:
    """The SDK's filter objects for the configured post-processing, in the SDK's recommended order."""
    chain: list = []
    if (dec := settings.decimation) is not None:
        block = rs.decimation_filter()
        block.set_option(rs.option.filter_magnitude, dec.magnitude)
        chain.append(block)
    smoothing = []
    if (spatial := settings.spatial) is not None:
        block = rs.spatial_filter()
        block.set_option(rs.option.filter_magnitude, spatial.magnitude)
        block.set_option(rs.option.filter_smooth_alpha, spatial.smooth_alpha)
        block.set_option(rs.option.filter_smooth_delta, spatial.smooth_delta)
        block.set_option(rs.option.holes_fill, spatial.holes_fill)
        smoothing.append(block)
    if (temporal := settings.temporal) is not None:
        block = rs.temporal_filter()
        block.set_option(rs.option.filter_smooth_alpha, temporal.smooth_alpha)
        block.set_option(rs.option.filter_smooth_delta, temporal.smooth_delta)
        block.set_option(rs.option.holes_fill, temporal.persistence)
        smoothing.append(block)
    if smoothing:  # both work on disparity, as in the RealSense Viewer
        chain += [rs.disparity_transform(True), *smoothing, rs.disparity_transform(False)]
    if (holes := settings.hole_filling) is not None:
        block = rs.hole_filling_filter()
        block.set_option(rs.option.holes_fill, holes.mode)
        chain.append(block)
    return chain


def _stamp_ns(frame: Any) -> int:
    """The frame's time in ns since the epoch when the SDK's clock is the system's, else now."""
    stamp_ms = frame.get_timestamp()
    if stamp_ms > 1e12:  # global or system time: ms since the epoch
        return int(stamp_ms * 1e6)
    return time.time_ns()


def _sdk_problem(message: str, settings: RealSenseSettings) -> str:
    """The SDK's error, shortened to its reason and said in our words where it is a known one."""
    reason = message.split("Reason: ", 1)[-1].strip()
    if "No device connected" in message:
        if settings.serial:
            return "no device with this serial is connected (check the cable, the udev rules and rs-enumerate-devices)"
        return "no RealSense device connected (check the USB cable and the udev rules)"
    if "Couldn't resolve requests" in message or "Failed to resolve" in message:
        if settings.playback is not None:
            return f"not a readable RealSense recording ({reason})"
        return f"the camera does not offer the configured depth_mode/color_mode ({reason})"
    return reason
