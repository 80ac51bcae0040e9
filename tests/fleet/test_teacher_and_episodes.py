import pytest

from fleet.bus.messages import DemoRequest, LciEvent, StateSnapshot
from fleet.lockstep.episodes import Episodes
from fleet.tasks.beacon_homing import BeaconHoming, Ctx
from fleet.teacher.simulated import TeacherCore

CTX = Ctx(n_robots=2, capacity=1)
FAR = {f"B{b}_{x}": v for b in (1, 2, 3) for x, v in (("d", 4000.0), ("a", 1.8))}
CALC = {"B1_nr": 0.0, "B2_nr": 0.0, "B3_nr": 0.0}


def snap(**priv):
    return StateSnapshot(vector=[0.0], private={**FAR, **priv}, shared={"myBeaconID": -1.0}, calculated=CALC)


def ev(rid, tick, kind, action=None, state=None, pending=False, q=None, d=0, c=0):
    return LciEvent(
        robot=rid,
        tick=tick,
        time=tick * 0.5,
        episode=0,
        mode="cba",
        kind=kind,
        action=action,
        state=state,
        pending=pending,
        request_id=q,
        demonstrations=d,
        corrections=c,
    )


def teacher(ctx=CTX):
    return TeacherCore(BeaconHoming(), ctx, ["r1", "r2"], "fifo", demo_s=1.0, corr_s=1.0, seed=0)


def test_a_request_is_answered_after_the_response_time_with_the_rule():
    t = teacher()
    req = DemoRequest(robot="r2", request_id=1, tick=0, time=0.0, pending=True, state=snap(B1_d=2000.0, B1_a=0.7))
    t.on_request(req)
    events = {
        "r1": ev("r1", 0, "autonomous", "Search", snap()),
        "r2": ev("r2", 0, "request", state=req.state, pending=True, q=1),
    }
    assert t.consistent(events)
    assert t.on_tick(0.0, events) == []  # busy for 1 s
    events = {
        k: e.model_copy(update={"tick": 1, "kind": "waiting" if k == "r2" else e.kind}) for k, e in events.items()
    }
    assert t.on_tick(0.5, events) == []
    cmds = t.on_tick(1.0, events)
    assert [(c.kind, c.robot, c.action, c.request_id) for c in cmds] == [("demonstration", "r2", "Left", 1)]


def test_with_no_request_a_wrong_autonomous_action_is_corrected():
    t = teacher()
    events = {"r1": ev("r1", 3, "autonomous", "Forward", snap()), "r2": ev("r2", 3, "autonomous", "Search", snap())}
    assert t.on_tick(1.5, events) == []
    cmds = t.on_tick(2.5, {})
    assert [(c.kind, c.robot, c.action, c.tick) for c in cmds] == [("correction", "r1", "Search", 3)]


def test_a_withdrawn_request_is_not_answered_and_unheard_requests_are_waited_for():
    t = teacher()
    events = {"r1": ev("r1", 0, "request", state=snap(), pending=True, q=4)}
    assert not t.consistent(events)  # the request message has not arrived yet
    req = DemoRequest(robot="r1", request_id=4, tick=0, time=0.0, pending=True, state=snap())
    t.on_request(req)
    assert t.consistent(events)
    t.on_tick(0.0, events)
    t.on_request(req.model_copy(update={"pending": False, "reason": "confident"}))
    assert t.on_tick(1.0, {"r1": ev("r1", 2, "autonomous", "Search", snap())}) == []


def test_episodes_learned_after_a_clean_episode():
    e = Episodes(0.5, 100.0)
    assert e.on_tick(0, 0.0, {"r1": ev("r1", 0, "request", pending=True, q=1)}, False) is False
    assert e.on_tick(1, 0.5, {"r1": ev("r1", 1, "autonomous", d=1)}, True) is True  # episode 0 ends
    assert e.on_tick(2, 1.0, {"r1": ev("r1", 2, "autonomous", d=1)}, True) is True  # episode 1: nothing asked
    assert e.list[0]["clean"] is False and e.list[0]["demonstrations"] == 1
    assert not e.learned
    e.on_tick(3, 1.5, {"r1": ev("r1", 3, "autonomous", d=1)}, False)
    assert e.list[1]["clean"] is True and e.learned


