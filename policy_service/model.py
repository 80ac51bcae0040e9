"""A policy's fitted model and how it answers a query: numpy only, no scikit-learn, so an LCI can hold a
copy of its individual policy and decide with it (``lci/node.py``), as the policy service does.

``Params`` is what a policy knows of its state and action set (from the config); ``Model`` is one
fitted policy (immutable: a refit makes a new one); ``decide`` is the one rule by which a model turns
states into CBA answers, for the service's queries, the LCI's copy and the in-process trainer alike.
``to_wire``/``from_wire``: the model as the train reply carries it (``fleet.bus.messages.PolicyModel``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleet.bus.messages import Array, PolicyModel
from fleet.config import Config

from .rbf import Replica
from .symmetry import canonical, resolve

MAX_NN = 1e9  # a d_NN beyond any state space's (no points yet: inf) goes on the wire as this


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


def params_of(cfg: Config) -> Params:
    """A policy's Params from its config (``cfg.for_policy(pid)``)."""
    return Params(
        actions=tuple(cfg.actions),
        lows=tuple(f.min for f in cfg.features),
        highs=tuple(f.max for f in cfg.features),
        dist_multiplier=cfg.policy.dist_multiplier,
        conf_no_error=cfg.policy.conf_no_error,
        min_points=cfg.policy.min_points,
        cv_folds=cfg.policy.cv_folds,
        seed=cfg.fleet.seed,
        boundary=cfg.policy.thresholds == "boundary",
        precision=cfg.policy.max_error if cfg.policy.thresholds == "precision" else None,
        novelty_weights=(
            tuple(f.max - f.min if f.type != "real" else 1.0 for f in cfg.features)
            if cfg.policy.discrete_novelty
            else None
        ),
        symmetries=resolve(cfg.policy.symmetries, list(cfg.feature_names), list(cfg.actions)),
        onehot=onehot_of(cfg),
    )


def onehot_of(cfg: Config) -> tuple:
    """``policy.onehot``: (index, values) of each named discrete feature, its values every whole number
    of its declared range."""
    names = list(cfg.feature_names)
    out = []
    for n in cfg.policy.onehot:
        if n not in names:
            raise ValueError(f"policy.onehot: {n!r} is not a feature ({names})")
        f = cfg.features[names.index(n)]
        if f.type == "real":
            raise ValueError(f"policy.onehot: {n!r} is real; only a discrete or bool feature has values to name")
        out.append((names.index(n), tuple(float(v) for v in range(int(np.ceil(f.min)), int(np.floor(f.max)) + 1))))
    if out and cfg.policy.discrete_novelty:
        raise ValueError("policy.onehot and policy.discrete_novelty: choose one")
    return tuple(out)


