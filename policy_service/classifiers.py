"""Classifiers with ``predict_proba``: multiclass RBF SVMs, one-against-one, as in the papers, with
probability estimates from cross-validated decision values (scikit-learn 1.9 deprecates
``SVC(probability=True)``, so it is explicit here). ``CalibratedSVC`` (the shipped default): one Platt
sigmoid per class on the voting decision values. ``CoupledSVC``: what libsvm's ``-b 1`` does, a Platt
sigmoid per pair coupled into class probabilities (docs/results/classifier.md compares them).

Both keep their out-of-fold probabilities (``oof_proba_``), so the CBA confidence thresholds come from
the same cross-validation instead of a second one: k+1 SVM fits per retrain.
"""

from __future__ import annotations

import numpy as np
from sklearn import config_context
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold
from sklearn.svm import SVC

from fleet.dotted import resolve_dotted

from .libsvm_folds import direct_ok, fold_decision
from .rbf import RbfOvo, Replica, calibrated, coupled, ovr, pairs, toward_first


def _lean():
    """scikit-learn without its parameter validation and finiteness checks: the inputs here are
    checked once by the policy (finite floats, known labels); the numbers are the same."""
    return config_context(assume_finite=True, skip_parameter_validation=True)


def _folds(X: np.ndarray, y: np.ndarray, cv: int, random_state: int):
    """The data for the out-of-fold decision values and its split: a class seen once is duplicated
    (libsvm faces the same problem and copes internally) and the fold count shrinks to the smallest
    class, so every fold holds every class."""
    classes, counts = np.unique(y, return_counts=True)
    Xf, yf = X, y
    rare = classes[counts < 2]
    if len(rare):
        extra = np.isin(y, rare)
        Xf, yf = np.vstack([X, X[extra]]), np.concatenate([y, y[extra]])
        counts = np.unique(yf, return_counts=True)[1]
    folds = int(max(2, min(cv, counts.min())))
    return classes, Xf, yf, StratifiedKFold(n_splits=folds, shuffle=True, random_state=random_state)


DIRECT = True  # the folds' fits straight through libsvm (``fold_decision``); False: through scikit-learn's SVC


