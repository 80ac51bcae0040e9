"""CBA thresholds from the data (pure functions on arrays).

- tau_dist: a multiple of the mean nearest-neighbour distance between training points.
- tau_conf(a): per action, the mean confidence of held-out points that the classifier gets wrong
  when it predicts a (cross-validation); ``no_error`` where it never got a prediction of a wrong;
  1.0 (nothing is confident) while there is too little data to tell.
"""

from __future__ import annotations

import math

import numpy as np
from sklearn.base import clone
from sklearn.model_selection import KFold


def nn_distances(X: np.ndarray) -> np.ndarray:
    """Distance from each point to its nearest other point (inf for a single point)."""
    n = len(X)
    if n < 2:
        return np.full(n, math.inf)
    sq = np.sum(X * X, axis=1)
    d2 = sq[:, None] + sq[None, :] - 2.0 * X @ X.T
    np.fill_diagonal(d2, np.inf)
    return np.sqrt(np.maximum(d2.min(axis=1), 0.0))


def distance_threshold(X: np.ndarray, multiplier: float) -> float:
    if len(X) < 2:
        return 0.0
    return float(multiplier * nn_distances(X).mean())


def misclassified_confidence(y_true, y_pred, conf, actions, no_error: float) -> dict[str, float]:
    """Mean confidence of wrong predictions, per predicted action."""
    out = {}
    for a in actions:
        wrong = (y_pred == a) & (y_true != a)
        out[a] = float(np.mean(conf[wrong])) if np.any(wrong) else float(no_error)
    return out


def precision_thresholds(y_true, y_pred, conf, actions, max_error: float, no_error: float) -> dict[str, float]:
    """Per predicted action a, the lowest confidence c such that, of the held-out predictions of a with
    confidence >= c, at most ``max_error`` are wrong (and ``no_error`` if none is wrong at all): a
    threshold calibrated on held-out answers, not the mean of the wrong ones."""
    out = {}
    for a in actions:
        m = y_pred == a
        if not np.any(m & (y_true != a)):
            out[a] = float(no_error)
            continue
        c = np.asarray(conf)[m]
        wrong = (np.asarray(y_true)[m] != a).astype(float)
        order = np.argsort(-c, kind="stable")
        c, wrong = c[order], wrong[order]
        rate = np.cumsum(wrong) / np.arange(1, len(c) + 1)  # error rate of the k most confident
        ok = np.nonzero(rate <= max_error)[0]
        # the largest prefix whose error rate is within bounds; none (its most confident answer is wrong):
        # nothing predicted as a is confident
        out[a] = float(c[ok[-1]]) if len(ok) else min(float(c[0]) + 1e-9, 1.0)
    return out


def cross_validated(estimator, X: np.ndarray, y: np.ndarray, folds: int, seed: int = 0):
    """Held-out predictions and confidences; points whose class is missing from their training fold
    (too rare to judge) are left out. Returns (y_true, y_pred, conf)."""
    n = len(y)
    k = min(folds, n)
    ts, ps, cs = [], [], []
    if k < 2:
        return np.array([]), np.array([]), np.array([])
    for train, test in KFold(n_splits=k, shuffle=True, random_state=seed).split(X):
        ytr = y[train]
        if len(np.unique(ytr)) < 2:
            continue
        est = clone(estimator).fit(X[train], ytr)
        proba = est.predict_proba(X[test])
        classes = np.asarray(est.classes_)
        known = np.isin(y[test], classes)
        idx = np.argmax(proba, axis=1)
        ts.append(y[test][known])
        ps.append(classes[idx][known])
        cs.append(proba[np.arange(len(test)), idx][known])
    if not ts:
        return np.array([]), np.array([]), np.array([])
    return np.concatenate(ts), np.concatenate(ps), np.concatenate(cs)


def confidence_thresholds(
    estimator, X, y, actions, folds: int, no_error: float, min_points: int, seed: int = 0
) -> dict[str, float]:
    if len(y) < max(min_points, 2) or len(np.unique(y)) < 2:
        return {a: 1.0 for a in actions}
    t, p, c = cross_validated(estimator, X, y, folds, seed)
    if len(t) == 0:
        return {a: 1.0 for a in actions}
    return misclassified_confidence(t, p, c, actions, no_error)
