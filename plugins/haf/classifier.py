"""The grasp classifier: F-score feature selection, scaling to [-1, 1], an RBF SVM.

scikit-learn habits: parameters in ``__init__``, everything learned in
``fit`` (attributes ending in ``_``).  Prediction is plain numpy over the
learned arrays (support vectors, dual coefficients), so a model loads from an
``.npz`` without pickle and predicts without scikit-learn's objects.
"""

from __future__ import annotations

import numpy as np

LEARNED = ("columns_", "scale_min_", "scale_", "support_vectors_", "dual_coef_", "intercept_", "gamma_")


class HafClassifier:
    """Keeps the ``n_selected`` best HAF columns by F-score plus the ``keep_last`` trailing columns
    (symmetry and unknown-share features), then fits an RBF SVM with C and gamma chosen by
    stratified cross-validated grid search (average precision: the top of the ranking matters).

    Of the (C, gamma) within ``score_tolerance`` of the best CV score, the one with the fewest
    support vectors wins: the detector's time is mostly the kernel against every support vector."""

    def __init__(self, n_selected: int = 300, keep_last: int = 0, C_grid=(0.3, 1.0, 3.0, 10.0),
                 gamma_grid=(0.03, 0.1, 0.3), cv: int = 3, score_tolerance: float = 0.005, random_state: int = 0):
        self.n_selected = n_selected
        self.keep_last = keep_last
        self.C_grid = C_grid
        self.gamma_grid = gamma_grid
        self.cv = cv
        self.score_tolerance = score_tolerance
        self.random_state = random_state

    def fit(self, X: np.ndarray, y: np.ndarray) -> "HafClassifier":
        from sklearn.feature_selection import SelectKBest, f_classif
        from sklearn.model_selection import GridSearchCV, StratifiedKFold
        from sklearn.svm import SVC

        X = np.asarray(X)  # a big pool may come as float32: only the selected columns become float64
        y = np.asarray(y).astype(int)
        if set(np.unique(y)) != {0, 1}:
            raise ValueError("training labels need both successes and failures")
        pool = X.shape[1] - self.keep_last
        selector = SelectKBest(f_classif, k=min(self.n_selected, pool))
        with np.errstate(divide="ignore", invalid="ignore"):  # constant columns get F = NaN: never chosen
            selector.fit(np.nan_to_num(X[:, :pool]), y)
        chosen = np.flatnonzero(selector.get_support())
        self.columns_ = np.concatenate([chosen, np.arange(pool, X.shape[1])]).astype(np.int64)
        self.f_scores_ = np.nan_to_num(selector.scores_[chosen])
        selected = X[:, self.columns_].astype(np.float64)
        low, high = selected.min(axis=0), selected.max(axis=0)
        span = high - low
        self.scale_min_ = low
        self.scale_ = np.where(span > 1e-12, 2.0 / np.where(span > 1e-12, span, 1.0), 0.0)
        scaled = self._scale(selected)
        search = GridSearchCV(
            SVC(kernel="rbf", class_weight="balanced"),
            {"C": list(self.C_grid), "gamma": list(self.gamma_grid)},
            scoring="average_precision",
            cv=StratifiedKFold(self.cv, shuffle=True, random_state=self.random_state),
            n_jobs=1,
        )
        search.fit(scaled, y)
        svm, self.best_params_, self.cv_score_ = search.best_estimator_, dict(search.best_params_), float(search.best_score_)
        results = search.cv_results_
        for k in np.argsort(-results["mean_test_score"]):
            params, score = results["params"][k], float(results["mean_test_score"][k])
            if score < search.best_score_ - self.score_tolerance:
                break
            if params == search.best_params_:
                continue
            rival = SVC(kernel="rbf", class_weight="balanced", **params).fit(scaled, y)
            if len(rival.support_) < len(svm.support_):
                svm, self.best_params_, self.cv_score_ = rival, dict(params), score
        self.support_vectors_ = np.asarray(svm.support_vectors_, dtype=np.float64)
        self.dual_coef_ = np.asarray(svm.dual_coef_[0], dtype=np.float64)
        self.intercept_ = float(svm.intercept_[0])
        self.gamma_ = float(svm.gamma)
        # Our numpy decision must be scikit-learn's: check once on the training data.
        # The float32 kernel errs by ~1e-6 per support vector, weighted by its coefficient (up to C).
        reference = svm.decision_function(scaled[:200])
        self.decision_error_ = float(np.abs(self.decision_function(X[:200]) - reference).max())
        if self.decision_error_ > 1e-3 + 1e-5 * float(np.abs(self.dual_coef_).sum()):
            raise RuntimeError(f"numpy SVM decision differs from scikit-learn's by {self.decision_error_:.2g}")
        return self

    def _scale(self, selected: np.ndarray) -> np.ndarray:
        return (selected - self.scale_min_) * self.scale_ - 1.0

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Signed distance to the SVM boundary; > 0 means a predicted success."""
        scaled = self._scale(np.asarray(X, dtype=np.float64)[:, self.columns_]).astype(np.float32)
        if len(scaled) == 0:
            return np.zeros(0)
        # float32: half the time of float64 for the kernel, ~1e-6 relative error on the decision.
        sv = self.support_vectors_.astype(np.float32)
        squared = (scaled * scaled).sum(axis=1)[:, None] + (sv * sv).sum(axis=1)[None, :] - 2.0 * scaled @ sv.T
        kernel = np.exp(np.float32(-self.gamma_) * np.maximum(squared, 0.0))
        return (kernel @ self.dual_coef_.astype(np.float32)).astype(np.float64) + self.intercept_

    def predict(self, X: np.ndarray) -> np.ndarray:
        return (self.decision_function(X) > 0).astype(int)

    def score(self, X: np.ndarray, y: np.ndarray) -> float:
        """Accuracy, as scikit-learn classifiers score."""
        return float(np.mean(self.predict(X) == np.asarray(y).astype(int)))

    # -- plain arrays in and out -------------------------------------------------------

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "columns": self.columns_, "scale_min": self.scale_min_, "scale": self.scale_,
            "support_vectors": self.support_vectors_, "dual_coef": self.dual_coef_,
            "intercept": np.array([self.intercept_]), "gamma": np.array([self.gamma_]),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], **params) -> "HafClassifier":
        classifier = cls(**params)
        classifier.columns_ = arrays["columns"].astype(np.int64)
        classifier.scale_min_ = arrays["scale_min"]
        classifier.scale_ = arrays["scale"]
        classifier.support_vectors_ = arrays["support_vectors"]
        classifier.dual_coef_ = arrays["dual_coef"]
        classifier.intercept_ = float(arrays["intercept"][0])
        classifier.gamma_ = float(arrays["gamma"][0])
        return classifier