class _RbfSVM(ClassifierMixin, BaseEstimator):
    """What both SVM classifiers share: their parameters and predict (the most probable class)."""

    def __init__(
        self, C: float = 1000.0, gamma: str | float = "scale", cv: int = 3, random_state: int = 0, scaling: str = "none"
    ):
        self.C = C
        self.gamma = gamma
        self.cv = cv
        self.random_state = random_state
        self.scaling = scaling  # none: the inputs as given (the policy's range-normalised features) | standard

    def predict(self, X):
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]

    def _fit_scaling(self, X: np.ndarray) -> None:
        """``scaling = "standard"``: each feature to zero mean and unit variance over the training
        points (a constant feature keeps its scale), so a discrete feature whose steps are small against
        its declared range (a count, an id) weighs in the RBF distance as much as a real one."""
        if self.scaling not in ("none", "standard"):
            raise ValueError(f"scaling {self.scaling!r}: choose none or standard")
        if self.scaling == "standard":
            sd = X.std(axis=0)
            self.mean_, self.scale_ = X.mean(axis=0), np.where(sd > 1e-9, sd, 1.0)
        else:
            self.mean_, self.scale_ = None, None

    def _scaled(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        return X if self.mean_ is None else (X - self.mean_) / self.scale_

    def _out_of_fold(self, X, y):
        """(X, y, classes, the fold labels, out-of-fold decision values of ``self._svc()``); X as the
        SVM sees it (after ``scaling``)."""
        X = np.asarray(X, dtype=float)
        self._fit_scaling(X)
        X = self._scaled(X)
        y = np.asarray(y)
        classes, Xf, yf, split = _folds(X, y, self.cv, self.random_state)
        if len(classes) < 2:
            raise ValueError(f"{type(self).__name__} needs at least 2 classes, got {list(classes)}")
        # what cross_val_predict(method="decision_function") computes, without its per-fold clone and
        # checks: a fit costs ~3x less at a few hundred points (the fit is on a lockstep tick's path)
        dec = None
        with _lean():
            for train, test in split.split(Xf, yf):
                svc = self._svc()
                if DIRECT and direct_ok(svc):
                    d = fold_decision(svc, Xf[train], yf[train], Xf[test])
                else:
                    d = svc.fit(Xf[train], yf[train]).decision_function(Xf[test])
                if dec is None:
                    dec = np.empty((len(yf),) + d.shape[1:])
                dec[test] = d
        return X, y, classes, yf, dec


class CalibratedSVC(_RbfSVM):
    """RBF SVC (one-against-one voting, ovr-shaped decision values) + per-class sigmoid calibration.

    A class seen once is duplicated for the folds (libsvm faces the same problem and copes
    internally); the fold count shrinks to the smallest class so every fold holds every class.
    """

    def _svc(self) -> SVC:
        return SVC(
            kernel="rbf", C=self.C, gamma=self.gamma, decision_function_shape="ovr", random_state=self.random_state
        )

    def fit(self, X, y):
        X, y, classes, yf, dec = self._out_of_fold(X, y)
        n = len(y)
        oof = ovr(dec)
        self.classes_ = classes
        self.calibrators_ = []
        for j, c in enumerate(classes):
            lr = LogisticRegression(C=1e4)
            lr.fit(oof[:, j : j + 1], (yf == c).astype(int))
            self.calibrators_.append(lr)
        self.cal_a_ = np.array([c.coef_[0, 0] for c in self.calibrators_])
        self.cal_b_ = np.array([c.intercept_[0] for c in self.calibrators_])
        self.oof_proba_ = calibrated(oof, self.cal_a_, self.cal_b_)[:n]  # the original points only
        with _lean():
            self.svc_ = self._svc().fit(X, y)
        self.replica_ = _replica(self, "calibrated", {"cal_a": self.cal_a_, "cal_b": self.cal_b_}, X)
        return self

    def decision(self, X) -> np.ndarray:
        X = self._scaled(X)
        return self.replica_.rbf(X) if self.replica_ is not None else ovr(self.svc_.decision_function(X))

    def predict_proba(self, X):
        if self.replica_ is not None:
            return self.replica_.predict_proba(X)
        return calibrated(self.decision(X), self.cal_a_, self.cal_b_)


def _replica(clf, kind: str, cal: dict, X: np.ndarray) -> Replica | None:
    """The fitted classifier as arrays (what answers its queries, and what an LCI can hold a copy of),
    checked against scikit-learn's own decision values on a few training points ``X`` (as the SVM
    sees them); None if they disagree (a layout this code does not know: then scikit-learn answers)."""
    svc = clf.svc_
    rep = Replica(kind, svc.classes_, rbf_of(svc), cal, clf.mean_, clf.scale_)
    probe = X[: min(len(X), 8)]
    ref = svc.decision_function(probe)
    mine = rep.rbf(probe) if kind == "calibrated" else rep.rbf.pairwise(probe)
    ref = ovr(ref) if kind == "calibrated" else ref.reshape(len(probe), -1)
    return rep if np.allclose(mine, ref, atol=1e-6) else None


def platt(f: np.ndarray, target: np.ndarray, iters: int = 100) -> tuple[float, float]:
    """Platt's sigmoid P(target | f) = 1 / (1 + exp(A f + B)), fitted as libsvm does (Lin, Lin & Weng
    2007): Newton's method with backtracking on targets smoothed by the class priors, so a perfectly
    separated pair gets a steep but finite sigmoid."""
    f = np.asarray(f, dtype=float)
    pos = np.asarray(target, dtype=bool)
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    t = np.where(pos, (n_pos + 1.0) / (n_pos + 2.0), 1.0 / (n_neg + 2.0))
    a, b = 0.0, float(np.log((n_neg + 1.0) / (n_pos + 1.0)))
    sigma, eps = 1e-12, 1e-5

    def loss(a, b):
        z = f * a + b
        with np.errstate(over="ignore"):  # np.where computes both branches; the one it takes is finite
            return float(np.sum(np.where(z >= 0, t * z + np.log1p(np.exp(-z)), (t - 1) * z + np.log1p(np.exp(z)))))

    fval = loss(a, b)
    for _ in range(iters):
        z = f * a + b
        p = np.where(
            z >= 0,
            np.exp(-np.clip(z, 0, None)) / (1 + np.exp(-np.clip(z, 0, None))),
            1 / (1 + np.exp(np.clip(z, None, 0))),
        )
        q = 1 - p
        d2 = p * q
        h11, h22, h21 = sigma + np.sum(f * f * d2), sigma + np.sum(d2), np.sum(f * d2)
        d1 = t - p
        g1, g2 = np.sum(f * d1), np.sum(d1)
        if abs(g1) < eps and abs(g2) < eps:
            break
        det = h11 * h22 - h21 * h21
        da, db = -(h22 * g1 - h21 * g2) / det, -(-h21 * g1 + h11 * g2) / det
        gd = g1 * da + g2 * db
        step = 1.0
        while step >= 1e-10:
            na, nb = a + step * da, b + step * db
            nf = loss(na, nb)
            if nf < fval + 1e-4 * step * gd:
                a, b, fval = na, nb, nf
                break
            step /= 2
        else:
            break
    return a, b


class CoupledSVC(_RbfSVM):
    """The papers' classifier as libsvm computes it with ``-b 1``: an RBF SVC, one-against-one; each
    pair's decision value Platt-calibrated on out-of-fold values of that pair's points; the pairwise
    probabilities coupled into class probabilities (Wu, Lin & Weng). Unlike ``CalibratedSVC`` (one
    sigmoid per class on one-against-one vote counts, whose probabilities crowd into a narrow band so a
    wrong answer looks as sure as a right one), the confidence follows each pair's margin.
    Keeps its out-of-fold probabilities (``oof_proba_``) for the CBA thresholds, as ``CalibratedSVC``."""

    def _svc(self) -> SVC:
        return SVC(
            kernel="rbf", C=self.C, gamma=self.gamma, decision_function_shape="ovo", random_state=self.random_state
        )

    def fit(self, X, y):
        X, y, classes, yf, dec = self._out_of_fold(X, y)
        n = len(y)
        oof = toward_first(dec)
        k = len(classes)
        self.classes_ = classes
        self.pairs_ = pairs(k)
        ab = []
        for p, (i, j) in enumerate(self.pairs_):
            m = (yf == classes[i]) | (yf == classes[j])
            ab.append(platt(oof[m, p], yf[m] == classes[i]))
        self.platt_ = np.array(ab)  # (pairs, 2): P(i | i or j) = 1 / (1 + exp(A f + B))
        self.oof_proba_ = coupled(oof, self.platt_, k)[:n]
        with _lean():
            self.svc_ = self._svc().fit(X, y)
        self.replica_ = _replica(self, "coupled", {"platt": self.platt_}, X)
        return self

    def predict_proba(self, X):
        if self.replica_ is not None:
            return self.replica_.predict_proba(X)
        X = self._scaled(X)
        dec = self.svc_.decision_function(X)
        return coupled(toward_first(dec), self.platt_, len(self.classes_))


def rbf_of(svc: SVC) -> RbfOvo:
    """A fitted scikit-learn SVC's one-against-one decision as arrays: one weight row per pair over all
    support vectors (~10x less overhead per single-row query than ``decision_function``)."""
    k = len(svc.classes_)
    starts = np.concatenate([[0], np.cumsum(svc.n_support_)])
    coef = svc.dual_coef_
    W = np.zeros((len(pairs(k)), len(svc.support_vectors_)))
    for p, (i, j) in enumerate(pairs(k)):
        W[p, starts[i] : starts[i + 1]] = coef[j - 1, starts[i] : starts[i + 1]]
        W[p, starts[j] : starts[j + 1]] = coef[i, starts[j] : starts[j + 1]]
    return RbfOvo(np.asarray(svc.support_vectors_, dtype=float), svc._gamma, W, np.asarray(svc.intercept_), k)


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
