"""A detector that keeps the depth of every frame it is given (``benchmark --plugin frame_plugins
--detector depth_keeper --workers 1``, in the tests): ``DEPTHS`` is what the daemon saw."""

from __future__ import annotations

import numpy as np

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import StageSpec
from grasp_daemon.types import DetectionInput, GraspPose
from grasp_daemon_plugins.detector_pca import PcaDetector, PcaParams

DEPTHS: list[np.ndarray] = []  # every frame's depth as decoded (metres, 0 = missing), in order


class DepthKeeper(PcaDetector):
    name = "depth_keeper"

    def detect(self, inputs: DetectionInput) -> list[GraspPose]:
        DEPTHS.append(inputs.frame.depth.copy())
        return super().detect(inputs)


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [StageSpec(kind="detector", name="depth_keeper", params=PcaParams, factory=DepthKeeper,
                      summary="pca, keeping the depth of every frame")]
