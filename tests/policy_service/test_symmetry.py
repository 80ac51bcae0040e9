"""policy.symmetries (policy_service/symmetry.py) and policy.onehot: pure logic on plain numbers."""

import numpy as np
import pytest

from policy_service.policy import Params, fit
from policy_service.symmetry import Mirror, Permute, augment, resolve

NAMES = ["B1_d", "B1_a", "B2_d", "B2_a", "B3_d", "B3_a", "myBeaconID", "B1_full", "B2_full", "B3_full"]
ACTIONS = ["Forward", "Left", "Right", "Search", "Stop"]
SPECS = [
    {
        "kind": "permute",
        "groups": [["B1_d", "B1_a", "B1_full"], ["B2_d", "B2_a", "B2_full"], ["B3_d", "B3_a", "B3_full"]],
        "index": "myBeaconID",
    },
    {"kind": "mirror", "negate": ["B1_a", "B2_a", "B3_a"], "keep": 1.8, "swap": [["Left", "Right"]]},
]


def test_resolve_names_to_indices_and_refuses_what_is_wrong():
    p, m = resolve(SPECS, NAMES, ACTIONS)
    assert p == Permute(((0, 1, 7), (2, 3, 8), (4, 5, 9)), 6)
    assert m == Mirror((1, 3, 5), 1.8, (("Left", "Right"),))
    with pytest.raises(ValueError, match="not a feature"):
        resolve([{"kind": "mirror", "negate": ["B1_a", "nope"]}], NAMES, ACTIONS)
    with pytest.raises(ValueError, match="same length"):
        resolve([{"kind": "permute", "groups": [["B1_d"], ["B2_d", "B2_a"]]}], NAMES, ACTIONS)
    with pytest.raises(ValueError, match="swap"):
        resolve([{"kind": "mirror", "negate": ["B1_a"], "swap": [["Left", "Jump"]]}], NAMES, ACTIONS)
    with pytest.raises(ValueError, match="kind"):
        resolve([{"kind": "rotate", "negate": ["B1_a"]}], NAMES, ACTIONS)
    with pytest.raises(ValueError, match="unknown keys"):
        resolve([{"kind": "mirror", "negate": ["B1_a"], "extra": 1}], NAMES, ACTIONS)
    assert resolve([], NAMES, ACTIONS) == ()
    assert resolve(SPECS, ["Bell", "CalledAIBOs"], ACTIONS) == ()  # another robot's space: none of its names


def test_one_label_stands_for_its_images_under_permutation_and_mirror():
    # beacon 1 in view 0.5 rad to the left, at beacon 2 (full): turn Left towards beacon 1
    x = [1000.0, 0.5, 300.0, 1.8, 4000.0, 1.8, 2.0, 0.0, 1.0, 0.0]
    X, y = augment([x], ["Left"], resolve(SPECS, NAMES, ACTIONS))
    assert X[0].tolist() == x and y[0] == "Left"  # the original first
    assert len(X) == 12  # 3! orders of the beacons, each with and without the mirror
    rows = {(tuple(r), a) for r, a in zip(X.tolist(), y)}
    # beacons 1 and 2 exchanged: beacon 2 in view, at beacon 1, which is full
    assert ((300.0, 1.8, 1000.0, 0.5, 4000.0, 1.8, 1.0, 1.0, 0.0, 0.0), "Left") in rows
    # the mirror: the beacon 0.5 rad to the right, Right; the out-of-view sentinel 1.8 kept
    assert ((1000.0, -0.5, 300.0, 1.8, 4000.0, 1.8, 2.0, 0.0, 1.0, 0.0), "Right") in rows
    # an index of no object (-1: at no beacon) is not renamed
    X2, _ = augment(
        [[4000.0, 1.8, 4000.0, 1.8, 4000.0, 1.8, -1.0, 0.0, 0.0, 0.0]], ["Search"], resolve(SPECS, NAMES, ACTIONS)
    )
    assert X2.tolist() == [[4000.0, 1.8, 4000.0, 1.8, 4000.0, 1.8, -1.0, 0.0, 0.0, 0.0]]  # its images are itself


def test_no_symmetries_leave_the_points_as_they_are():
    X, y = augment([[1.0, 2.0]], ["a"], ())
    assert X.tolist() == [[1.0, 2.0]] and list(y) == ["a"]


def test_onehot_gives_an_id_one_column_per_value():
    P = Params(actions=("a", "b"), lows=(0.0, -1.0), highs=(10.0, 3.0), onehot=((1, (-1.0, 0.0, 1.0, 2.0, 3.0)),))
    assert P.width == 6
    assert P.normalise([[5.0, 2.0], [0.0, -1.0]]).tolist() == [[0.5, 0, 0, 0, 1, 0], [0.0, 1, 0, 0, 0, 0]]


def test_fit_with_symmetries_learns_the_unseen_beacon_and_side():
    rng = np.random.default_rng(0)
    pts = {}
    for i in range(30):  # beacon 1 only, on the left only: centred -> Forward, off to the left -> Left
        a = float(rng.uniform(0.0, 0.7))
        pts[f"p{i}"] = (
            [float(rng.uniform(500, 3500)), a, 4000.0, 1.8, 4000.0, 1.8, -1.0, 0.0, 0.0, 0.0],
            "Left" if a > 0.2 else "Forward",
        )
    lows = (0.0, -1.8, 0.0, -1.8, 0.0, -1.8, -1.0, 0.0, 0.0, 0.0)
    highs = (4000.0, 1.8, 4000.0, 1.8, 4000.0, 1.8, 3.0, 1.0, 1.0, 1.0)
    from policy_service.classifiers import CoupledSVC

    P = Params(actions=tuple(ACTIONS), lows=lows, highs=highs, symmetries=resolve(SPECS, NAMES, ACTIONS))
    m = fit(pts, 1, P, CoupledSVC())
    assert m.points == 30 and len(m.X) > 30  # the labels counted, their images in the model
    q = P.normalise(
        [
            [4000.0, 1.8, 4000.0, 1.8, 2000.0, -0.5, -1.0, 0.0, 0.0, 0.0],  # beacon 3, to the right
            [4000.0, 1.8, 2000.0, 0.02, 4000.0, 1.8, -1.0, 0.0, 0.0, 0.0],
        ]
    )  # beacon 2, centred
    assert [r[0] for r in m.query(q)] == ["Right", "Forward"]
    # tau_dist from the labels alone, as without symmetries
    plain = fit(pts, 1, Params(actions=tuple(ACTIONS), lows=lows, highs=highs), CoupledSVC())
    assert m.tau_dist == pytest.approx(plain.tau_dist)


