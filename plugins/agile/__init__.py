"""Detector ``agile``: Antipodal Grasp Identification and Learning (seed 003 §4.1), one module per idea:

- ``preprocess``: voxelized, cropped scene cloud and the samples on the objects;
- ``darboux``: the local frame (normal, curvature axis) at each sample;
- ``hands``: collision-free hand placements against the whole scene and the table plane;
- ``antipodal``: the friction-cone test on the closing region;
- ``handles``: clustering of parallel hands along one axis;
- ``score``: the documented score formula;
- ``detector``: the stage that ties them together.
"""

from __future__ import annotations

from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.stages import StageSpec

from .detector import AgileDetector
from .params import AgileParams


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [
        StageSpec(
            kind="detector",
            name="agile",
            params=AgileParams,
            factory=AgileDetector,
            summary="AGILE: collision-free antipodal hands at Darboux frames, from any side, scored and one per handle",
        )
    ]


@hookimpl
def grasp_daemon_register_commands(cli) -> None:
    from .train import register

    register(cli)
