"""Several teachers share one fleet: the allocation rules, the claims a team decides with, the in-process
team, and what each teacher gave (fleet/teacher/allocation.py, fleet.metrics' IFL figures). Pure."""

import pytest

from fleet import metrics, topology
from fleet.bus.messages import DemoRequest, LciEvent, StateSnapshot
from fleet.config import ConfigError, load_config
from fleet.tasks.beacon_homing import BeaconHoming, Ctx
from fleet.teacher.allocation import Claim, Hold, Partition, Priority, Shared, Team, claims_for, get_allocation, view_of
from fleet.teacher.selection import Pending
from fleet.teacher.simulated import TeacherCore
from lci.cba import Answer, LciCore, Refused

CTX = Ctx(n_robots=4, capacity=2)
FAR = {f"B{b}_{x}": v for b in (1, 2, 3) for x, v in (("d", 4000.0), ("a", 1.8))}
CALC = {"B1_nr": 0.0, "B2_nr": 0.0, "B3_nr": 0.0}
ROBOTS = ["r1", "r2", "r3", "r4"]


def snap(**priv):
    return StateSnapshot(vector=[0.0], private={**FAR, **priv}, shared={"myBeaconID": -1.0}, calculated=CALC)


def ev(rid, tick, kind, action=None, state=None, pending=False, q=None, confidence=None):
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
        confidence=confidence,
    )


def req(rid, q, time=0.0, confidence=None, nn=None):
    return DemoRequest(
        robot=rid,
        request_id=q,
        tick=0,
        time=time,
        pending=True,
        state=snap(B1_d=2000.0, B1_a=0.7),
        confidence=confidence,
        nn_distance=nn,
    )


def core(rule=None, stream=0):
    return TeacherCore(
        BeaconHoming(), CTX, ROBOTS, "fifo", demo_s=1.0, corr_s=1.0, seed=0, allocation=rule, stream=stream
    )


def team(rule, m=2):
    cores = {f"t{i + 1}": core(rule, i + 1) for i in range(m)}
    return Team(cores, ROBOTS, rule)


def waiting(tick, ids, q=None):
    return {r: ev(r, tick, "waiting" if tick else "request", pending=True, q=(q or {}).get(r, 1)) for r in ids}


# ------------------------------------------------------------------------------------------------ rules
def test_rules_by_name_and_by_dotted_path():
    assert isinstance(get_allocation("shared"), Shared)
    assert isinstance(get_allocation("partition"), Partition)
    assert isinstance(get_allocation("fleet.teacher.allocation:Priority"), Priority)
    with pytest.raises(ValueError, match="choose from"):
        get_allocation("nearest")
    with pytest.raises(ValueError, match="is not a fleet.teacher.allocation.Allocation"):
        get_allocation("fleet.teacher.selection:Pending")


def test_partition_deals_robots_round_robin_and_again_when_a_teacher_leaves():
    p = Partition()
    assert [p.owner(r, ROBOTS, ["a", "b"]) for r in ROBOTS] == ["a", "b", "a", "b"]
    assert [p.owner(r, ROBOTS, ["a"]) for r in ROBOTS] == ["a"] * 4  # b left: its robots handed back
    assert Shared().owner("r1", ROBOTS, ["a", "b"]) is None


def test_priority_orders_requests_by_confidence_then_novelty_then_wait():
    d = [
        Pending("r1", 1, 0.0, 0.6, 0, nn_distance=0.1),
        Pending("r2", 1, 5.0, 0.3, 1, nn_distance=0.1),
        Pending("r3", 1, 1.0, 0.3, 2, nn_distance=0.9),
        Pending("r4", 1, 0.0, 0.3, 3, nn_distance=0.9),
    ]
    state = type("S", (), {"now": 10.0})()
    assert Priority().pick(d, state, None) == "r4"  # r3, r4 least sure and most novel; r4 waited longer
    assert Priority().wrong_order([("r1", 0.9, 0), ("r3", 0.2, 2), ("r2", None, 1)]) == ["r2", "r3", "r1"]


# ------------------------------------------------------------------------------------------------ claims
def test_claims_a_teacher_decides_with():
    heard = {
        "a": {
            4: Claim("a", 4, Hold("demonstration", "r1", 9.0, 3)),
            5: Claim("a", 5, Hold("demonstration", "r1", 9.0, 3)),
        },
        "b": {4: Claim("b", 4, None)},  # free at 4: may act at 5, so c waits for its claim of 5
        "d": {4: Claim("d", 4, Hold("correction", "r4", 5.0))},
    }
    got, missing = claims_for("c", ["a", "b", "c", "d"], heard, 5, 5.0)
    assert missing == ["b"]
    assert got["a"].tick == 5 and got["d"].tick == 4  # after c: its claim of t-1
    heard["a"].pop(5)  # a is busy until 9: its claim of 5 is its claim of 4 carried on, not waited for
    heard["b"][5] = Claim("b", 5, Hold("demonstration", "r2", 6.0, 1))
    got, missing = claims_for("c", ["a", "b", "c", "d"], heard, 5, 5.0)
    assert missing == [] and got["a"] == Claim("a", 5, Hold("demonstration", "r1", 9.0, 3))
    assert claims_for("a", ["a", "b"], {}, 0, 0.0) == ({}, [])  # tick 0: nobody has a claim of t-1
    assert claims_for("b", ["a", "b"], {}, 0, 0.0)[1] == ["a"]  # ... but b waits for a's claim of 0


