"""One CBA policy: its dataset (points with ids, from one LCI or pooled from many), its classifier
and thresholds. ``fit`` builds a new immutable ``Model``; queries read whichever model is current,
so a retrain never stalls a query.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .classifiers import fresh
from .model import Model, Params, boundary_key, empty_model, from_wire, to_wire
from .symmetry import augment
from .thresholds import confidence_thresholds, distance_threshold, misclassified_confidence, precision_thresholds

__all__ = ["Dataset", "Model", "Params", "empty_model", "fit"]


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
        return answering(replace(empty_model(params), version=version), params)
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
        model = Model(version, Xw, None, {a: 1.0 for a in params.actions}, tau_dist, weights=w, labelled=labelled)
        return answering(model, params)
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
    model = Model(
        version, Xw, est, tau_conf, tau_dist, boundary=params.boundary and "*" in tau_conf, weights=w, labelled=labelled
    )
    return answering(model, params)


def answering(model: Model, params: Params) -> Model:
    """The model as it answers queries: its classifier's replica (``policy_service/rbf.py``) and its
    points, decoded from the bytes a train reply carries, so the service and an LCI that holds a copy
    (``policy.replica``) decide with the same arrays; the message is kept (``Model.wire``) for the train
    replies. A classifier with no replica answers itself."""
    replica = getattr(model.estimator, "replica_", None)
    if model.estimator is not None and replica is None:
        return model
    wire = to_wire(replace(model, replica=replica))
    return replace(from_wire(wire, params, model.estimator), wire=wire)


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
