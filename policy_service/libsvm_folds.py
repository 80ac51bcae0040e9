"""The folds' SVM fits straight through libsvm (``fold_decision``), for the classifiers'
out-of-fold decision values (policy_service/classifiers.py, switched by its ``DIRECT``).
"""

from __future__ import annotations

import numpy as np
from sklearn.svm import SVC, _libsvm
from sklearn.utils import check_random_state
from sklearn.utils.multiclass import _ovr_decision_function


def direct_ok(svc: SVC) -> bool:
    """Whether ``fold_decision`` computes exactly what scikit-learn's SVC would for this one: an RBF
    C-SVC with no class weights and no probability estimates."""
    return (
        type(svc) is SVC
        and svc.kernel == "rbf"
        and svc.class_weight is None
        and svc.probability in (False, "deprecated")
        and (svc.gamma in ("scale", "auto") or isinstance(svc.gamma, (int, float)))
    )


def fold_decision(svc: SVC, X: np.ndarray, y: np.ndarray, Xt: np.ndarray) -> np.ndarray:
    """``svc.fit(X, y).decision_function(Xt)``, the same numbers, for a dense float X and an SVC that
    ``direct_ok`` accepts: the calls scikit-learn 1.9's SVC makes into libsvm (``BaseLibSVM.fit``,
    ``BaseSVC._validate_targets``, ``_dense_fit``, ``_dense_decision_function``, the binary sign flip
    and the ovr voting of ``BaseSVC.decision_function``), with the same arguments, without its input and
    target validation and estimator bookkeeping: ~2/3 of a fit's time at a few dozen points, and the
    fit is on a lockstep tick's path (benchmarks/decision_trace.py). The folds' SVMs are thrown away,
    so no SVC object is needed; tests/policy_service/test_classifiers.py checks the numbers are equal."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    classes, yi = np.unique(np.asarray(y), return_inverse=True)
    if len(classes) < 2:
        raise ValueError(f"The number of classes has to be greater than one; got {len(classes)} class")
    gamma = _gamma(svc, X)
    model = _fit(svc, X, yi, len(classes), gamma)
    dec = _decision(svc, model, Xt, gamma)
    if len(classes) == 2:
        return -dec.ravel()
    if svc.decision_function_shape == "ovr":
        return _ovr_decision_function(dec < 0, -dec, len(classes))
    return dec


def _gamma(svc: SVC, X: np.ndarray) -> float:
    """The RBF kernel's gamma, as ``BaseLibSVM.fit`` resolves "scale" and "auto"."""
    if svc.gamma == "scale":
        var = X.var()
        gamma = 1.0 / (X.shape[1] * var) if var != 0 else 1.0
    elif svc.gamma == "auto":
        gamma = 1.0 / X.shape[1]
    else:
        gamma = svc.gamma
    return gamma


def _fit(svc: SVC, X: np.ndarray, yi: np.ndarray, n_classes: int, gamma: float) -> tuple:
    """``_dense_fit``'s call into libsvm; the fitted model as ``_libsvm.decision_function`` takes it
    (support, support vectors, n_support, dual coefficients, intercepts, prob_a, prob_b)."""
    seed = check_random_state(svc.random_state).randint(np.iinfo("i").max)
    _libsvm.set_verbosity_wrap(svc.verbose)
    support, sv, n_support, dual_coef, intercept, prob_a, prob_b, _status, _iters = _libsvm.fit(
        X,
        np.asarray(yi, dtype=np.float64, order="C"),
        svm_type=0,
        sample_weight=np.asarray([], dtype=np.float64),
        class_weight=np.ones(n_classes, dtype=np.float64, order="C"),
        kernel="rbf",
        C=svc.C,
        nu=svc.nu,
        probability=False,
        degree=svc.degree,
        shrinking=svc.shrinking,
        tol=svc.tol,
        cache_size=svc.cache_size,
        coef0=svc.coef0,
        gamma=gamma,
        epsilon=svc.epsilon,
        max_iter=svc.max_iter,
        random_seed=seed,
    )
    if not (np.isfinite(intercept).all() and np.isfinite(dual_coef).all()):
        raise ValueError(
            "The dual coefficients or intercepts are not finite. The input data may contain large "
            "values and need to be preprocessed."
        )
    return support, sv, n_support, dual_coef, intercept, prob_a, prob_b


def _decision(svc: SVC, model: tuple, Xt: np.ndarray, gamma: float) -> np.ndarray:
    """``_dense_decision_function``'s call into libsvm: the one-against-one decision values of ``Xt``."""
    return _libsvm.decision_function(
        np.ascontiguousarray(Xt, dtype=np.float64),
        *model,
        svm_type=0,
        kernel="rbf",
        degree=svc.degree,
        cache_size=svc.cache_size,
        coef0=svc.coef0,
        gamma=gamma,
    )
