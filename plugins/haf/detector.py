"""Detector ``haf``: Height Accumulated Features (Fischinger, Weiss, Vincze, IJRR 2015).

Per segment and approach direction a height grid, per closing rotation a
classifier over HAF features at every cell of the object, the neighbourhood
score, and the best few centres become poses (``search.py`` has the details).
All segments' candidates go through the classifier in one call.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field

from grasp_daemon.stages import Detector, StageParams
from grasp_daemon.types import DetectionInput, GraspPose
from grasp_daemon_plugins.haf.grid import grid_cloud, tilted_approaches
from grasp_daemon_plugins.haf.model import DEFAULT_MODEL, HafModel, load_model
from grasp_daemon_plugins.haf.search import MAX_SCORE, NEGATIVE_OFFSET, SearchParams, SegmentSearch

MIN_SEGMENT_POINTS = 20
GEOMETRY_TRIES = 60  # candidates per segment looked at for poses at most (most are near-duplicates)


class HafParams(StageParams):
    model: str | None = Field(default=None, description="model .npz (its .json beside it); default: the shipped one")
    tilt_deg: float = Field(default=20.0, ge=0, le=60, description="tilt of the extra approach directions from vertical")
    tilted_approaches: int = Field(default=0, ge=0, le=12, description="extra approaches around the vertical, each its own grid")
    rolls: int = Field(default=12, ge=1, le=36, description="closing rotations in 0..180 deg")
    grid_size: int = Field(default=56, ge=20, le=120, description="cells per grid side")
    cell: float = Field(default=0.01, gt=0.002, le=0.05, description="grid cell, m")
    poses_per_segment: int = Field(default=3, ge=1, le=20)
    min_score: float | None = Field(
        default=None, description="drop poses scoring below this (positives score 0..1); none keeps each segment's best"
    )
    table_clearance: float = Field(default=0.01, ge=0, description="fingertips at least this far above the table, m")
    width_margin: float = Field(default=0.01, ge=0, description="added to the local extent for the opening, m")
    unknown_fill_radius: int = Field(default=3, ge=0, le=10, description="cells an unseen cell looks for its height")


class HafDetector(Detector):
    name = "haf"

    def __init__(self, params: HafParams, model: HafModel | None = None):
        self.params = params
        self.model = model or load_model(Path(params.model) if params.model else DEFAULT_MODEL)
        self.approaches = tilted_approaches(params.tilt_deg, params.tilted_approaches)
        self.search_params = SearchParams(cell=params.cell, grid_size=params.grid_size, rolls=params.rolls,
                                          unknown_fill_radius=params.unknown_fill_radius,
                                          table_clearance=params.table_clearance, width_margin=params.width_margin)

    def detect(self, inputs: DetectionInput) -> list[GraspPose]:
        segmentation = inputs.segmentation
        surroundings = grid_cloud(segmentation, self.params.cell)
        searches = [
            SegmentSearch(segment, surroundings, segmentation.table, self.approaches, self.search_params)
            for segment in inputs.segments if len(segment.points) >= MIN_SEGMENT_POINTS
        ]
        found = [search.candidates(inputs.gripper) for search in searches]
        if not any(len(c) for c in found):
            return []
        decision = self.model.decision(np.concatenate([c.heights for c in found]), np.concatenate([c.unknown for c in found]))
        poses: list[GraspPose] = []
        start = 0
        for search, candidates in zip(searches, found):
            own = decision[start: start + len(candidates)]
            start += len(candidates)
            if len(candidates):
                poses += self._best_poses(search, candidates, own, inputs)
        return sorted(poses, key=lambda pose: pose.score, reverse=True)

    def _best_poses(self, search: SegmentSearch, candidates, decision: np.ndarray, inputs: DetectionInput) -> list[GraspPose]:
        scores = search.scores(candidates, decision)
        order = np.lexsort((-decision, -scores))  # score first, the classifier's margin breaks ties
        chosen: list[GraspPose] = []
        picked: list[tuple[int, int, np.ndarray]] = []
        rolls = self.params.rolls
        for index in order[:GEOMETRY_TRIES]:
            score = float(scores[index])
            normalised = (score if score > -MAX_SCORE else score + NEGATIVE_OFFSET - MAX_SCORE) / MAX_SCORE
            if self.params.min_score is not None and normalised < self.params.min_score:
                break
            a, k = int(candidates.approach[index]), int(candidates.roll[index])
            geometry = search.geometry(candidates, index)
            if any(a == pa and min(abs(k - pk), rolls - abs(k - pk)) <= 1 and np.linalg.norm(geometry.position - pp) < 0.015
                   for pa, pk, pp in picked):
                continue  # a near-duplicate of a better pose
            picked.append((a, k, geometry.position))
            chosen.append(GraspPose.from_axes(
                geometry.position, geometry.approach, geometry.closing_axis,
                width=geometry.width, score=normalised, detector=self.name,
                frame_id=inputs.frame.header.frame_id, stamp_ns=inputs.frame.header.stamp_ns,
                segment_id=search.segment.segment_id,
                extras={"integrated_score": score, "svm_decision": float(decision[index]), "approach_index": a,
                        "roll_deg": 180.0 * k / rolls, "cell": [int(candidates.row[index]), int(candidates.column[index])]},
            ))
            if len(chosen) >= self.params.poses_per_segment:
                break
        return chosen
