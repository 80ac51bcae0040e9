"""policy_service.libsvm_folds.fold_decision: the folds' SVMs straight through libsvm give exactly the
numbers scikit-learn's SVC gives (the fit is on a lockstep tick's path; what is learned must not move)."""

import numpy as np
import pytest
from sklearn.svm import SVC

from policy_service import classifiers
from policy_service.classifiers import CalibratedSVC, CoupledSVC
from policy_service.libsvm_folds import direct_ok, fold_decision


def data(n, k, d, seed):
    rng = np.random.default_rng(seed)
    X = rng.random((n, d))
    y = np.array([f"a{i}" for i in range(k)])[np.argmax(X[:, :k] + 0.3 * rng.random((n, k)), axis=1)]
    return X, y


@pytest.mark.parametrize("k", [2, 3, 5])
@pytest.mark.parametrize("shape", ["ovr", "ovo"])
@pytest.mark.parametrize("gamma", ["scale", "auto", 3.0])
def test_fold_decision_equals_scikit_learn(k, shape, gamma):
    for seed in range(4):
        X, y = data(40 + 7 * seed, k, 6, seed)
        if len(np.unique(y)) < 2:
            continue
        svc = SVC(kernel="rbf", C=1000.0, gamma=gamma, decision_function_shape=shape, random_state=0)
        assert direct_ok(svc)
        want = SVC(**svc.get_params()).fit(X[:30], y[:30]).decision_function(X[30:])
        assert np.array_equal(fold_decision(svc, X[:30], y[:30], X[30:]), want)


def test_only_what_it_computes_exactly_goes_direct():
    assert not direct_ok(SVC(kernel="linear"))
    assert not direct_ok(SVC(class_weight="balanced"))
    assert direct_ok(SVC())


@pytest.mark.parametrize("cls", [CalibratedSVC, CoupledSVC])
def test_classifiers_learn_the_same_either_way(cls, monkeypatch):
    for seed, (n, k) in enumerate([(12, 2), (25, 3), (40, 5), (9, 4)]):
        X, y = data(n, k, 10, seed)
        monkeypatch.setattr(classifiers, "DIRECT", False)
        old = cls().fit(X, y)
        monkeypatch.setattr(classifiers, "DIRECT", True)
        new = cls().fit(X, y)
        assert np.array_equal(old.oof_proba_, new.oof_proba_)
        assert np.array_equal(old.predict_proba(X), new.predict_proba(X))
