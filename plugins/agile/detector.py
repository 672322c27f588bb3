"""Detector ``agile``: AGILE (ten Pas and Platt, ISRR 2015; seed 003 §4.1) with a score.

Samples on the objects, a Darboux frame at each, hands rotated about the curvature
axis and slid across the closing direction, kept when neither finger nor the palm hits
any point of the scene (or the table plane) on the way in and the closing region holds
points, of the sample's own object only (a hand round two neighbours lifts either); then
the antipodal support, handles, a score, and one hand per handle.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from grasp_daemon.types import DetectionInput, GraspPose
from grasp_daemon.stages import Detector

from .antipodal import antipodal_counts, is_antipodal
from .classifier import load_classifier
from .darboux import local_frames
from .features import hand_features
from .hands import Hand, HandLayout, hands_at_sample
from .handles import handle_members, one_per_handle
from .params import AgileParams
from .preprocess import prepare
from .score import antipodal_support, hand_scores
from .sweep import sweep_is_free
from .top import top_frames


class AgileDetector(Detector):
    name = "agile"

    def __init__(self, params: AgileParams):
        self.params = params
        self.classifier = None if params.model is None else load_classifier(params.model)

    def hands(self, inputs: DetectionInput) -> list[Hand]:
        """Every collision-free hand hypothesis of the frame."""
        return self._search(inputs)[0]

    def _search(self, inputs: DetectionInput) -> tuple[list[Hand], np.ndarray]:
        """The hands and the collision cloud they were checked against."""
        params = self.params
        camera = inputs.frame.camera_to_base[:3, 3]
        # Seeded by the frame id: the same frame gives the same grasps.
        rng = np.random.default_rng(inputs.frame.header.frame_id)
        cloud = prepare(
            inputs.segmentation, params.voxel_size, params.search_radius, params.num_samples, rng, params.wall_spacing
        )
        if len(cloud.samples) == 0:
            return [], cloud.points
        tree = cKDTree(cloud.points)
        frames = local_frames(cloud.samples, tree, cloud.normals, params.frame_radius, camera)
        samples = cloud.samples
        is_top = np.zeros(len(samples), dtype=bool)
        if params.top_normal_deg > 0:
            segment_points = {s.segment_id: s.points for s in inputs.segmentation.segments if len(s.points)}
            samples, frames, is_top = top_frames(samples, frames, cloud.sample_segments, segment_points,
                                                 params.top_normal_deg)
        hands: list[Hand] = []
        layout = HandLayout.of(params, inputs.gripper.max_opening)
        # Unsorted lists sorted in numpy: the same neighbours in the same order, faster.
        neighbourhoods = tree.query_ball_point(samples, params.search_radius, return_sorted=False)
        for index, sample in enumerate(samples):
            if not frames.valid[index]:
                continue
            near = np.sort(np.asarray(neighbourhoods[index], dtype=np.int64))
            hands += hands_at_sample(
                sample,
                (frames.normals[index], frames.axes[index], frames.binormals[index]),
                cloud.points[near],
                cloud.normals[near],
                cloud.owners[near],
                inputs.segmentation.table,
                camera,
                layout,
                params,
                int(cloud.sample_segments[index]),
                bool(is_top[index]),
            )
        return hands, cloud.points

    def features(self, hands: list[Hand], counts: np.ndarray, handle_sizes: np.ndarray, opening: float) -> np.ndarray:
        return np.array([
            hand_features(hand, tuple(counts[i]), int(handle_sizes[i]), opening, self.params.hand_depth)
            for i, hand in enumerate(hands)
        ])

    def scored_hands(self, inputs: DetectionInput):
        """Every hand with its antipodal counts and handle sizes (for training)."""
        params = self.params
        hands = self.hands(inputs)
        if not hands:
            return [], np.zeros((0, 2), dtype=int), np.zeros(0, dtype=int)
        counts = np.array(
            [antipodal_counts(h.closing_points, h.closing_normals, params.friction_deg, params.extremal) for h in hands]
        )
        members = handle_members(
            np.array([h.position for h in hands]), np.array([h.axis for h in hands]),
            np.array([h.approach for h in hands]), params.handle_distance, params.handle_angle_deg,
        )
        return hands, counts, members.sum(axis=1)

    def detect(self, inputs: DetectionInput) -> list[GraspPose]:
        params = self.params
        hands, cloud = self._search(inputs)
        if not hands:
            return []
        counts = np.array(
            [antipodal_counts(h.closing_points, h.closing_normals, params.friction_deg, params.extremal) for h in hands]
        )
        approaches = np.array([h.approach for h in hands])
        members = handle_members(
            np.array([h.position for h in hands]),
            np.array([h.axis for h in hands]),
            approaches,
            params.handle_distance,
            params.handle_angle_deg,
        )
        handle_sizes = members.sum(axis=1)
        support = antipodal_support(counts, params.min_antipodal_points)
        scores = hand_scores(support, handle_sizes, params.handle_full, approaches, np.array([h.bite for h in hands]),
                             params)
        if self.classifier is not None:
            features = self.features(hands, counts, handle_sizes, inputs.gripper.max_opening)
            scores = scores ** params.geometric_weight * self.classifier.predict_proba(features)
        header = inputs.frame.header
        poses = []
        def free_way_in(index: int) -> bool:
            return sweep_is_free(hands[index], cloud, params)

        for index in one_per_handle(scores, members, params.max_grasps, free_way_in):
            hand = hands[index]
            poses.append(
                GraspPose.from_axes(
                    hand.position,
                    hand.approach,
                    hand.closing,
                    width=hand.width,
                    score=float(scores[index]),
                    detector=self.name,
                    frame_id=header.frame_id,
                    stamp_ns=header.stamp_ns,
                    segment_id=hand.segment_id,
                    extras={
                        "antipodal_points": [int(c) for c in counts[index]],
                        "antipodal": bool(is_antipodal(tuple(counts[index]), params.min_antipodal_points)),
                        "antipodal_support": float(support[index]),
                        "handle_size": int(handle_sizes[index]),
                        "bite": hand.bite,
                        "closing_points": len(hand.closing_points),
                    },
                )
            )
        return poses
