"""Depth sensor models for the simulated camera: ``TabletopScene.render(sensor_spec("stereo"))``.

``ideal`` is PyBullet's exact depth; ``kinect`` a structured-light sensor (Nguyen et al. 2012);
``stereo`` an active stereo pair matched with OpenCV's SGBM (RealSense D435-like).  docs/sensors.md
gives every number and where it comes from.
"""

from __future__ import annotations

import numpy as np

from grasp_daemon.sim.sensors.base import Optics, RenderView, SensorSpec
from grasp_daemon.sim.sensors.ideal import IdealSpec
from grasp_daemon.sim.sensors.kinect import KinectSpec
from grasp_daemon.sim.sensors.stereo import StereoSpec

SENSORS: dict[str, SensorSpec] = {"ideal": IdealSpec(), "kinect": KinectSpec(), "stereo": StereoSpec()}
DEFAULT_SENSOR = "ideal"
# The scene seed's stream for sensor noise (0 places objects, 1 picks them, 2 samples dataset grasps, 3 the cell error).
_NOISE_STREAM = 4


def sensor_spec(name: str) -> SensorSpec:
    """The default spec of a sensor model by name."""
    try:
        return SENSORS[name]
    except KeyError:
        raise ValueError(f"unknown sensor {name!r}; choose one of {', '.join(SENSORS)}") from None


def command_sensor(name: str, width: int, height: int) -> SensorSpec | None:
    """The sensor a command's frames go through (``--sensor NAME``) at its ``--width`` x ``--height``.

    None for ``ideal``: the scene's own render, exactly as without the option.  A sensor with optics
    of its own (stereo) keeps its field of view at the command's resolution."""
    sensor = sensor_spec(name)
    if name == DEFAULT_SENSOR:
        return None
    if sensor.optics is None:
        return sensor
    return sensor.model_copy(update={"optics": sensor.optics.model_copy(update={"width": width, "height": height})})


def frame_rng(scene_seed: int, frame_index: int) -> np.random.Generator:
    """The sensor noise of one frame of a scene: the same seed and frame give the same frame."""
    return np.random.default_rng([scene_seed, _NOISE_STREAM, frame_index])


__all__ = ["DEFAULT_SENSOR", "command_sensor", "frame_rng", "SENSORS", "IdealSpec", "KinectSpec", "Optics", "RenderView", "SensorSpec", "StereoSpec", "sensor_spec"]
