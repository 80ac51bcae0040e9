from fleet.tasks.beacon_homing import Ctx, demonstration, episode_done, oracle

CTX = Ctx(n_robots=3, capacity=1)
FOLLOW = Ctx(n_robots=3, capacity=1, follow_recommendation=True)  # task.follow_recommendation = true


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
    def at(b, a="Stop"):
        return {"myBeaconID": float(b), "action": a}

    assert episode_done({"r1": at(1), "r2": at(2), "r3": at(3)}, CTX)
    assert not episode_done({"r1": at(1), "r2": at(1), "r3": at(3)}, CTX)
    assert not episode_done({"r1": at(1), "r2": at(2), "r3": at(-1)}, CTX)
    assert not episode_done({"r1": at(1), "r2": at(2), "r3": at(3, "Forward")}, CTX)


def test_by_default_the_teacher_demonstrates_the_best_action_whatever_the_robot_recommends():
    near = state(B1_d=2000.0, B1_a=0.22)
    assert demonstration(near, CTX, "Forward") == "Left" == oracle(near, CTX)[0]


def test_the_teacher_goes_along_with_an_acceptable_recommendation():
    near = state(B1_d=2000.0, B1_a=0.22)  # within the tolerance band: Left is best, Forward fine too
    assert demonstration(near, FOLLOW, "Forward") == "Forward"
    assert demonstration(near, FOLLOW, "Left") == "Left"
    assert demonstration(near, FOLLOW, None) == "Left"  # no recommendation: the best action
    assert demonstration(near, FOLLOW, "Right") == "Left"  # not acceptable: the best action
    assert demonstration(near, FOLLOW, "Stop") == "Left"


def test_outside_the_band_the_demonstration_is_the_best_action_whatever_the_robot_says():
    for rec in ("Forward", "Left", "Right", "Search", "Stop", None):
        assert demonstration(state(B1_d=2000.0, B1_a=0.6), FOLLOW, rec) == "Left"
        assert demonstration(state(B1_d=2000.0, B1_a=0.0), FOLLOW, rec) == "Forward"
        assert demonstration(state(), FOLLOW, rec) == "Search"
        assert demonstration(state(B1_d=400.0, B1_a=0.0, myBeaconID=1.0), FOLLOW, rec) == "Stop"
        assert demonstration(state(B1_d=400.0, B1_a=0.0, myBeaconID=1.0, B1_nr=1.0), FOLLOW, rec) == "Search"


def test_a_second_beacon_about_as_centred_lets_the_robot_keep_its_choice():
    two = state(B1_d=2000.0, B1_a=0.05, B2_d=2500.0, B2_a=-0.15)  # B1 the target, B2 within tie_rad
    assert oracle(two, CTX)[0] == "Forward"
    assert demonstration(two, FOLLOW, "Forward") == "Forward"
    assert demonstration(two, FOLLOW, "Right") == "Right"  # heading for B2 instead is fine
    assert demonstration(two, FOLLOW, "Left") == "Forward"


def test_the_tolerance_band_can_reach_further_out_for_forward_than_in_for_a_turn():
    assert oracle(state(B1_d=2000.0, B1_a=0.31), CTX)[1] == {"Left"}  # the default band: 0.1 either side of 0.2
    assert oracle(state(B1_d=2000.0, B1_a=0.09), CTX)[1] == {"Forward"}
    wide = Ctx(n_robots=3, capacity=1, tolerance_rad=0.04, forward_tolerance_rad=0.25, follow_recommendation=True)
    assert oracle(state(B1_d=2000.0, B1_a=0.4), wide) == ("Left", frozenset({"Left", "Forward"}))
    assert oracle(state(B1_d=2000.0, B1_a=-0.17), wide) == ("Forward", frozenset({"Right", "Forward"}))
    assert oracle(state(B1_d=2000.0, B1_a=0.1), wide)[1] == {"Forward"}  # a turn from here would overshoot
    assert oracle(state(B1_d=2000.0, B1_a=0.5), wide)[1] == {"Left"}
    assert demonstration(state(B1_d=2000.0, B1_a=0.4), wide, "Forward") == "Forward"