def test_person_model_lognormal_times_switch_cost_and_missed_actions():
    from fleet.teacher.simulated import TeacherModel

    t = TeacherCore(
        BeaconHoming(),
        CTX,
        ["r1", "r2"],
        "fifo",
        demo_s=2.0,
        corr_s=2.0,
        seed=0,
        model=TeacherModel("lognormal", 0.5, 1.5, 0.0),
    )
    d = [t.duration("demonstration", "r1") for _ in range(2000)]
    d.sort()
    assert 1.85 < d[1000] < 2.15 and d[0] < 1.0 and d[-1] > 5.0  # median 2 s, a real spread
    assert t.switches == 0
    assert t.duration("demonstration", "r2") > 1.5  # a draw plus the switch cost
    assert t.switches == 1  # turning to r2 costs the switch
    c = TeacherCore(BeaconHoming(), CTX, ["r1"], "fifo", 1.0, 1.0, seed=0, model=TeacherModel(switch_cost_s=1.5))
    assert c.duration("correction", "r1") == 1.0 and c.duration("correction", "r1") == 1.0
    c.attending = "r2"
    assert c.duration("correction", "r1") == 2.5
    # a teacher who always misses wrong actions never corrects
    blind = TeacherCore(
        BeaconHoming(), CTX, ["r1", "r2"], "fifo", 1.0, 1.0, seed=0, model=TeacherModel(miss_probability=1.0)
    )
    events = {"r1": ev("r1", 3, "autonomous", "Forward", snap()), "r2": ev("r2", 3, "autonomous", "Search", snap())}
    assert blind.on_tick(1.5, events) == [] and blind.on_tick(2.5, {}) == [] and blind.busy is None
    assert blind.missed == 1


def test_default_teacher_spends_the_constant_response_times():
    t = teacher()
    events = {"r1": ev("r1", 3, "autonomous", "Forward", snap()), "r2": ev("r2", 3, "autonomous", "Search", snap())}
    t.on_tick(1.5, events)
    cmds = t.on_tick(2.5, {})
    assert [c.dur for c in cmds] == [1.0] and t.report()["busy_s"] == 1.0 and t.report()["corrections"] == 1


def test_a_staggered_fleet_is_learned_only_after_an_episode_with_everyone_in():
    e = Episodes(0.5, 100.0, all_in_s=1.0)  # the last robot joins at 1.0 s
    e.on_tick(0, 0.0, {"r1": ev("r1", 0, "autonomous")}, True)  # episode 0: clean, but r2 not in yet
    e.on_tick(1, 0.5, {"r1": ev("r1", 1, "autonomous")}, True)  # episode 1 starts at 0.5 s: still not
    e.on_tick(2, 1.0, {"r1": ev("r1", 2, "autonomous")}, True)  # episode 2 starts at 1.0 s: everyone in
    e.on_tick(3, 1.5, {"r1": ev("r1", 3, "autonomous")}, False)
    assert [x["clean"] for x in e.list] == [False, False, True] and e.learned


def test_a_request_near_the_alignment_boundary_is_answered_with_the_robots_acceptable_recommendation():
    follow = Ctx(n_robots=2, capacity=1, follow_recommendation=True)
    for ctx, rec, want in (
        (follow, "Forward", "Forward"),
        (follow, "Right", "Left"),
        (follow, None, "Left"),
        (CTX, "Forward", "Left"),
    ):  # by default: the best action
        t = teacher(ctx)
        req = DemoRequest(
            robot="r1",
            request_id=1,
            tick=0,
            time=0.0,
            pending=True,
            state=snap(B1_d=2000.0, B1_a=0.22),
            recommendation=rec,
            confidence=0.4,
        )
        t.on_request(req)
        events = {
            "r1": ev("r1", 0, "request", state=req.state, pending=True, q=1),
            "r2": ev("r2", 0, "autonomous", "Search", snap()),
        }
        t.on_tick(0.0, events)
        cmds = t.on_tick(1.0, events)
        assert [(c.kind, c.action) for c in cmds] == [("demonstration", want)], (ctx, rec)


