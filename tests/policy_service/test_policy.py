import math

import numpy as np
import pytest
from sklearn.svm import SVC

from policy_service.classifiers import CalibratedSVC, make_classifier
from policy_service.model import confident, nearest_distance
from policy_service.policy import Dataset, Params, fit
from policy_service.thresholds import distance_threshold, misclassified_confidence, nn_distances


def test_nn_distances_and_distance_threshold():
    X = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])
    assert nn_distances(X).tolist() == pytest.approx([5.0, 1.0, 1.0])
    assert distance_threshold(X, 3.0) == pytest.approx(3.0 * 7.0 / 3.0)
    assert distance_threshold(X[:1], 3.0) == 0.0
    assert nearest_distance(X, np.array([[0.0, 1.0]])).tolist() == pytest.approx([1.0])
    assert math.isinf(nearest_distance(np.zeros((0, 2)), np.array([[0.0, 1.0]]))[0])


def test_confidence_threshold_is_mean_confidence_of_wrong_predictions():
    y_true = np.array(["A", "A", "B", "B", "C"])
    y_pred = np.array(["A", "B", "B", "A", "A"])
    conf = np.array([0.9, 0.6, 0.8, 0.7, 0.5])
    t = misclassified_confidence(y_true, y_pred, conf, ["A", "B", "C"], no_error=0.42)
    assert t["A"] == pytest.approx((0.7 + 0.5) / 2)
    assert t["B"] == pytest.approx(0.6)
    assert t["C"] == 0.42  # never predicted wrongly


def test_confident_execution_rule():
    tau = {"A": 0.7}
    assert confident("A", 0.7, 0.1, tau, 0.1)
    assert not confident("A", 0.69, 0.1, tau, 0.1)
    assert not confident("A", 0.99, 0.11, tau, 0.1)
    assert not confident("B", 0.99, 0.0, tau, 0.1)  # unknown action: threshold 1.0
    assert not confident(None, 1.0, 0.0, tau, 1.0)


def _blobs(k=3, n=90, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.random((k, 4)) * 4
    y = np.array([f"a{i % k}" for i in range(n)])
    X = centres[[i % k for i in range(n)]] + rng.normal(0, 0.3, (n, 4))
    return X, y


@pytest.mark.parametrize("k", [2, 3, 5])
def test_fast_decision_path_matches_scikit_learn(k):
    X, y = _blobs(k)
    m = CalibratedSVC().fit(X, y)
    assert m.replica_ is not None
    ref = SVC(kernel="rbf", C=m.C, gamma="scale", decision_function_shape="ovr", random_state=0).fit(X, y)
    d = ref.decision_function(X[:20])
    d = np.column_stack([-d, d]) if d.ndim == 1 else d
    assert np.allclose(m.decision(X[:20]), d, atol=1e-6)
    p = m.predict_proba(X)
    assert np.allclose(p.sum(axis=1), 1.0)
    assert (m.predict(X) == y).mean() > 0.9
    assert m.oof_proba_.shape == (len(y), k)


def test_a_class_seen_once_is_handled():
    X, y = _blobs(3, 30)
    y = y.astype(object)
    y[0] = "rare"
    m = CalibratedSVC().fit(X, y)
    assert "rare" in m.classes_


def test_any_predict_proba_classifier_by_dotted_path():
    est = make_classifier("sklearn.neighbors.KNeighborsClassifier", {"n_neighbors": 3})
    P = Params(actions=("a0", "a1", "a2"), lows=(0,) * 4, highs=(5,) * 4, min_points=5)
    X, y = _blobs(3)
    model = fit({str(i): (list(x), lab) for i, (x, lab) in enumerate(zip(X, y))}, 1, P, est)
    rows = model.query(P.normalise(X[:5]))
    assert [r[0] for r in rows] == list(y[:5])
    with pytest.raises(ValueError, match="predict_proba"):
        make_classifier("sklearn.svm.LinearSVC", {})


def test_policy_with_little_data_requests_everything():
    P = Params(actions=("a0", "a1"), lows=(0, 0), highs=(1, 1), min_points=10)
    m = fit({"1": ([0.1, 0.1], "a0"), "2": ([0.9, 0.9], "a1")}, 1, P, CalibratedSVC())
    assert all(not r[3] for r in m.query(np.array([[0.1, 0.1]])))
    assert fit({}, 0, P, CalibratedSVC()).query(np.array([[0.5, 0.5]]))[0][0] is None


def test_dataset_ids_make_resends_idempotent():
    d = Dataset()
    d.apply([("r1:1", [0.0], "a"), ("r1:2", [1.0], "b")], [], ("a", "b"))
    d.apply([("r1:1", [0.0], "a")], ["r1:2"], ("a", "b"))
    assert sorted(d.points) == ["r1:1"]
    with pytest.raises(ValueError, match="'z'"):
        d.apply([("r1:3", [0.0], "z")], [], ("a", "b"))


def test_boundary_thresholds_are_per_pair_of_best_and_runner_up():
    from policy_service.policy import boundary_thresholds

    y = np.array(["A", "B", "A", "C"])
    best = np.array(["B", "B", "C", "C"])
    second = np.array(["A", "A", "A", "B"])
    conf = np.array([0.6, 0.9, 0.7, 0.8])
    t = boundary_thresholds(y, best, second, conf, no_error=0.4)
    assert t == {"A|B": 0.6, "A|C": 0.7, "*": 0.4}


def test_coupling_recovers_consistent_pairwise_probabilities():
    from policy_service.rbf import couple

    p = np.array([[0.6, 0.3, 0.1], [0.2, 0.2, 0.6]])
    r = p[:, :, None] / (p[:, :, None] + p[:, None, :])  # r_ij = p_i / (p_i + p_j)
    assert np.allclose(couple(r), p, atol=1e-9)


def test_platt_sigmoid_is_finite_on_separated_values():
    from policy_service.classifiers import platt

    f = np.array([-3.0, -2.0, -1.5, 1.0, 2.0, 4.0])
    a, b = platt(f, f < 0)  # P(target | f) = 1 / (1 + exp(a f + b)): negative f is the target
    assert np.isfinite(a) and np.isfinite(b) and a > 0
    p = 1 / (1 + np.exp(a * f + b))
    assert (p[f < 0] > 0.5).all() and (p[f > 0] < 0.5).all()


@pytest.mark.parametrize("k", [2, 3, 5])
def test_coupled_svc_probabilities_follow_the_margin(k):
    from policy_service.classifiers import CoupledSVC
    from policy_service.rbf import coupled, toward_first

    X, y = _blobs(k, 150, seed=1)
    m = CoupledSVC().fit(X, y)
    assert m.replica_ is not None
    p = m.predict_proba(X)
    assert np.allclose(p.sum(axis=1), 1.0) and (p >= 0).all()
    assert (m.predict(X) == y).mean() > 0.9
    assert m.oof_proba_.shape == (len(y), k)
    # the fast path is scikit-learn's own one-against-one decision, coupled the same way
    ref = coupled(toward_first(m.svc_.decision_function(X[:20])), m.platt_, k)
    assert np.allclose(p[:20], ref, atol=1e-9)
    # far from every blob centre's neighbours, between two classes, the confidence drops
    centres = np.array([X[y == c].mean(axis=0) for c in m.classes_])
    mid = (centres[0] + centres[1]) / 2
    assert m.predict_proba(mid[None])[0].max() < p[np.argmin(np.linalg.norm(X - centres[0], axis=1))].max()


def test_coupled_svc_wrong_answers_are_less_sure_than_right_ones():
    """The reason for the coupling: on overlapping classes the out-of-fold confidence of a wrong answer
    is clearly lower than that of a right one (CalibratedSVC, one sigmoid per class on vote counts: 0.79
    against 0.97 on this data, and no gap at all on beacon homing logs; CoupledSVC: 0.56 against 0.99)."""
    from policy_service.classifiers import CoupledSVC

    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (300, 3))
    y = np.where(X[:, 0] > 0.15, "L", np.where(X[:, 0] < -0.15, "R", "F"))
    m = CoupledSVC().fit(X, y)
    conf = m.oof_proba_.max(axis=1)
    right = m.classes_[m.oof_proba_.argmax(axis=1)] == y
    assert (~right).sum() >= 5
    assert np.median(conf[~right]) < np.median(conf[right]) - 0.1


