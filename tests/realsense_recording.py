"""RealSense recordings without a camera: frames of tests/synthetic.py fed through the SDK's
``rs.software_device`` and written by ``rs.recorder``, as the librealsense software-device
examples do.  pyrealsense2 2.59 records ROS 2 bags (``.db3``); the daemon plays them like a
RealSense Viewer ``.bag``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pyrealsense2 as rs

from grasp_daemon.types import Frame

SERIAL = "000000000042"


def _intrinsics(frame: Frame) -> "rs.intrinsics":
    k = frame.header.intrinsics
    intrinsics = rs.intrinsics()
    intrinsics.width, intrinsics.height = frame.header.width, frame.header.height
    intrinsics.fx, intrinsics.fy, intrinsics.ppx, intrinsics.ppy = k.fx, k.fy, k.cx, k.cy
    intrinsics.model = rs.distortion.none
    intrinsics.coeffs = [0.0] * 5
    return intrinsics


def record(path: Path, frames: list[Frame], depth_units: float = 0.0001, period_s: float = 1 / 30) -> Path:
    """Write ``frames`` (same size and intrinsics) to ``path`` as one depth (z16 in ``depth_units``
    metres) and one rgb8 colour stream, registered (identity extrinsics), stamped in system time."""
    first = frames[0]
    width, height = first.header.width, first.header.height
    device = rs.software_device()
    device.register_info(rs.camera_info.name, "synthetic D435")
    device.register_info(rs.camera_info.serial_number, SERIAL)
    depth_sensor, color_sensor = device.add_sensor("Stereo Module"), device.add_sensor("RGB Camera")
    depth_sensor.add_read_only_option(rs.option.depth_units, depth_units)
    streams = {}
    for name, sensor, kind, fmt, bpp, uid in (("depth", depth_sensor, rs.stream.depth, rs.format.z16, 2, 0),
                                               ("color", color_sensor, rs.stream.color, rs.format.rgb8, 3, 1)):
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid = kind, 0, uid
        stream.width, stream.height, stream.fps, stream.bpp, stream.fmt = width, height, 30, bpp, fmt
        stream.intrinsics = _intrinsics(first)
        streams[name] = sensor.add_video_stream(stream, True)
    identity = rs.extrinsics()
    identity.rotation, identity.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    streams["depth"].register_extrinsics_to(streams["color"], identity)
    recorder = rs.recorder(str(path), device)
    for sensor, name in ((depth_sensor, "depth"), (color_sensor, "color")):
        sensor.open(streams[name])
        sensor.start(lambda frame: None)
    for number, frame in enumerate(frames):
        depth = np.round(frame.depth / depth_units).astype(np.uint16)
        stamp_ms = frame.header.stamp_ns / 1e6
        for sensor, name, pixels, bpp in ((depth_sensor, "depth", depth, 2), (color_sensor, "color", frame.color, 3)):
            software_frame = rs.software_video_frame()
            software_frame.pixels = np.ascontiguousarray(pixels)
            software_frame.stride, software_frame.bpp = width * bpp, bpp
            software_frame.timestamp, software_frame.domain = stamp_ms, rs.timestamp_domain.global_time
            software_frame.frame_number = number
            software_frame.profile = streams[name].as_video_stream_profile()
            sensor.on_video_frame(software_frame)
        time.sleep(period_s)
    for sensor in (depth_sensor, color_sensor):
        sensor.stop()
        sensor.close()
    del recorder  # the file is complete once the recorder is gone
    return path
