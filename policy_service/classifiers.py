"""Classifiers with ``predict_proba``. The default is the papers': a multiclass RBF SVM,
one-against-one, with probability estimates by Platt scaling on cross-validated decision values (as
libsvm's ``-b 1`` does; scikit-learn 1.9 deprecates ``SVC(probability=True)``, so it is explicit here).

``CalibratedSVC`` also keeps its out-of-fold probabilities (``oof_proba_``), so the CBA confidence
thresholds come from the same cross-validation instead of a second one: k+1 SVM fits per retrain.
"""
from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold, cross_val_predict
from sklearn.svm import SVC

from fleet.config import resolve_dotted


def _ovr(decision: np.ndarray) -> np.ndarray:
    return np.column_stack([-decision, decision]) if decision.ndim == 1 else decision


class CalibratedSVC(ClassifierMixin, BaseEstimator):
    """RBF SVC (one-against-one voting, ovr-shaped decision values) + per-class sigmoid calibration.

    A class seen once is duplicated for the folds (libsvm faces the same problem and copes
    internally); the fold count shrinks to the smallest class so every fold holds every class.
    """

    def __init__(self, C: float = 1000.0, gamma: str | float = "scale", cv: int = 3, random_state: int = 0):
        self.C = C
        self.gamma = gamma
        self.cv = cv
        self.random_state = random_state

    def _svc(self) -> SVC:
        return SVC(kernel="rbf", C=self.C, gamma=self.gamma, decision_function_shape="ovr",
                   random_state=self.random_state)

    def fit(self, X, y):
        X = np.asarray(X, dtype=float)
        y = np.asarray(y)
        n = len(y)
        classes, counts = np.unique(y, return_counts=True)
        if len(classes) < 2:
            raise ValueError(f"CalibratedSVC needs at least 2 classes, got {list(classes)}")
        Xf, yf = X, y
        rare = classes[counts < 2]
        if len(rare):
            extra = np.isin(y, rare)
            Xf, yf = np.vstack([X, X[extra]]), np.concatenate([y, y[extra]])
            counts = np.unique(yf, return_counts=True)[1]
        folds = int(max(2, min(self.cv, counts.min())))
        split = StratifiedKFold(n_splits=folds, shuffle=True, random_state=self.random_state)
        oof = _ovr(cross_val_predict(self._svc(), Xf, yf, cv=split, method="decision_function"))
        self.classes_ = classes
        self.calibrators_ = []
        for j, c in enumerate(classes):
            lr = LogisticRegression(C=1e4)
            lr.fit(oof[:, j:j + 1], (yf == c).astype(int))
            self.calibrators_.append(lr)
        self.cal_a_ = np.array([c.coef_[0, 0] for c in self.calibrators_])
        self.cal_b_ = np.array([c.intercept_[0] for c in self.calibrators_])
        self.oof_proba_ = self._calibrate(oof)[:n]  # the original points only
        self.svc_ = self._svc().fit(X, y)
        self._fast_ = _FastRBF(self.svc_)
        probe = X[: min(len(X), 8)]
        if not np.allclose(self._fast_(probe), _ovr(self.svc_.decision_function(probe)), atol=1e-6):
            self._fast_ = None  # a layout this code does not know: use scikit-learn's own path
        return self

    def _calibrate(self, d: np.ndarray) -> np.ndarray:
        p = 1.0 / (1.0 + np.exp(-(d * self.cal_a_ + self.cal_b_)))
        s = p.sum(axis=1, keepdims=True)
        return np.where(s > 0, p / np.where(s > 0, s, 1), 1.0 / p.shape[1])

    def decision(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        return self._fast_(X) if self._fast_ is not None else _ovr(self.svc_.decision_function(X))

    def predict_proba(self, X):
        return self._calibrate(self.decision(X))

    def predict(self, X):
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]


class _FastRBF:
    """The fitted SVC's ovr-shaped decision values in plain numpy (one-against-one pairs, then
    voting as scikit-learn does): ~10x less overhead per single-row query than ``decision_function``.
    Checked against scikit-learn at fit time; not used if they disagree."""

    def __init__(self, svc: SVC):
        self.sv = svc.support_vectors_
        self.sv_sq = np.sum(self.sv ** 2, axis=1)
        self.gamma = svc._gamma
        k = len(svc.classes_)
        self.k = k
        starts = np.concatenate([[0], np.cumsum(svc.n_support_)])
        coef = svc.dual_coef_
        pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
        # one weight row per pair over all support vectors
        W = np.zeros((len(pairs), len(self.sv)))
        for p, (i, j) in enumerate(pairs):
            W[p, starts[i]:starts[i + 1]] = coef[j - 1, starts[i]:starts[i + 1]]
            W[p, starts[j]:starts[j + 1]] = coef[i, starts[j]:starts[j + 1]]
        self.W = W
        self.b = svc.intercept_
        self.pi = np.array([p[0] for p in pairs])
        self.pj = np.array([p[1] for p in pairs])

    def __call__(self, X: np.ndarray) -> np.ndarray:
        d2 = np.sum(X ** 2, axis=1)[:, None] + self.sv_sq[None, :] - 2.0 * X @ self.sv.T
        K = np.exp(-self.gamma * np.maximum(d2, 0.0))
        dec = K @ self.W.T + self.b  # (n, pairs), > 0 votes for i
        if self.k == 2:
            return _ovr(dec[:, 0])
        votes = np.zeros((len(X), self.k))
        conf = np.zeros((len(X), self.k))
        for p in range(len(self.pi)):
            i, j = self.pi[p], self.pj[p]
            pos = dec[:, p] > 0
            votes[:, i] += pos
            votes[:, j] += ~pos
            conf[:, i] += dec[:, p]
            conf[:, j] -= dec[:, p]
        return votes + conf / (3.0 * (np.abs(conf) + 1.0))


def make_classifier(dotted: str, params: dict):
    """Instantiate a classifier named by dotted path; it must offer ``predict_proba``."""
    cls = resolve_dotted(dotted)
    try:
        est = cls(**params)
    except TypeError as exc:
        raise ValueError(f"classifier {dotted} does not take parameters {params}: {exc}") from None
    if not hasattr(est, "predict_proba"):
        raise ValueError(f"classifier {dotted} has no predict_proba: CBA needs a confidence")
    return est


def fresh(est):
    return clone(est)