def nearest_distance(X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """For each row of x, the distance to the nearest training point."""
    if len(X) == 0:
        return np.full(len(x), math.inf)
    d2 = np.sum(x * x, axis=1)[:, None] + np.sum(X * X, axis=1)[None, :] - 2.0 * x @ X.T
    return np.sqrt(np.maximum(d2.min(axis=1), 0.0))


def confident(action: str | None, confidence: float, nn: float, tau_conf: dict[str, float], tau_dist: float) -> bool:
    """Confident Execution: act only if c >= tau_conf(a) and d_NN(s) <= tau_dist."""
    if action is None:
        return False
    return confidence >= tau_conf.get(action, 1.0) and nn <= tau_dist


def boundary_key(a: str, b: str) -> str:
    return "|".join(sorted((a, b)))


@dataclass(frozen=True)
class Model:
    version: int
    X: np.ndarray  # normalised (and weighted by Params.novelty_weights: the space of d_NN)
    estimator: object | None  # the fitted classifier (the service's; None in an LCI's copy)
    tau_conf: dict
    tau_dist: float
    boundary: bool = False
    weights: np.ndarray | None = None  # Params.novelty_weights, applied to a query's d_NN
    labelled: int | None = None  # the dataset's points when X also holds their images (Params.symmetries)
    replica: Replica | None = None  # the classifier as arrays: what answers queries, where there is one
    wire: PolicyModel | None = None  # the service's: the message it was decoded from, for train replies

    @property
    def points(self) -> int:
        return len(self.X) if self.labelled is None else self.labelled

    def query(self, Xn: np.ndarray):
        """[(action, confidence, nn_distance, autonomous)] for normalised states."""
        Xw = Xn if self.weights is None else Xn * self.weights
        clf = self.replica if self.replica is not None else self.estimator
        if clf is None:  # no data, or one action only: every step is a request
            nn = nearest_distance(self.X, Xw)
            return [(None, 0.0, float(d), False) for d in nn]
        proba = clf.predict_proba(Xn)
        order = np.argsort(-proba, axis=1, kind="stable")  # ties: the first class, as argmax
        nn = nearest_distance(self.X, Xw)
        classes = clf.classes_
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


def decide(model: Model, params: Params, states: list[list[float]]) -> list[tuple]:
    """CBA's answers for raw states: [(action, confidence, nn distance, autonomous)], d_NN at most
    ``MAX_NN`` (as the wire carries it)."""
    rows = model.query(params.normalise(np.asarray(states, dtype=float)))
    return [(a, c, min(d, MAX_NN), ok) for a, c, d, ok in rows]


def empty_model(params: Params) -> Model:
    w = None if params.novelty_weights is None else np.asarray(params.novelty_weights, dtype=float)
    return Model(0, np.zeros((0, params.width)), None, {a: 1.0 for a in params.actions}, 0.0, weights=w)


def to_wire(model: Model) -> PolicyModel | None:
    """The model as a train reply carries it; None if its classifier has no replica (a classifier
    other than the two SVMs of policy_service/classifiers.py: then only the service can answer)."""
    if model.replica is None and model.estimator is not None:
        return None
    arrays = {"X": model.X} | ({} if model.weights is None else {"weights": model.weights})
    kind, classes = "none", []
    if model.replica is not None:
        kind, classes = model.replica.kind, [str(c) for c in model.replica.classes_]
        arrays |= model.replica.to_arrays()
    return PolicyModel(
        version=model.version,
        points=model.points,
        kind=kind,
        classes=classes,
        arrays={n: Array.of(a) for n, a in arrays.items()},
        tau_conf=model.tau_conf,
        tau_dist=model.tau_dist,
        boundary=model.boundary,
    )


def from_wire(msg: PolicyModel, params: Params, estimator=None) -> Model:
    """The model a ``PolicyModel`` describes, checked against the policy's ``params`` (its columns and
    actions); a ValueError names what does not fit. ``estimator``: the service's own fitted
    classifier, kept beside the replica."""
    arrays = {}
    for name, a in msg.arrays.items():
        try:
            arrays[name] = a.value()
        except ValueError as exc:
            raise ValueError(f"array {name!r}: {exc}") from None
    X, w = arrays.pop("X", None), arrays.pop("weights", None)
    width = params.width
    if X is None or X.ndim != 2 or X.shape[1] != width:
        raise ValueError(f"array 'X' must have shape (points, {width}), has {None if X is None else X.shape}")
    if (w is None) != (params.novelty_weights is None) or (w is not None and w.shape != (width,)):
        raise ValueError(f"array 'weights' does not match the policy's novelty weights ({params.novelty_weights})")
    unknown = [c for c in msg.classes if c not in params.actions]
    if unknown:
        raise ValueError(f"classes {unknown} are not actions of this policy ({list(params.actions)})")
    replica = None
    if msg.kind != "none":
        replica = Replica.from_arrays(msg.kind, list(msg.classes), arrays, width)
    elif arrays:
        raise ValueError(f"arrays {sorted(arrays)} with no classifier (kind 'none')")
    labelled = msg.points if msg.points != len(X) else None
    return Model(msg.version, X, estimator, dict(msg.tau_conf), msg.tau_dist, msg.boundary, w, labelled, replica)
