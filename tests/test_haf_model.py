"""The HAF model: fit on windows, saved as plain arrays + JSON, refused when corrupt."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasp_daemon_plugins.haf.classifier import HafClassifier
from grasp_daemon_plugins.haf.detector import HafDetector, HafParams
from grasp_daemon_plugins.haf.features import (UNKNOWN_BANDS, WINDOW, FeatureSet, random_features, relative_heights,
                                               symmetry_bands)
from grasp_daemon_plugins.haf.model import DEFAULT_MODEL, HafModel, ModelError, load_model


def _windows(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Positives: a ridge between two free finger slots.  Negatives: a step (no room for one finger)."""
    heights = rng.normal(0.0, 0.002, size=(count, WINDOW, WINDOW))
    labels = np.arange(count) % 2
    for k in range(count):
        width = int(rng.integers(2, 6))
        start = 7 - width // 2 + int(rng.integers(-1, 2))
        if labels[k]:
            heights[k, :, start: start + width] += 0.03
        else:
            heights[k, :, start:] += 0.03
    return heights, labels


HEIGHT_RANGE = (0.08, 0.10)


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    rng = np.random.default_rng(0)
    heights, labels = _windows(rng, 160)
    unknown = np.zeros_like(heights, dtype=bool)
    rectangles, weights = random_features(300, rng)
    pool = FeatureSet.of(rectangles, weights, symmetry_bands())
    classifier = HafClassifier(n_selected=20, keep_last=len(pool.bands) + len(UNKNOWN_BANDS), C_grid=(10.0,),
                               gamma_grid=(0.05,), cv=2).fit(pool.compute(relative_heights(heights, *HEIGHT_RANGE), unknown), labels)
    model = HafModel.compact(pool, classifier, HEIGHT_RANGE, {"note": "test"})
    path = tmp_path_factory.mktemp("model") / "small"
    model.save(path)
    return model, path.with_suffix(".npz")


def test_fitted_model_separates_its_shapes_and_survives_a_round_trip(small_model):
    model, path = small_model
    heights, labels = _windows(np.random.default_rng(7), 60)  # fresh windows
    unknown = np.zeros_like(heights, dtype=bool)
    decision = model.decision(heights, unknown)
    assert np.mean((decision > 0) == labels) > 0.9
    assert model.features.haf_count == 20
    loaded = load_model(path)
    np.testing.assert_allclose(loaded.decision(heights, unknown), decision, atol=1e-12)
    with np.load(path, allow_pickle=False) as archive:  # plain arrays only
        assert {"rectangles", "weights", "support_vectors", "dual_coef"} <= set(archive.files)


def test_a_tall_object_gets_the_decision_of_the_same_top_on_a_low_one(small_model):
    """Heights count from the local top: a ridge on a 15 cm stand is the ridge on the table (the fingers
    reach only a few cm down), where absolute heights put it outside everything the model was fitted on."""
    model, _ = small_model
    heights, _ = _windows(np.random.default_rng(8), 40)
    unknown = np.zeros_like(heights, dtype=bool)
    box, bottle = heights.copy(), heights.copy()
    box[heights > 0.015] += 0.07  # 10 cm tall: the table already beyond the fingers' reach
    bottle[heights > 0.015] += 0.22  # 25 cm tall
    np.testing.assert_allclose(model.decision(bottle, unknown), model.decision(box, unknown), atol=1e-6)


def _rewrite(path, tmp_path, **changes):
    with np.load(path, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    for name, value in changes.items():
        if value is None:
            del arrays[name]
        else:
            arrays[name] = value
    target = tmp_path / "changed.npz"
    np.savez(target, **arrays)
    target.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    return target


def test_a_corrupt_model_is_refused_with_the_file_and_the_problem(small_model, tmp_path):
    _, path = small_model
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:200])
    truncated.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    with pytest.raises(ModelError, match=r"truncated\.npz: not a readable \.npz"):
        load_model(truncated)

    with np.load(path, allow_pickle=False) as archive:
        support_vectors, weights, rectangles = archive["support_vectors"], archive["weights"], archive["rectangles"]
    cases = {
        "no array 'dual_coef'": {"dual_coef": None},
        r"support_vectors is \(\d+, 3\)": {"support_vectors": support_vectors[:, :3]},
        "weights holds non-finite values": {"weights": np.where(weights == weights.max(), np.nan, weights)},
        "a feature rectangle lies outside the 14 x 14 window": {"rectangles": rectangles + 20},
        r"height_range is \[-0.08, 0.1\], expected two positive numbers": {"height_range": np.array([-0.08, 0.1])},
    }
    for message, change in cases.items():
        with pytest.raises(ModelError, match=r"changed\.npz: " + message):
            load_model(_rewrite(path, tmp_path, **change))

    wrong_format = _rewrite(path, tmp_path)
    wrong_format.with_suffix(".json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ModelError, match=r"changed\.json: format is 'something else'"):
        load_model(wrong_format)
    with pytest.raises(ModelError, match=r"nowhere\.npz: missing"):
        HafDetector(HafParams(model=str(tmp_path / "nowhere.npz")))


def test_the_shipped_model_loads():
    model = load_model(DEFAULT_MODEL)
    assert model.features.haf_count > 50
    assert model.metadata["training_data"]["objects"] == "random:0-399,standing:0-39"  # tuning objects only
