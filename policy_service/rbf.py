"""A fitted RBF SVM classifier as plain numpy arrays (no scikit-learn): its decision values and class
probabilities, as ``CalibratedSVC`` and ``CoupledSVC`` compute them, and the same arrays as bytes for
the wire.

The classifiers answer every query through a ``Replica`` of themselves, and the policy service ships
that replica (``to_arrays``) in a train reply, so an LCI can decide with its individual policy without
a round trip (``policy_service/model.py``). Service, LCI and the in-process trainer then run the same
arithmetic on the same arrays (decoded from the same bytes), so they give the same answers to the bit.
"""

from __future__ import annotations

import numpy as np

KINDS = ("calibrated", "coupled")
CAL = {"calibrated": ("cal_a", "cal_b"), "coupled": ("platt",)}  # each kind's calibration arrays


def pairs(k: int) -> list[tuple[int, int]]:
    """The one-against-one pairs of ``k`` classes, in libsvm's (and scikit-learn's) order."""
    return [(i, j) for i in range(k) for j in range(i + 1, k)]


def ovr(decision: np.ndarray) -> np.ndarray:
    return np.column_stack([-decision, decision]) if decision.ndim == 1 else decision


class RbfOvo:
    """One-against-one RBF decision values from support vectors ``sv`` (n_sv, d), ``gamma``, one weight
    row per pair ``W`` (pairs, n_sv) and the pairs' intercepts ``b``; ``k`` classes."""

    def __init__(self, sv: np.ndarray, gamma: float, W: np.ndarray, b: np.ndarray, k: int):
        self.sv, self.gamma, self.W, self.b, self.k = sv, float(gamma), W, b, k
        self.sv_sq = np.sum(sv**2, axis=1)
        self.pi = np.array([i for i, _ in pairs(k)], dtype=int)
        self.pj = np.array([j for _, j in pairs(k)], dtype=int)

    def pairwise(self, X: np.ndarray) -> np.ndarray:
        """The one-against-one decision values, as scikit-learn's ``decision_function_shape="ovo"``:
        (n, pairs) positive towards the pair's first class; (n, 1) positive towards classes_[1] if k = 2."""
        d2 = np.sum(X**2, axis=1)[:, None] + self.sv_sq[None, :] - 2.0 * X @ self.sv.T
        K = np.exp(-self.gamma * np.maximum(d2, 0.0))
        return K @ self.W.T + self.b

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """ovr-shaped decision values: one-against-one votes plus scikit-learn's tie-breaking confidences."""
        dec = self.pairwise(X)  # (n, pairs), > 0 votes for i
        if self.k == 2:
            return ovr(dec[:, 0])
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


