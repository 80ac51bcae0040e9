from fleet.tasks.beacon_homing import Ctx, episode_done, oracle

CTX = Ctx(n_robots=3, capacity=1)


def state(**kw):
    f = {f"B{b}_{x}": v for b in (1, 2, 3) for x, v in (("d", 4000.0), ("a", 1.8))}
    f.update({"myBeaconID": -1.0, "B1_nr": 0.0, "B2_nr": 0.0, "B3_nr": 0.0})
    f.update(kw)
    return f


def test_search_when_nothing_in_view():
    assert oracle(state(), CTX) == ("Search", frozenset({"Search"}))


def test_turn_then_go_forward_then_stop():
    assert oracle(state(B1_d=2000.0, B1_a=0.6), CTX)[0] == "Left"
    assert oracle(state(B1_d=2000.0, B1_a=-0.6), CTX)[0] == "Right"
    assert oracle(state(B1_d=2000.0, B1_a=0.05), CTX)[0] == "Forward"
    assert oracle(state(B1_d=500.0, B1_a=0.0, myBeaconID=1.0), CTX)[0] == "Stop"


def test_near_the_alignment_boundary_both_answers_pass():
    best, ok = oracle(state(B1_d=2000.0, B1_a=0.22), CTX)
    assert best == "Left" and ok == {"Left", "Forward"}


def test_full_beacon_is_skipped():
    assert oracle(state(B1_d=2000.0, B1_a=0.0, B1_nr=1.0), CTX)[0] == "Search"
    # at a beacon that is over capacity: look for another
    assert oracle(state(B1_d=400.0, B1_a=0.0, myBeaconID=1.0, B1_nr=1.0), CTX)[0] == "Search"
    assert oracle(state(B1_d=400.0, B1_a=0.0, myBeaconID=1.0, B1_nr=1.0, B2_d=3000.0, B2_a=-0.5), CTX)[0] == "Right"


def test_capacity_bool_feature_works_too():
    f = state(B1_d=2000.0, B1_a=0.0)
    for b in (1, 2, 3):
        del f[f"B{b}_nr"]
    f["B1_full"], f["B2_full"], f["B3_full"] = 1.0, 0.0, 0.0
    assert oracle(f, CTX)[0] == "Search"


def test_episode_done_needs_everyone_stopped_at_a_beacon_within_capacity():
    at = lambda b, a="Stop": {"myBeaconID": float(b), "action": a}
    assert episode_done({"r1": at(1), "r2": at(2), "r3": at(3)}, CTX)
    assert not episode_done({"r1": at(1), "r2": at(1), "r3": at(3)}, CTX)
    assert not episode_done({"r1": at(1), "r2": at(2), "r3": at(-1)}, CTX)
    assert not episode_done({"r1": at(1), "r2": at(2), "r3": at(3, "Forward")}, CTX)