def test_a_view_holds_what_others_work_on_and_finished_at_this_tick():
    claims = {
        "a": Claim("a", 5, Hold("demonstration", "r1", 9.0, 3), (Hold("mode", "r2", 5.0),)),
        "d": Claim("d", 4, None, (Hold("demonstration", "r4", 2.0, 7), Hold("correction", "r3", 2.0))),
    }
    v = view_of("c", ["a", "c", "d"], ROBOTS, Shared(), claims, 5)
    assert v.held == {"r1": "a", "r2": "a"}  # d's jobs finished at t-1: the events of t already show them
    assert v.answered == {"r4": 7} and v.modes == {"r2"}
    assert v.may("r3") and v.may("r4") and not v.may("r1")
    p = view_of("c", ["a", "c", "d"], ROBOTS, Partition(), claims, 5)
    assert [p.owner(r) for r in ROBOTS] == ["a", "c", "d", "a"]
    assert [r for r in ROBOTS if p.may(r)] == []  # c's one robot, r2, is held by a (its mode switch)


def test_people_away_from_their_page_hold_nothing_and_a_take_moves_a_robot():
    claims = {
        "p1": Claim("p1", 3, None, present=True, takes=(("r2", 2),)),
        "p2": Claim("p2", 4, Hold("demonstration", "r1", 9.0, 1), present=False),
    }
    v = view_of("p3", ["p1", "p2", "p3"], ROBOTS, Partition(), claims, 5)
    assert v.teachers == ["p1", "p3"] and v.held == {}
    assert v.owner("r2") == "p1"  # taken, although the deal gives it to p3
    assert [r for r in ROBOTS if v.may(r)] == ["r4"]  # dealt r1, r3 to p1 and r2 (taken), r4 to p3
    later = {**claims, "p3": Claim("p3", 6, None, takes=(("r2", 5),))}
    assert view_of("p1", ["p1", "p2", "p3"], ROBOTS, Partition(), later, 6).owner("r2") == "p3"  # the later take


# ------------------------------------------------------------------------------------------------ a team
def test_two_teachers_of_a_shared_queue_answer_two_requests_at_once_never_one_twice():
    tm = team(Shared())
    for r in ("r1", "r2", "r3"):
        tm.on_request(req(r, 1, time={"r1": 0.0, "r2": 0.5, "r3": 1.0}[r]))
    assert tm.on_tick(0.0, waiting(0, ["r1", "r2", "r3"])) == []  # both busy for 1 s
    jobs = {t: c.busy.robot for t, c in tm.cores.items()}
    assert jobs == {"t1": "r1", "t2": "r2"}  # fifo's head to the first, the next to the second
    cmds = tm.on_tick(1.0, waiting(2, ["r1", "r2", "r3"]))
    assert sorted((c.teacher, c.robot, c.request_id) for c in cmds) == [("t1", "r1", 1), ("t2", "r2", 1)]
    # t1 takes r3 (r2 is t2's); t2, deciding after t1, finds r1 (answered by t1 at this tick) and r3 held
    assert [c.busy.robot if c.busy else None for c in tm.cores.values()] == ["r3", None]


def test_partition_teachers_serve_only_their_own_robots():
    tm = team(Partition())
    for r in ("r1", "r3"):  # both t1's (r1, r3 are dealt to t1; r2, r4 to t2)
        tm.on_request(req(r, 1))
    tm.on_tick(0.0, waiting(0, ["r1", "r3"]))
    assert tm.cores["t1"].busy.robot == "r1" and tm.cores["t2"].busy is None


def test_priority_corrects_a_robot_acting_wrongly_before_answering_requests():
    solo = core(Priority())
    solo.on_request(req("r1", 1))
    events = {"r1": ev("r1", 0, "request", pending=True, q=1), "r2": ev("r2", 0, "autonomous", "Forward", snap())}
    solo.on_tick(0.0, events)
    assert (solo.busy.kind, solo.busy.robot) == ("correction", "r2")
    fifo = core()  # Algorithm 1: a request first
    fifo.on_request(req("r1", 1))
    fifo.on_tick(0.0, events)
    assert (fifo.busy.kind, fifo.busy.robot) == ("demonstration", "r1")


