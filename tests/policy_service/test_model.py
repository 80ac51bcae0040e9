"""The fitted policy as a train reply carries it (policy_service/model.py, rbf.py): an LCI's copy decides
exactly as the policy service does, and a model that does not fit the policy is refused by name."""

import json

import numpy as np
import pytest

from fleet.bus.messages import Array, MessageError, PolicyModel, TrainReply, decode, encode
from policy_service.classifiers import CalibratedSVC, CoupledSVC
from policy_service.model import MAX_NN, Params, decide, from_wire, to_wire
from policy_service.policy import fit
from policy_service.symmetry import resolve

NAMES = ["B1_d", "B1_a", "B2_d", "B2_a", "B3_d", "B3_a", "myBeaconID", "B1_full", "B2_full", "B3_full"]
ACTIONS = ("Forward", "Left", "Right", "Search", "Stop")
LOWS = (0.0, -1.8, 0.0, -1.8, 0.0, -1.8, -1.0, 0.0, 0.0, 0.0)
HIGHS = (4000.0, 1.8, 4000.0, 1.8, 4000.0, 1.8, 3.0, 1.0, 1.0, 1.0)
SPECS = [
    {
        "kind": "permute",
        "groups": [["B1_d", "B1_a", "B1_full"], ["B2_d", "B2_a", "B2_full"], ["B3_d", "B3_a", "B3_full"]],
        "index": "myBeaconID",
        "canonical": True,
    },
    {"kind": "mirror", "negate": ["B1_a", "B2_a", "B3_a"], "keep": 1.8, "swap": [["Left", "Right"]]},
]


def states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = rng.uniform(LOWS, HIGHS, (n, len(LOWS)))
    X[:, 6] = rng.integers(-1, 4, n)
    X[:, 7:] = rng.integers(0, 2, (n, 3))
    return X


def labels(X: np.ndarray) -> list[str]:
    """A rule to learn: stop at a full beacon, else turn towards beacon 1, else go."""
    out = []
    for x in X:
        if x[7] > 0.5:
            out.append("Stop")
        elif abs(x[1]) > 0.3:
            out.append("Left" if x[1] > 0 else "Right")
        else:
            out.append("Forward" if x[0] < 2000 else "Search")
    return out


def points(n: int, seed: int = 1) -> dict:
    X = states(n, seed)
    return {f"r:{i}": (list(map(float, x)), a) for i, (x, a) in enumerate(zip(X, labels(X)))}


def over_the_wire(model) -> PolicyModel:
    """Encoded and validated as a receiver does: the bytes a train reply carries."""
    reply = TrainReply(ok=True, points=model.points, version=model.version, model=to_wire(model))
    return decode(encode(reply), TrainReply.encoding(), TrainReply, "policy/robot1/train").model