def test_canonical_puts_the_named_group_first_and_leaves_unnamed_states():
    from policy_service.symmetry import canonical, first_of

    assert first_of(0, 3) == (0, 1, 2) and first_of(1, 3) == (1, 0, 2) and first_of(2, 3) == (1, 2, 0)
    specs = [dict(SPECS[0], canonical=True), SPECS[1]]
    t = resolve(specs, NAMES, ACTIONS)
    assert t[0].canonical and not resolve(SPECS, NAMES, ACTIONS)[0].canonical
    with pytest.raises(ValueError, match="canonical needs an index"):
        resolve([{"kind": "permute", "groups": [["B1_d"], ["B2_d"]], "canonical": True}], NAMES, ACTIONS)
    at3 = [1.0, 0.1, 2.0, 0.2, 3.0, 0.3, 3.0, 0.0, 0.0, 1.0]  # at beacon 3, which is full
    at2 = [2.0, 0.2, 1.0, 0.1, 3.0, 0.3, 2.0, 0.0, 1.0, 0.0]  # at beacon 2, full; the others exchanged
    away = [1.0, 0.1, 2.0, 0.2, 3.0, 0.3, -1.0, 0.0, 1.0, 0.0]  # at no beacon
    C = canonical([at3, at2, away], t)
    assert C[0].tolist() == [3.0, 0.3, 1.0, 0.1, 2.0, 0.2, 1.0, 1.0, 0.0, 0.0]  # my beacon first, index 1
    assert C[1].tolist() == [1.0, 0.1, 2.0, 0.2, 3.0, 0.3, 1.0, 1.0, 0.0, 0.0]
    assert C[2].tolist() == away
    assert canonical([at3], resolve(SPECS, NAMES, ACTIONS)).tolist() == [at3]  # off: unchanged


def test_canonical_policy_answers_every_beacon_alike_and_keeps_one_point_per_state():
    specs = [dict(SPECS[0], canonical=True), SPECS[1]]
    P = Params(
        actions=tuple(ACTIONS),
        lows=(0, -1.8, 0, -1.8, 0, -1.8, -1, 0, 0, 0),
        highs=(4000, 1.8, 4000, 1.8, 4000, 1.8, 3, 1, 1, 1),
        min_points=2,
        symmetries=resolve(specs, NAMES, ACTIONS),
    )
    room = [300.0, 0.0, 4000.0, 1.8, 4000.0, 1.8, 1.0, 0.0, 0.0, 0.0]  # at beacon 1 with room: Stop
    full = [300.0, 0.0, 4000.0, 1.8, 4000.0, 1.8, 1.0, 1.0, 0.0, 0.0]  # at beacon 1, full: Search
    from policy_service.classifiers import CoupledSVC

    m = fit({"a": (room, "Stop"), "b": (full, "Search")}, 1, P, CoupledSVC())
    assert m.points == 2 and len({r.tobytes() for r in m.X}) == len(m.X)  # canonical images collapse, once each
    at3_full = [4000.0, 1.8, 4000.0, 1.8, 300.0, 0.0, 3.0, 0.0, 0.0, 1.0]
    q = m.query(P.normalise([at3_full]))[0]
    assert q[2] == pytest.approx(0.0)  # the same state as the labelled one, seen from beacon 3


def test_canonical_order_sorts_the_unnamed_groups_by_one_member():
    from policy_service.symmetry import canonical

    specs = [dict(SPECS[0], canonical=True, order=2)]  # order: each group's 'full' bit, free beacons first
    t = resolve(specs, NAMES, ACTIONS)
    with pytest.raises(ValueError, match="order"):
        resolve([dict(SPECS[0], order=2)], NAMES, ACTIONS)  # only with canonical
    with pytest.raises(ValueError, match="order"):
        resolve([dict(SPECS[0], canonical=True, order=3)], NAMES, ACTIONS)  # a group has 3 members
    a = [2790.0, 0.47, 4000.0, 1.8, 2563.0, -0.75, -1.0, 1.0, 1.0, 0.0]  # at no beacon, beacon 3 free
    b = [2563.0, -0.75, 2790.0, 0.47, 4000.0, 1.8, -1.0, 0.0, 1.0, 1.0]  # the same, beacons renamed
    C = canonical([a, b], t)
    assert C[0].tolist() == [2563.0, -0.75, 2790.0, 0.47, 4000.0, 1.8, -1.0, 0.0, 1.0, 1.0]  # the free one first
    assert C[1].tolist() == b
    named = [1.0, 0.1, 2.0, 0.2, 3.0, 0.3, 3.0, 1.0, 0.0, 1.0]  # at beacon 3; beacon 2 free, beacon 1 full
    assert canonical([named], t)[0].tolist() == [3.0, 0.3, 2.0, 0.2, 1.0, 0.1, 1.0, 1.0, 0.0, 1.0]
