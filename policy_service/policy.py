"""One CBA policy: its dataset (points with ids, from one LCI or pooled from many), its classifier
and thresholds. ``fit`` builds a new immutable ``Model``; queries read whichever model is current,
so a retrain never stalls a query.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .classifiers import fresh
from .symmetry import augment, canonical
from .thresholds import (
    confidence_thresholds,
    confident,
    distance_threshold,
    misclassified_confidence,
    nearest_distance,
    precision_thresholds,
)


@dataclass(frozen=True)
class Params:
    actions: tuple[str, ...]
    lows: tuple[float, ...]
    highs: tuple[float, ...]
    dist_multiplier: float = 3.0
    conf_no_error: float = 0.5
    min_points: int = 2
    cv_folds: int = 3
    seed: int = 0
    boundary: bool = False  # tau_conf per decision boundary (best, runner-up) instead of per action
    precision: float | None = None  # tau_conf(a): the lowest confidence above which held-out errors <= this
    novelty_weights: tuple[float, ...] | None = None  # per feature, a factor on its normalised value in d_NN
    symmetries: tuple = ()  # policy_service.symmetry transformations: each label also teaches its images
    # discrete features given as one indicator column per value (feature index, its values): an id whose
    # values are names, not amounts, so every two ids are equally far apart (sqrt 2) in the classifier's
    # input and d_NN, instead of 1/range per step of the id's number
    onehot: tuple[tuple[int, tuple[float, ...]], ...] = ()

    def normalise(self, X) -> np.ndarray:
        X = canonical(X, self.symmetries)  # a copy; unchanged without a canonical permute
        lo = np.asarray(self.lows)
        Xn = (X - lo) / (np.asarray(self.highs) - lo)
        if not self.onehot:
            return Xn
        hot = dict(self.onehot)
        cols = [
            np.isclose(X[:, j : j + 1], np.asarray(hot[j])).astype(float) if j in hot else Xn[:, j : j + 1]
            for j in range(X.shape[1])
        ]
        return np.hstack(cols)

    @property
    def width(self) -> int:
        """Columns of a normalised state."""
        return len(self.lows) + sum(len(v) - 1 for _, v in self.onehot)


@dataclass(frozen=True)
class Model:
    version: int
    X: np.ndarray  # normalised (and weighted by Params.novelty_weights: the space of d_NN)
    estimator: object | None
    tau_conf: dict
    tau_dist: float
    boundary: bool = False
    weights: np.ndarray | None = None  # Params.novelty_weights, applied to a query's d_NN
    labelled: int | None = None  # the dataset's points when X also holds their images (Params.symmetries)

    @property
    def points(self) -> int:
        return len(self.X) if self.labelled is None else self.labelled

    def query(self, Xn: np.ndarray):
        """[(action, confidence, nn_distance, autonomous)] for normalised states."""
        Xw = Xn if self.weights is None else Xn * self.weights
        if self.estimator is None:  # no data, or one action only: every step is a request
            nn = nearest_distance(self.X, Xw)
            return [(None, 0.0, float(d), False) for d in nn]
        proba = self.estimator.predict_proba(Xn)
        order = np.argsort(-proba, axis=1, kind="stable")  # ties: the first class, as argmax
        nn = nearest_distance(self.X, Xw)
        classes = self.estimator.classes_
        out = []
        for i in range(len(Xn)):
            a = str(classes[order[i, 0]])
            c = float(proba[i, order[i, 0]])
            tau = self.tau_conf
            if self.boundary and proba.shape[1] > 1:
                key = boundary_key(a, str(classes[order[i, 1]]))
                tau = {a: self.tau_conf.get(key, self.tau_conf.get("*", 1.0))}
            out.append((a, c, float(nn[i]), confident(a, c, float(nn[i]), tau, self.tau_dist)))
        return out


def empty_model(params: Params) -> Model:
    w = None if params.novelty_weights is None else np.asarray(params.novelty_weights, dtype=float)
    return Model(0, np.zeros((0, params.width)), None, {a: 1.0 for a in params.actions}, 0.0, weights=w)


@dataclass
class Dataset:
    """Labelled points by id (ids make adds idempotent: an LCI may resend its log after a restart)."""

    points: dict[str, tuple[list[float], str]] = field(default_factory=dict)
    version: int = 0

    def apply(self, add: list[tuple[str, list[float], str]], remove: list[str], actions) -> None:
        for pid, x, label in add:
            if label not in actions:
                raise ValueError(f"label {label!r} is not one of the actions {list(actions)}")
            self.points[pid] = (list(x), label)
        for pid in remove:
            self.points.pop(pid, None)
        self.version += 1


def fit(dataset_points: dict[str, tuple[list[float], str]], version: int, params: Params, estimator) -> Model:
    """A new model from a snapshot of the dataset (runs off the query path)."""
    if not dataset_points:
        return replace(empty_model(params), version=version)
    keys = sorted(dataset_points)  # deterministic order
    raw, y = augment([dataset_points[k][0] for k in keys], [dataset_points[k][1] for k in keys], params.symmetries)
    X = params.normalise(raw)
    y = np.array(list(y))
    if any(getattr(t, "canonical", False) for t in params.symmetries):  # images that became the same state
        keep = dedup_images(X, y, len(keys))
        X, y = X[keep], y[keep]
    labelled = len(keys) if params.symmetries else None
    w = None if params.novelty_weights is None else np.asarray(params.novelty_weights, dtype=float)
    Xw = X if w is None else X * w
    # tau_dist from the labelled points alone: how densely the teacher labelled (an image near its
    # original, e.g. the mirror of a centred beacon, would shrink the mean nearest-neighbour distance)
    Xl = Xw if labelled is None else params.normalise([dataset_points[k][0] for k in keys]) * (1 if w is None else w)
    tau_dist = distance_threshold(Xl, params.dist_multiplier)
    if len(np.unique(y)) < 2 or len(keys) < params.min_points:
        return Model(version, Xw, None, {a: 1.0 for a in params.actions}, tau_dist, weights=w, labelled=labelled)
    est = fresh(estimator).fit(X, y)
    oof = getattr(est, "oof_proba_", None)
    if oof is not None:  # the classifier's own cross-validation already held every point out once
        classes = np.asarray(est.classes_)
        order = np.argsort(-oof, axis=1, kind="stable")
        best, conf = classes[order[:, 0]], oof[np.arange(len(y)), order[:, 0]]
        if params.boundary and oof.shape[1] > 1:
            tau_conf = boundary_thresholds(y, best, classes[order[:, 1]], conf, params.conf_no_error)
        elif params.precision is not None:
            tau_conf = precision_thresholds(y, best, conf, params.actions, params.precision, params.conf_no_error)
        else:
            tau_conf = misclassified_confidence(y, best, conf, params.actions, params.conf_no_error)
    else:
        tau_conf = confidence_thresholds(
            estimator, X, y, params.actions, params.cv_folds, params.conf_no_error, params.min_points, params.seed
        )
    return Model(
        version, Xw, est, tau_conf, tau_dist, boundary=params.boundary and "*" in tau_conf, weights=w, labelled=labelled
    )


def dedup_images(X: np.ndarray, y: np.ndarray, originals: int) -> list[int]:
    """Rows to keep: every original (the first ``originals``), and each image whose (state, label) no
    earlier row has."""
    originals = min(originals, len(X))  # augment keeps repeated labels once
    seen = {(X[i].tobytes(), y[i]) for i in range(originals)}
    keep = list(range(originals))
    for i in range(originals, len(X)):
        k = (X[i].tobytes(), y[i])
        if k not in seen:
            seen.add(k)
            keep.append(i)
    return keep


def boundary_key(a: str, b: str) -> str:
    return "|".join(sorted((a, b)))


def boundary_thresholds(y_true, best, second, conf, no_error: float) -> dict[str, float]:
    """tau_conf per decision boundary {best, runner-up}: the mean confidence of the held-out points
    the classifier got wrong on that boundary; "*" holds ``no_error`` for boundaries without one."""
    out: dict[str, list[float]] = {}
    for t, a, b, c in zip(y_true, best, second, conf):
        if t != a:
            out.setdefault(boundary_key(str(a), str(b)), []).append(float(c))
    res = {k: float(np.mean(v)) for k, v in out.items()}
    res["*"] = float(no_error)
    return res