def test_a_teacher_alone_in_a_team_of_one_decides_as_the_teacher_alone():
    a, b = core(), Team({"t1": core()}, ROBOTS, Shared())
    for r in ("r1", "r2"):
        a.on_request(req(r, 1))
        b.on_request(req(r, 1))
    for tick in range(6):
        events = {**waiting(tick, ["r1", "r2"]), "r3": ev("r3", tick, "autonomous", "Forward", snap())}
        ca, cb = a.on_tick(tick * 0.5, events), b.on_tick(tick * 0.5, events, tick)
        assert [(c.kind, c.robot, c.action) for c in ca] == [(c.kind, c.robot, c.action) for c in cb]


def test_a_second_demonstration_for_one_request_is_refused_naming_who_gave_the_first():
    lci = LciCore("r1", "r1", ("Forward", "Left", "Right", "Search", "Stop"))
    step = lci.step(0, 0.0, 0, snap(), Answer(None, 0.0, 0.0, False))
    rid = step.new_request.id
    rec = lci.plan_demonstration("Left", rid, 0, "teacher/sim1")
    lci.commit(rec)
    with pytest.raises(Refused, match="already answered by teacher/sim1"):
        lci.plan_demonstration("Right", rid, 0, "teacher/sim2")
    assert lci.request_message(step.new_request, False, "answered").teacher == "teacher/sim1"


# ------------------------------------------------------------------------------------------------ config
def test_a_team_by_count_or_by_entries_and_its_processes():
    cfg = load_config("beacon_homing", {"robots.count": 2, "teacher.count": 3, "teacher.allocation": "partition"})
    assert cfg.teacher_ids == ["sim1", "sim2", "sim3"] and cfg.simulated_teachers == cfg.teacher_ids
    assert [(p.role, p.ident, p.name) for p in topology.processes(cfg) if p.role == "teacher"] == [
        ("teacher", "sim1", "teacher-sim1"),
        ("teacher", "sim2", "teacher-sim2"),
        ("teacher", "sim3", "teacher-sim3"),
    ]
    assert topology.clock_waits_for(cfg)[-3:] == [("teacher", "sim1"), ("teacher", "sim2"), ("teacher", "sim3")]
    team_cfg = load_config(
        "beacon_homing",
        {
            "clock.mode": "wall",
            "teacher.team": [{"id": "fast", "demo_response_s": 1.0}, {"id": "ann", "kind": "human", "port": 9001}],
        },
    )
    assert team_cfg.teacher_for("fast").demo_response_s == 1.0 and team_cfg.teacher_for("ann").demo_response_s == 2.0
    pages = [p for p in topology.processes(team_cfg) if p.command == "gui"]
    assert [(p.role, p.ident, p.id_args) for p in pages] == [
        ("teacher", "ann", ["--id", "ann", "--as-teacher", "--port", "9001"])
    ]
    with pytest.raises(ConfigError, match="disagree"):
        load_config("beacon_homing", {"teacher.count": 3, "teacher.team": [{"id": "a"}, {"id": "b"}]})
    with pytest.raises(ConfigError, match="duplicate ids"):
        load_config("beacon_homing", {"teacher.team": [{"id": "a"}, {"id": "a"}]})
    solo = load_config("beacon_homing")
    assert solo.teacher_ids == ["sim"] and not solo.team


# ------------------------------------------------------------------------------------------------ metrics
def test_ifl_metrics_busy_idle_robot_idle_and_hard_resets():
    cmds = {
        "sim1": [{"kind": "demonstration", "dur": 2.0, "ok": True}, {"kind": "correction", "dur": 2.0, "ok": False}],
        "sim2": [],
    }
    acc = metrics.teacher_accounts(cmds, 10.0)
    assert acc["sim1"]["busy_s"] == 4.0 and acc["sim1"]["idle_s"] == 6.0 and acc["sim1"]["busy_share"] == 0.4
    assert acc["sim1"]["demonstrations"] == 1 and acc["sim1"]["corrections"] == 0 and acc["sim1"]["refused"] == 1
    assert acc["sim2"]["idle_s"] == 10.0
    rec = [
        metrics.EventRecord(0, 0.0, 0, "r1", "request", None, True, 1, 0, 0),
        metrics.EventRecord(1, 0.5, 0, "r1", "waiting", None, True, 1, 0, 0),
        metrics.EventRecord(1, 0.5, 0, "r2", "idle", None, True, 1, 0, 0, mode="off"),
        metrics.EventRecord(2, 1.0, 0, "r1", "demonstrated", "Left", False, None, 1, 0),
    ]
    assert metrics.robot_idle(rec, 0.5) == {"r1": 1.0}
    eps = [{"completed": True, "duration_s": 30.0}, {"completed": False, "duration_s": 240.0}, {"completed": False}]
    assert metrics.hard_resets(eps, 240.0) == 1