# ---------------------------------------------------------------- the teacher's mode switches (issue 13)
AT1 = {"B1_d": 300.0, "B1_a": 0.0}  # r1 at beacon 1, which has room: the rules say Stop


def at_beacon():
    return StateSnapshot(vector=[0.0], private={**FAR, **AT1}, shared={"myBeaconID": 1.0}, calculated=CALC)


def ep_ev(rid, tick, episode, kind, action, mode="cba", c=0, state=None):
    return LciEvent(
        robot=rid,
        tick=tick,
        time=float(tick),
        episode=episode,
        mode=mode,
        kind=kind,
        action=action,
        state=state or at_beacon(),
        corrections=c,
    )


def switcher(**kw):
    return TeacherCore(BeaconHoming(), CTX, ["r1"], "fifo", demo_s=1.0, corr_s=1.0, seed=0, mode_s=1.0, **kw)


def test_a_robot_that_went_a_quiet_episode_is_switched_to_autonomous():
    t = switcher(autonomy_after=1)
    assert t.on_tick(0.0, {"r1": ep_ev("r1", 0, 0, "autonomous", "Stop")}) == []
    # the episode is over (it asked nothing, needed no correction, its last step was right): switch it
    assert t.on_tick(1.0, {"r1": ep_ev("r1", 1, 1, "autonomous", "Stop")}) == []  # busy: one click takes 1 s
    cmds = t.on_tick(2.0, {"r1": ep_ev("r1", 2, 1, "autonomous", "Stop")})
    assert [(c.kind, c.robot, c.action) for c in cmds] == [("mode", "r1", "autonomous")]
    assert t.report()["mode_changes"] == 1 and t.busy_s == 1.0


def test_a_robot_that_asked_or_was_corrected_is_not_switched():
    for first, second in (
        (ep_ev("r1", 0, 0, "request", None), ep_ev("r1", 1, 1, "autonomous", "Stop")),
        (ep_ev("r1", 0, 0, "autonomous", "Stop"), ep_ev("r1", 1, 1, "autonomous", "Stop", c=1)),
    ):
        t = switcher(autonomy_after=1)
        t.on_tick(0.0, {"r1": first})
        assert all(c.kind != "mode" for c in t.on_tick(1.0, {"r1": second}) + t.on_tick(2.0, {"r1": second}))
    # one request is allowed with autonomy_requests = 1
    t = switcher(autonomy_after=1, autonomy_requests=1)
    t.on_tick(0.0, {"r1": ep_ev("r1", 0, 0, "request", None)})
    t.on_tick(1.0, {"r1": ep_ev("r1", 1, 0, "demonstrated", "Stop")})
    t.on_tick(2.0, {"r1": ep_ev("r1", 2, 1, "autonomous", "Stop")})
    assert [c.kind for c in t.on_tick(3.0, {"r1": ep_ev("r1", 3, 1, "autonomous", "Stop")})] == ["mode"]


def test_the_default_teacher_never_switches_and_cba_after_sends_an_erring_robot_back():
    t = switcher()
    for k in range(6):
        assert t.on_tick(float(k), {"r1": ep_ev("r1", k, k, "autonomous", "Stop")}) == []
    t = switcher(autonomy_after=1, cba_after=2)
    wrong = ep_ev("r1", 0, 0, "autonomous", "Search", mode="autonomous")  # at a beacon with room: Stop is right
    t.on_tick(0.0, {"r1": wrong})
    kinds = []
    for k in range(1, 8):
        kinds += [c.kind + ":" + c.action for c in t.on_tick(float(k), {"r1": wrong.model_copy(update={"tick": k})})]
    assert kinds[:3] == ["correction:Stop", "correction:Stop", "mode:cba"]