def calibrated(d: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``CalibratedSVC``: one sigmoid per class on the ovr-shaped decision values, normalised."""
    with np.errstate(over="ignore"):  # exp(+large) -> inf -> p = 0: the sigmoid's own limit
        p = 1.0 / (1.0 + np.exp(-(d * a + b)))
    s = p.sum(axis=1, keepdims=True)
    return np.where(s > 0, p / np.where(s > 0, s, 1), 1.0 / p.shape[1])


def couple(r: np.ndarray) -> np.ndarray:
    """Class probabilities from pairwise ones (Wu, Lin & Weng 2004, method 2, as libsvm's ``-b 1``):
    ``r[n, i, j]`` = P(i | i or j, x); minimises sum_i sum_j (r_ji p_i - r_ij p_j)^2 with sum p = 1."""
    n, k, _ = r.shape
    rt = np.swapaxes(r, 1, 2)
    off = np.eye(k, dtype=bool)[None]
    Q = np.where(off, 0.0, -rt * r)  # Q_ij = -r_ji r_ij
    diag = np.sum(np.where(off, 0.0, rt * rt), axis=2)  # Q_ii = sum_j r_ji^2
    Q[:, np.arange(k), np.arange(k)] = diag
    A = np.zeros((n, k + 1, k + 1))
    A[:, :k, :k] = Q
    A[:, :k, k] = 1.0
    A[:, k, :k] = 1.0
    rhs = np.zeros((n, k + 1))
    rhs[:, k] = 1.0
    p = np.linalg.solve(A, rhs[..., None])[..., 0][:, :k]
    p = np.clip(p, 0.0, None)
    return p / p.sum(axis=1, keepdims=True)


def coupled(dec: np.ndarray, platt: np.ndarray, k: int) -> np.ndarray:
    """``CoupledSVC``: each pair's decision value (positive towards its first class) through its Platt
    sigmoid ``platt[p] = (A, B)``, the pairwise probabilities coupled into class probabilities."""
    z = dec * platt[:, 0] + platt[:, 1]
    rij = np.clip(1.0 / (1.0 + np.exp(np.clip(z, -500, 500))), 1e-7, 1 - 1e-7)
    r = np.full((len(dec), k, k), 0.5)
    for p, (i, j) in enumerate(pairs(k)):
        r[:, i, j] = rij[:, p]
        r[:, j, i] = 1.0 - rij[:, p]
    return couple(r)


def toward_first(dec: np.ndarray) -> np.ndarray:
    """Pairwise decision values, positive towards the first class of each pair (i < j)."""
    return -dec[:, None] if dec.ndim == 1 else dec  # scikit-learn's binary case: positive = classes_[1]


class Replica:
    """A fitted ``CalibratedSVC`` or ``CoupledSVC`` as arrays: ``classes_`` and ``predict_proba`` as
    the classifier's own. ``cal``: ``cal_a``, ``cal_b`` (calibrated) or ``platt`` (coupled);
    ``mean``/``scale``: the classifier's input scaling, if any."""

    def __init__(self, kind: str, classes, rbf: RbfOvo, cal: dict, mean=None, scale=None):
        self.kind, self.classes_, self.rbf, self.cal = kind, np.asarray(classes), rbf, cal
        self.mean, self.scale = mean, scale

    def predict_proba(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if self.mean is not None:
            X = (X - self.mean) / self.scale
        if self.kind == "calibrated":
            return calibrated(self.rbf(X), self.cal["cal_a"], self.cal["cal_b"])
        dec = self.rbf.pairwise(X)
        if dec.shape[1] == 1 and self.rbf.k == 2:
            dec = dec.reshape(len(X))
        return coupled(toward_first(dec), self.cal["platt"], self.rbf.k)

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {"sv": self.rbf.sv, "gamma": np.asarray(self.rbf.gamma), "W": self.rbf.W, "b": self.rbf.b, **self.cal}
        if self.mean is not None:
            out |= {"mean": self.mean, "scale": self.scale}
        return out

    @classmethod
    def from_arrays(cls, kind: str, classes: list[str], arrays: dict[str, np.ndarray], width: int) -> Replica:
        """The inverse of ``to_arrays``, every shape checked against ``width`` (the policy's input
        columns) and the number of classes; a ValueError names the array that does not fit."""
        if kind not in KINDS:
            raise ValueError(f"classifier kind {kind!r} is not one of {list(KINDS)}")
        k = len(classes)
        if k < 2 or len(set(classes)) != k:
            raise ValueError(f"classes {classes}: need 2 or more, each once")
        n_pairs = len(pairs(k))
        need = {"sv": 2, "gamma": 0, "W": 2, "b": 1} | {n: (2 if n == "platt" else 1) for n in CAL[kind]}
        scaled = "mean" in arrays or "scale" in arrays
        if scaled:
            need |= {"mean": 1, "scale": 1}
        extra = set(arrays) - set(need)
        if extra:
            raise ValueError(f"arrays {sorted(extra)} are not part of a {kind} classifier")
        for name, ndim in need.items():
            if name not in arrays:
                raise ValueError(f"array {name!r} is missing")
            if arrays[name].ndim != ndim:
                raise ValueError(f"array {name!r} has {arrays[name].ndim} dimensions, not {ndim}")
        sv, W = arrays["sv"], arrays["W"]
        shapes = {
            "sv": (len(sv), width),
            "W": (n_pairs, len(sv)),
            "b": (n_pairs,),
            "cal_a": (k,),
            "cal_b": (k,),
            "platt": (n_pairs, 2),
            "mean": (width,),
            "scale": (width,),
        }
        for name in need:
            if name != "gamma" and arrays[name].shape != shapes[name]:
                raise ValueError(f"array {name!r} has shape {arrays[name].shape}, not {shapes[name]}")
        if scaled and not np.all(arrays["scale"] > 0):
            raise ValueError("array 'scale' has a value <= 0")
        gamma = float(arrays["gamma"])
        if not gamma > 0:
            raise ValueError(f"gamma {gamma} is not > 0")
        rbf = RbfOvo(sv, gamma, W, arrays["b"], k)
        return cls(kind, classes, rbf, {n: arrays[n] for n in CAL[kind]}, arrays.get("mean"), arrays.get("scale"))
