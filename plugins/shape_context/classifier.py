"""Classifier ``shape_context``: each segment's class from its outline and depth profile (002 §III)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field, field_validator

from grasp_daemon.stages import Classifier, StageParams
from grasp_daemon.types import Frame, SegmentClass, Segmentation
from grasp_daemon_plugins.shape_context.features import feature_vector, raw_features
from grasp_daemon_plugins.shape_context.model import DEFAULT_MODEL, ModelError, load_model


class ShapeContextParams(StageParams):
    model: Path = Field(default=DEFAULT_MODEL, description="model path (NAME.npz + NAME.json); default: the shipped one")
    min_probability: float = Field(
        default=0.0, ge=0, le=1, description="segments whose best class is less likely than this get no label"
    )

    @field_validator("model")
    @classmethod
    def _loadable(cls, value: Path) -> Path:
        # Checked with the config, so a bad file is refused at load or reload naming this field,
        # not when the pipeline is built.
        try:
            load_model(value)
        except ModelError as exc:
            raise ValueError(str(exc)) from None
        return value


class ShapeContextClassifier(Classifier):
    def __init__(self, params: ShapeContextParams):
        self.params = params
        self.model = load_model(params.model)  # a bad file is refused here, when the config is applied

    def classify(self, frame: Frame, segmentation: Segmentation) -> tuple[SegmentClass, ...]:
        model = self.model
        ids, rows = [], []
        for segment in segmentation.segments:
            raw = raw_features(segment, segmentation.table, model.outline_points)
            if raw is not None:
                ids.append(segment.segment_id)
                rows.append(feature_vector(*raw, model.codebook, model.word_width, model.groups))
        if not rows:
            return ()
        probabilities = model.predict_proba(np.vstack(rows))
        best = np.argmax(probabilities, axis=1)
        return tuple(
            SegmentClass(segment_id, model.classes[index], float(probabilities[row, index]))
            for row, (segment_id, index) in enumerate(zip(ids, best))
            if probabilities[row, index] >= self.params.min_probability
        )