def test_cba_on_unsure_counts_only_corrections_of_actions_the_policy_was_unsure_of():
    """cba_on = "unsure": a confidently wrong robot is corrected and stays autonomous; one that was
    unsure of its wrong action (the event's confident False) goes back to CBA after cba_after of them."""
    for confident, expect in ((True, ["correction:Stop"] * 3), (False, ["correction:Stop", "mode:cba"])):
        t = switcher(autonomy_after=1, cba_after=1, cba_on="unsure")
        wrong = ep_ev("r1", 0, 0, "autonomous", "Search", mode="autonomous").model_copy(update={"confident": confident})
        t.on_tick(0.0, {"r1": wrong})
        kinds = []
        for k in range(1, 8):
            kinds += [
                c.kind + ":" + c.action for c in t.on_tick(float(k), {"r1": wrong.model_copy(update={"tick": k})})
            ]
        assert kinds[: len(expect)] == expect, (confident, kinds)
    with pytest.raises(ValueError, match="cba_on 'sometimes'"):
        switcher(cba_on="sometimes")


def test_robots_off_or_in_manual_do_not_hold_an_episode_up():
    from fleet.lockstep.episodes import episode_verdict
    from fleet.tasks.beacon_homing import BeaconHoming

    ctx = Ctx(n_robots=3, capacity=1)
    stopped = {
        "r1": {"myBeaconID": 1.0, "B1_nr": 0.0, "action": "Stop"},
        "r2": {"myBeaconID": 2.0, "B2_nr": 0.0, "action": "Stop"},
        "r3": {"myBeaconID": -1.0, "action": None},
    }
    task = BeaconHoming()
    assert not episode_verdict(task, ctx, stopped, {"r1": "cba", "r2": "autonomous", "r3": "cba"}, ["r1", "r2", "r3"])
    for idle in ("off", "manual"):
        assert episode_verdict(task, ctx, stopped, {"r1": "cba", "r2": "autonomous", "r3": idle}, ["r1", "r2", "r3"])
    assert not episode_verdict(task, ctx, stopped, {r: "off" for r in stopped}, ["r1", "r2", "r3"])  # nobody acts


def test_episodes_learned_after_clean_needed_clean_episodes_in_a_row():
    e = Episodes(1.0, 100.0, clean_needed=2)
    quiet = {"r1": ev("r1", 0, "autonomous")}
    ends = []
    for tick, clean in enumerate([True, False, True, True, True]):
        e.on_tick(2 * tick, 2.0 * tick, quiet if clean else {"r1": ev("r1", 0, "request", pending=True, q=tick)}, False)
        e.on_tick(2 * tick + 1, 2.0 * tick + 1, quiet, True)
        ends.append(e.learned)
    e.on_tick(10, 10.0, quiet, False)  # the verdict on the last episode comes with the next tick
    assert ends == [False, False, False, False, True] and e.learned  # a verdict comes with the next tick
    assert [ep.get("learned", False) for ep in e.list] == [False, False, False, True, False]


def test_mode_switches_do_not_depend_on_the_order_events_arrive_in():
    def switched(order):
        t = TeacherCore(
            BeaconHoming(), CTX, ["r1", "r2"], "fifo", demo_s=1.0, corr_s=1.0, seed=0, mode_s=1.0, autonomy_after=1
        )
        for k, ep in ((0, 0), (1, 1), (2, 1), (3, 1)):
            evs = {r: ep_ev(r, k, ep, "autonomous", "Stop") for r in order}
            out = [c.robot for c in t.on_tick(float(k), evs) if c.kind == "mode"]
            if out:
                return out

    assert switched(["r1", "r2"]) == switched(["r2", "r1"]) == ["r1"]