VARIANTS = {
    "coupled": dict(estimator=CoupledSVC(), params={}),
    "calibrated": dict(estimator=CalibratedSVC(), params={}),
    "coupled, symmetries": dict(estimator=CoupledSVC(), params={"symmetries": resolve(SPECS, NAMES, list(ACTIONS))}),
    "calibrated, standard scaling, boundary thresholds": dict(
        estimator=CalibratedSVC(scaling="standard"), params={"boundary": True}
    ),
    "coupled, onehot": dict(estimator=CoupledSVC(), params={"onehot": ((6, (-1.0, 0.0, 1.0, 2.0, 3.0)),)}),
    "calibrated, novelty weights": dict(
        estimator=CalibratedSVC(), params={"novelty_weights": (1.0,) * 6 + (4.0, 1.0, 1.0, 1.0)}
    ),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_the_copy_an_lci_gets_decides_exactly_as_the_service(variant):
    v = VARIANTS[variant]
    params = Params(ACTIONS, LOWS, HIGHS, min_points=5, **v["params"])
    model = fit(points(80), 7, params, v["estimator"])
    assert model.replica is not None  # the service answers through the same arrays it ships
    copy = from_wire(over_the_wire(model), params)
    assert copy.estimator is None and copy.version == 7 and copy.points == 80
    asked = states(300, seed=2).tolist()
    mine, theirs = decide(copy, params, asked), decide(model, params, asked)
    assert mine == theirs  # to the bit: the same answers, confidences and distances
    assert sum(ok for *_, ok in mine) > 0 and sum(not ok for *_, ok in mine) > 0  # both kinds of answer
    # and the arrays are the classifier's own: scikit-learn's decision values give the same probabilities
    est = model.estimator
    Xn = params.normalise(np.asarray(asked))
    rep, est.replica_ = est.replica_, None
    try:
        assert np.allclose(est.predict_proba(Xn), rep.predict_proba(Xn), atol=1e-9)
    finally:
        est.replica_ = rep


def test_a_model_with_too_few_points_is_shipped_too():
    params = Params(ACTIONS, LOWS, HIGHS, min_points=10)
    for pts in ({}, dict(list(points(5).items()))):
        model = fit(pts, 3, params, CoupledSVC())
        msg = over_the_wire(model)
        assert msg.kind == "none" and msg.classes == []
        copy = from_wire(msg, params)
        asked = states(5, seed=3).tolist()
        assert decide(copy, params, asked) == decide(model, params, asked)
        assert all(a is None and not ok for a, _, _, ok in decide(copy, params, asked))
    assert decide(from_wire(over_the_wire(fit({}, 0, params, CoupledSVC())), params), params, asked)[0][2] == MAX_NN


def test_a_model_that_does_not_fit_the_policy_is_refused_by_name():
    params = Params(ACTIONS, LOWS, HIGHS, min_points=5)
    good = over_the_wire(fit(points(60), 1, params, CoupledSVC()))

    def altered(**arrays) -> PolicyModel:
        m = good.model_copy(deep=True)
        for name, a in arrays.items():
            if a is None:
                del m.arrays[name]
            else:
                m.arrays[name] = Array.of(a)
        return m

    W = good.arrays["W"].value()
    cases = {
        "array 'W' has shape": altered(W=W[:, :-1]),
        "array 'sv' is missing": altered(sv=None),
        "array 'X' must have shape": altered(X=np.zeros((3, 4))),
        "array 'platt' has 1 dimensions": altered(platt=np.zeros(10)),
        "gamma -1.0 is not > 0": altered(gamma=np.asarray(-1.0)),
        "arrays \\['cal_a'\\] are not part of a coupled classifier": altered(cal_a=np.zeros(5)),
    }
    for why, msg in cases.items():
        with pytest.raises(ValueError, match=why):
            from_wire(msg, params)
    with pytest.raises(ValueError, match="not actions of this policy"):
        from_wire(good.model_copy(update={"classes": ["Forward", "Left", "Right", "Search", "Jump"]}), params)
    with pytest.raises(ValueError, match="'weights' does not match"):
        from_wire(good, Params(ACTIONS, LOWS, HIGHS, novelty_weights=(1.0,) * 10))
    # the bytes themselves: too few for the shape, not base64, a number that is not finite
    short = good.model_copy(deep=True)
    short.arrays["b"] = Array(shape=[10], data=Array.of(np.zeros(9)).data)
    with pytest.raises(ValueError, match="array 'b': 72 bytes for shape \\[10\\]"):
        from_wire(short, params)
    bad = good.model_copy(deep=True)
    bad.arrays["b"] = Array(shape=[1], data="%%%")
    with pytest.raises(ValueError, match="array 'b': not base64"):
        from_wire(bad, params)
    nan = good.model_copy(deep=True)
    nan.arrays["b"] = Array.of(np.full(10, np.nan))
    with pytest.raises(ValueError, match="array 'b': holds a number that is not finite"):
        from_wire(nan, params)
    # and the message's own checks on receipt: a confidence threshold above 1 never reaches from_wire
    raw = json.loads(encode(TrainReply(ok=True, model=good)))
    raw["model"]["tau_conf"]["Left"] = 3.0
    with pytest.raises(MessageError, match="model.tau_conf.Left"):
        decode(json.dumps(raw).encode(), TrainReply.encoding(), TrainReply, "policy/robot1/train")


def test_a_classifier_with_no_arrays_to_ship_answers_only_in_the_service():
    from sklearn.linear_model import LogisticRegression

    params = Params(ACTIONS, LOWS, HIGHS, min_points=5)
    model = fit(points(60), 2, params, LogisticRegression(max_iter=500))
    assert model.replica is None and to_wire(model) is None  # the LCI then asks the service every time
    assert len(decide(model, params, states(3, seed=4).tolist())) == 3