def test_precision_thresholds_are_the_lowest_confidence_with_few_errors_above():
    from policy_service.thresholds import precision_thresholds

    y_pred = np.array(["A"] * 10 + ["B"] * 3)
    conf = np.array([0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5, 0.9, 0.8, 0.7])
    y_true = np.array(["A"] * 7 + ["B", "B", "A"] + ["B"] * 3)  # A's errors at 0.6 and 0.55 only
    t = precision_thresholds(y_true, y_pred, conf, ["A", "B", "C"], max_error=0.2, no_error=0.5)
    assert t["A"] == 0.5  # the 10 most confident have 2 errors: 20 %
    assert precision_thresholds(y_true, y_pred, conf, ["A"], max_error=0.1, no_error=0.5)["A"] == 0.65
    assert t["B"] == 0.5 and t["C"] == 0.5  # never wrong: no_error
    worst = precision_thresholds(np.array(["B", "A"]), np.array(["A", "A"]), np.array([0.9, 0.8]), ["A"], 0.1, 0.5)
    assert worst["A"] > 0.9  # its most confident answer is wrong: nothing predicted A is confident


def test_discrete_novelty_makes_an_unseen_discrete_value_novel():
    actions = ("a", "b")
    base = dict(actions=actions, lows=(0.0, 0.0), highs=(1.0, 6.0), dist_multiplier=3.0, min_points=2)
    pts = {f"p{i}": ([i / 12, 0.0], "a" if i < 6 else "b") for i in range(12)}
    plain = fit(pts, 1, Params(**base), CalibratedSVC())
    weighted = fit(pts, 1, Params(**base, novelty_weights=(1.0, 6.0)), CalibratedSVC())
    q = Params(**base).normalise([[0.25, 1.0]])  # a count of 1, never seen: 1/6 of its range away
    assert plain.query(q)[0][2] < plain.tau_dist  # within tau_dist: not novel
    assert weighted.query(q)[0][2] == pytest.approx(1.0) and weighted.query(q)[0][2] > weighted.tau_dist
    assert weighted.tau_dist == pytest.approx(plain.tau_dist)  # the data's own spacing is unchanged


def test_standard_scaling_is_an_option_of_the_svms():
    from policy_service.classifiers import CoupledSVC

    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(0, 1, 60), rng.integers(0, 2, 60) / 6.0])  # a bit that moves 1/6
    y = np.where(X[:, 1] > 0.05, "b", "a")
    for est in (CoupledSVC(scaling="standard"), CalibratedSVC(scaling="standard")):
        est.fit(X, y)
        assert (est.predict(X) == y).all()
        assert np.allclose(est.mean_, X.mean(axis=0))
    with pytest.raises(ValueError, match="scaling 'x'"):
        CoupledSVC(scaling="x").fit(X, y)
