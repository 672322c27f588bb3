"""HAF features: integral-image sums equal brute force; symmetry and unknown-share features."""

from __future__ import annotations

import numpy as np

from grasp_daemon_plugins.haf.features import (
    WINDOW,
    FeatureSet,
    random_features,
    symmetry_bands,
)


def brute_force_haf(heights: np.ndarray, rectangles: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The same HAF features by summing the cells directly."""
    out = np.zeros((len(heights), len(rectangles)))
    for f in range(len(rectangles)):
        for (r0, r1, c0, c1), weight in zip(rectangles[f].tolist(), weights[f].tolist()):
            if weight:
                out[:, f] += weight * heights[:, r0:r1, c0:c1].sum(axis=(1, 2))
    return out


def test_integral_image_features_equal_brute_force_sums():
    rng = np.random.default_rng(3)
    heights = rng.uniform(0.0, 0.1, size=(25, WINDOW, WINDOW))
    rectangles, weights = random_features(400, rng)
    features = FeatureSet.of(rectangles, weights, symmetry_bands())

    computed = features.compute(heights, np.zeros_like(heights, dtype=bool))[:, : features.haf_count]

    np.testing.assert_allclose(computed, brute_force_haf(heights, rectangles, weights), atol=1e-9)


def test_random_features_are_mostly_balanced_inner_versus_surround():
    rectangles, weights = random_features(2000, np.random.default_rng(0))
    areas = (rectangles[:, :, 1] - rectangles[:, :, 0]) * (rectangles[:, :, 3] - rectangles[:, :, 2])
    balanced = np.abs((weights * areas).sum(axis=1)) < 1e-9
    assert 0.7 < balanced.mean() < 0.85  # inner-vs-surround (75 %) plus the occasional balanced random mix
    # On a flat window every balanced feature is zero: they see shape, not absolute height.
    flat = np.full((1, WINDOW, WINDOW), 0.05)
    values = brute_force_haf(flat, rectangles[balanced], weights[balanced])
    np.testing.assert_allclose(values, 0.0, atol=1e-12)


def test_symmetry_feature_fires_for_a_ridge_between_free_finger_slots():
    features = FeatureSet.of(np.zeros((0, 4, 4)), np.zeros((0, 4)), symmetry_bands())
    ridge = np.zeros((1, WINDOW, WINDOW))
    ridge[0, :, 5:9] = 0.04  # an object 4 columns wide across the closing axis, free on both sides
    step = np.zeros((1, WINDOW, WINDOW))
    step[0, :, 5:] = 0.04  # higher on one side only: no place for the right finger
    no_unknown = np.zeros((1, WINDOW, WINDOW), dtype=bool)

    ridge_values = features.compute(ridge, no_unknown)[0, : len(symmetry_bands())]
    step_values = features.compute(step, no_unknown)[0, : len(symmetry_bands())]

    assert ridge_values.max() > 0.03
    assert np.all(step_values == -1.0)


def test_unknown_share_features_count_hidden_cells_under_each_finger_slot():
    features = FeatureSet.of(np.zeros((0, 4, 4)), np.zeros((0, 4)), symmetry_bands())
    unknown = np.zeros((1, WINDOW, WINDOW), dtype=bool)
    unknown[0, :, 10:] = True  # the right finger's slot is hidden
    shares = features.compute(np.zeros((1, WINDOW, WINDOW)), unknown)[0, -3:]
    np.testing.assert_allclose(shares, [0.0, 0.0, 1.0])
