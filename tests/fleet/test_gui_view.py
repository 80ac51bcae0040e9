"""The GUI's pure parts: the fleet view folded from messages, the queue order, command checking."""

import pytest

from fleet.bus.messages import ClockTick, DemoRequest, LciEvent, Pose, StateSnapshot
from fleet.gui.access import command_refusal, foreign_origin, is_loopback, page_password, password_ok
from fleet.gui.server import CommandError, arena_of, parse_command
from fleet.gui.view import FleetView, bar, can_act, feature_meta, panel_order, queue_order
from fleet.teacher.selection import Pending

ACTIONS = ["Forward", "Left", "Right", "Search", "Stop"]


def state(v=1.0):
    return StateSnapshot(vector=[v, v], private={"B1_d": v}, shared={"myBeaconID": -1.0}, calculated={"B1_nr": 0.0})


def view(cfg, ids=("r1", "r2"), kinds=None, **kw):
    return FleetView(
        "beacon",
        [(r, "wheeled") for r in ids],
        ACTIONS,
        kinds or {"B1_d": "private", "myBeaconID": "shared", "B1_nr": "calculated"},
        "fifo",
        0.5,
        30.0,
        arena_of(cfg),
        "human",
        "wall",
        refresh_s=0.0,
        **kw,
    )


def ev(robot, tick, kind, pending=False, rid=None, d=0, c=0, action=None, mode="cba"):
    return LciEvent(
        robot=robot,
        tick=tick,
        time=tick * 0.5,
        episode=0,
        mode=mode,
        kind=kind,
        action=action,
        pending=pending,
        request_id=rid,
        state=state(tick),
        demonstrations=d,
        corrections=c,
    )


def req(robot, rid, tick, pending=True, rec=None, conf=None):
    return DemoRequest(
        robot=robot,
        request_id=rid,
        tick=tick,
        time=tick * 0.5,
        pending=pending,
        state=state(tick),
        recommendation=rec,
        confidence=conf,
    )


def test_colour_bar():
    assert bar(False, True, False) == "disconnected"
    assert bar(True, False, True) == "disconnected"
    assert bar(True, True, True) == "waiting"
    assert bar(True, True, False) == "executing"


def test_queue_follows_the_selection_function():
    d = [Pending("r1", 1, 5.0, 0.9, 0), Pending("r2", 1, 2.0, 0.1, 1), Pending("r3", 1, 3.0, 0.5, 2)]
    assert queue_order(d, "fifo", None, ["r1", "r2", "r3"]) == ["r2", "r3", "r1"]
    assert queue_order(d, "lowest_confidence", None, ["r1", "r2", "r3"]) == ["r2", "r3", "r1"]
    assert queue_order(d, "round_robin", "r1", ["r1", "r2", "r3"]) == ["r2", "r3", "r1"]
    assert sorted(queue_order(d, "random", None, ["r1", "r2", "r3"])) == ["r1", "r2", "r3"]
    # longest_wait counts the waiting of answered requests too
    assert queue_order(d, "longest_wait", None, ["r1", "r2", "r3"], now=6.0, waited={"r1": 10.0})[0] == "r1"
    # settle_most: the request with the most neighbours of the same policy goes first
    near = [
        Pending("r1", 1, 1.0, None, 0, (0.0, 0.0), "common"),
        Pending("r2", 1, 2.0, None, 1, (0.5, 0.5), "common"),
        Pending("r3", 1, 3.0, None, 2, (0.55, 0.5), "common"),
        Pending("r4", 1, 4.0, None, 3, (0.5, 0.55), "common"),
    ]
    assert queue_order(near, "settle_most", None, ["r1", "r2", "r3", "r4"], radius=0.1)[0] == "r2"


def test_view_folds_requests_events_liveliness_and_figures(cfg):
    v = view(cfg)
    for r in ("r1", "r2"):
        v.on_alive("robot", r, True)
        v.on_alive("lci", r, True)
    v.on_clock(ClockTick(tick=4, time=2.0, episode=0))
    v.on_request(req("r1", 1, 1, rec="Left", conf=0.4))
    v.on_request(req("r2", 1, 0))
    v.on_event(ev("r1", 1, "request", pending=True, rid=1))
    s = v.snapshot()
    assert [q["robot"] for q in s["queue"]] == ["r2", "r1"]  # fifo: r2 asked first (tick 0)
    assert s["queue"][1]["wait_s"] == pytest.approx(1.5)
    v.on_event(ev("r2", 1, "autonomous", action="Forward"))
    s = v.snapshot()
    by = {r["id"]: r for r in s["robots"]}
    assert by["r1"]["bar"] == "waiting" and by["r1"]["request"]["recommendation"] == "Left"
    assert by["r1"]["state"]["private"] == {"B1_d": 1.0}
    # r2's event says nothing is pending: its request is gone, it executes
    assert by["r2"]["bar"] == "executing" and by["r2"]["request"] is None
    assert by["r2"]["last_autonomous"] == {"tick": 1, "action": "Forward"}
    assert by["r2"]["confident"] is None  # the event did not say
    guess = ev("r2", 1, "autonomous", action="Left", mode="autonomous").model_copy(update={"confident": False})
    v.on_event(guess)  # an autonomous robot acting on an answer its policy is unsure of: the page says so
    assert next(r for r in v.snapshot()["robots"] if r["id"] == "r2")["confident"] is False
    v.on_event(ev("r2", 2, "manual", action="Search", mode="manual"))
    assert next(r for r in v.snapshot()["robots"] if r["id"] == "r2")["last_manual"] == {"tick": 2, "action": "Search"}
    # the answer arrives: withdrawal, then the durable demonstration's event
    v.on_request(req("r1", 1, 1, pending=False))
    v.on_event(ev("r1", 2, "demonstration", d=1, action="Left"))
    s = v.snapshot()
    assert s["queue"] == [] and s["figures"]["demonstrations"] == {"r1": 1, "r2": 0}
    assert s["activity"][0]["kind"] == "demonstration" and s["activity"][0]["robot"] == "r1"
    # an LCI that goes away: not connected, its request gone
    v.on_request(req("r1", 2, 3))
    v.on_alive("lci", "r1", False)
    s = v.snapshot()
    r1 = next(r for r in s["robots"] if r["id"] == "r1")
    assert r1["bar"] == "disconnected" and r1["request"] is None and s["queue"] == []
    v.on_pose("r2", Pose(tick=3, time=1.5, episode=0, x=0.5, y=-0.2, yaw=1.0, radius=0.12))
    assert next(r for r in v.snapshot()["robots"] if r["id"] == "r2")["pose"]["x"] == 0.5


def test_a_stale_request_does_not_replace_a_newer_one(cfg):
    v = view(cfg)
    v.on_request(req("r1", 3, 5))
    v.on_request(req("r1", 2, 4))
    assert v.robots["r1"].request.request_id == 3
    v.on_request(req("r1", 2, 4, pending=False))  # withdrawal of the old one leaves the new one
    assert v.robots["r1"].request.request_id == 3


def test_figures_use_the_run_metrics(cfg):
    v = view(cfg)
    for t in range(4):
        v.on_event(ev("r1", t, "request" if t == 0 else "waiting", pending=t < 3, rid=1))
        v.on_event(ev("r2", t, "autonomous", action="Stop"))
    f = v.snapshot()["figures"]
    assert f["longest_request_period_s"] == pytest.approx(1.5)
    assert f["mean_wait_s"] == pytest.approx(1.5)
    assert f["autonomy"]["r2"] == 1.0 and f["autonomy"]["r1"] == 0.0


@pytest.mark.parametrize(
    "body, needle",
    [
        ("x", "JSON object"),
        ({"robot": "nobody", "op": "undo"}, "'nobody'"),
        ({"robot": "robot1", "op": "dance"}, "'dance'"),
        ({"robot": "robot1", "op": "demonstration", "action": "Jump"}, "'Jump'"),
        ({"robot": "robot1", "op": "demonstration", "action": "Left", "request_id": -3}, "-3"),
        ({"robot": "robot1", "op": "correction", "action": "Left", "tick": "7"}, "'7'"),
        ({"robot": "robot1", "op": "mode", "mode": "turbo"}, "'turbo'"),
    ],
)
def test_bad_commands_name_the_bad_value(cfg, body, needle):
    with pytest.raises(CommandError, match=needle):
        parse_command(body, cfg.actions, cfg.robot_ids)


def test_commands_become_the_teachers_messages(cfg):
    rid, op, msg = parse_command(
        {"robot": "robot2", "op": "correction", "action": "Stop", "tick": 12, "teacher": "ann"},
        cfg.actions,
        cfg.robot_ids,
    )
    assert (rid, op, msg.action, msg.tick, msg.teacher) == ("robot2", "correction", "Stop", 12, "gui:ann")
    _, op, msg = parse_command({"robot": "robot1", "op": "mode", "mode": "manual"}, cfg.actions, cfg.robot_ids)
    assert op == "mode" and msg.mode == "manual"


def test_panels_and_commands_follow_each_robots_own_space():
    from fleet.config import parse_config
    from fleet.gui.server import spaces_of
    from tests.fleet.test_config import hetero_raw

    c = parse_config(hetero_raw())
    sp = spaces_of(c)
    v = FleetView(
        c.fleet.name,
        [(e.id, e.platform) for e in c.robot_entries()],
        c.actions,
        {},
        "fifo",
        0.5,
        30.0,
        {"half_size": 1, "marks": []},
        "human",
        "wall",
        spaces=sp,
    )
    snap = {r["id"]: r for r in v.snapshot()["robots"]}
    assert snap["q1"]["actions"] == ["Talk", "CallAIBOs", "Wait"]
    assert snap["a1"]["features"] == {"Q1d": "private", "RecvdQRIOCall": "calculated"}
    acts = {r: v.actions_of(r) for r in c.robot_ids}
    assert parse_command({"robot": "q1", "op": "demonstration", "action": "CallAIBOs"}, acts, c.robot_ids)[0] == "q1"
    with pytest.raises(CommandError, match="'Play' is not one of robot q1's actions"):
        parse_command({"robot": "q1", "op": "demonstration", "action": "Play"}, acts, c.robot_ids)


def test_only_the_page_itself_may_send_commands():
    def h(**kw):  # header names as a browser sends them
        return {k.replace("_", "-"): v for k, v in kw.items()}

    ok = h(content_type="application/json; charset=utf-8", host="127.0.0.1:8080", origin="http://127.0.0.1:8080")
    assert command_refusal({**ok, "X-Flexmlfd-Token": "t"}, "http", "t") is None
    assert command_refusal({**ok, "X-Flexmlfd-Token": "t", "origin": None}, "http", "t") is None  # not a browser
    assert command_refusal({**ok, "content-type": "text/plain", "X-Flexmlfd-Token": "t"}, "http", "t")[0] == 415
    assert command_refusal({**ok, "origin": "http://evil.example", "X-Flexmlfd-Token": "t"}, "http", "t")[0] == 403
    assert command_refusal(ok, "http", "t")[0] == 403  # no token
    assert command_refusal({**ok, "X-Flexmlfd-Token": "u"}, "http", "t")[0] == 403
    assert foreign_origin("https://127.0.0.1:8080", "http", "127.0.0.1:8080")  # another scheme is another origin
    assert not foreign_origin("https://h:1", "wss", "h:1") and not foreign_origin(None, "ws", "h:1")


def test_a_page_served_beyond_loopback_needs_its_password(tmp_path):
    import base64

    def basic(user, pw):
        return "Basic " + base64.b64encode(f"{user}:{pw}".encode()).decode()

    assert password_ok(basic("teacher", "s3cret"), "s3cret") and password_ok(basic("", "s3cret"), "s3cret")
    assert not password_ok(basic("teacher", "guess"), "s3cret") and not password_ok(None, "s3cret")
    assert not password_ok("Basic !!!", "s3cret") and not password_ok("Bearer s3cret", "s3cret")
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.0.0.5") and not is_loopback("gui.example")
    assert page_password("127.0.0.1", None, env={}) is None  # loopback: the page token is enough
    with pytest.raises(OSError, match="give it a password"):
        page_password("0.0.0.0", None, env={})
    f = tmp_path / "gui-page.txt"
    f.write_text("from-file\n")
    assert page_password("0.0.0.0", str(f), env={}) == "from-file"
    assert page_password("0.0.0.0", None, env={"FLEXMLFD_GUI_PASSWORD": "from-env"}) == "from-env"
    f.write_text("")
    with pytest.raises(OSError, match="empty"):
        page_password("0.0.0.0", str(f), env={})


# ---------------------------------------------------------------- the page at seven robots (issue 18, item 5)
def test_panels_put_waiting_robots_first_in_the_selection_function_s_order(cfg):
    assert panel_order(["r1", "r2", "r3", "r4"], ["r3", "r1"]) == ["r3", "r1", "r2", "r4"]
    assert panel_order(["r1", "r2"], []) == ["r1", "r2"]
    ids = [f"r{i}" for i in range(1, 8)]
    v = view(cfg, ids, {"B1_d": "private"})
    for r in ids:
        v.on_alive("robot", r, True)
        v.on_alive("lci", r, True)
    v.on_request(req("r6", 1, 2))
    v.on_request(req("r3", 1, 4))
    v.on_request(req("r7", 1, 1))
    s = v.snapshot()
    assert [q["robot"] for q in s["queue"]] == ["r7", "r6", "r3"]  # fifo
    assert s["order"] == ["r7", "r6", "r3", "r1", "r2", "r4", "r5"]


def test_features_carry_the_units_and_not_seen_values_their_platform_declares(cfg):
    assert feature_meta("private", "real", "mm", 4000.0) == {
        "kind": "private",
        "type": "real",
        "unit": "mm",
        "unseen": 4000.0,
    }
    from fleet.gui.server import spaces_of

    meta = spaces_of(cfg)["robot1"]["meta"]
    assert meta["B1_d"] == {"kind": "private", "type": "real", "unit": "mm", "unseen": 4000.0}
    assert meta["B1_a"]["unit"] == "rad" and meta["B1_a"]["unseen"] == 1.8 and meta["B1_full"]["type"] == "bool"
    assert meta["myBeaconID"] == {"kind": "shared", "type": "discrete", "unit": "", "unseen": None}


def test_controls_are_enabled_only_when_they_can_act():
    off = can_act("cba", False, True, True, 3)
    assert not any(off.values())  # no LCI: nothing can act
    assert can_act("cba", True, True, False, 0) == {"demonstrate": True, "correct": False, "undo": False, "mode": True}
    assert can_act("cba", True, False, True, 2) == {"demonstrate": False, "correct": True, "undo": True, "mode": True}
    assert (
        can_act("manual", True, False, True, 0)["demonstrate"]
        and not can_act("manual", True, False, True, 0)["correct"]
    )
    assert not can_act("autonomous", True, True, False, 0)["demonstrate"]
    assert not can_act("off", True, False, True, 1)["correct"]
    assert not any(can_act("cba", True, True, True, 3, replay=True).values())


def test_a_replay_shows_robots_as_replay_with_the_recorded_requests(cfg):
    v = view(cfg, kinds={"B1_d": "private"}, replay=True)
    v.on_request(req("r2", 1, 1, rec="Left", conf=0.3))  # nobody's liveliness: a replay has none
    v.on_event(ev("r1", 1, "autonomous", action="Forward"))
    s = v.snapshot()
    by = {r["id"]: r for r in s["robots"]}
    assert s["replay"] is True and by["r1"]["bar"] == "replay" and by["r2"]["bar"] == "waiting"
    assert [q["robot"] for q in s["queue"]] == ["r2"] and s["order"] == ["r2", "r1"]
    assert not any(by["r2"]["can"].values())
    assert bar(False, False, False, replay=True) == "replay"


# ---------------------------------------------------------------- issue 29: a person teaching seven robots
def live(cfg, ids=("r1", "r2"), **kw):
    v = view(cfg, ids, **kw)
    for r in ids:
        v.on_alive("robot", r, True)
        v.on_alive("lci", r, True)
    return v


def panel(v, rid):
    return next(r for r in v.snapshot()["robots"] if r["id"] == rid)


def test_the_panel_keeps_a_strip_of_its_last_autonomous_steps_and_marks_a_correction(cfg):
    from fleet.gui.view import STRIP

    v = live(cfg)
    for t in range(1, STRIP + 3):
        e = ev("r1", t, "autonomous", action="Forward").model_copy(update={"confidence": 0.8, "confident": True})
        v.on_event(e)
    strip = panel(v, "r1")["recent"]
    assert [s["tick"] for s in strip] == list(range(3, STRIP + 3))  # the last STRIP, oldest first
    assert strip[0] == {
        "tick": 3,
        "episode": 0,
        "action": "Forward",
        "confidence": 0.8,
        "confident": True,
        "corrected": None,
    }
    # a correction's event names the step it relabelled (not the tick it arrived at)
    v.on_event(ev("r1", STRIP + 2, "correction", c=1, action="Left").model_copy(update={"step": 5}))
    strip = panel(v, "r1")["recent"]
    assert [s["corrected"] for s in strip if s["tick"] == 5] == ["Left"]
    assert all(s["corrected"] is None for s in strip if s["tick"] != 5)
    assert panel(v, "r1")["can"]["correct"] and not panel(v, "r2")["can"]["correct"]


def test_every_value_of_a_panel_belongs_to_the_tick_shown(cfg):
    v = live(cfg)
    # the tick's event says a request is pending before its message (and state) came: waiting, no state to judge
    v.on_event(ev("r1", 3, "request", pending=True, rid=4))
    p = panel(v, "r1")
    assert p["bar"] == "waiting" and p["pending_id"] == 4 and p["request"] is None and not p["can"]["demonstrate"]
    v.on_request(req("r1", 4, 3, rec="Left", conf=0.31).model_copy(update={"tau_conf": 0.62}))
    p = panel(v, "r1")
    assert p["request"]["tick"] == 3 and p["can"]["demonstrate"]
    assert p["request"]["sure"] is False and p["request"]["tau_conf"] == 0.62  # below its tau: not one to follow
    # an older tick's event (a copy put again) does not overwrite the newer one
    v.on_event(ev("r1", 4, "waiting", pending=True, rid=4))
    v.on_event(ev("r1", 2, "autonomous", action="Forward"))
    p = panel(v, "r1")
    assert p["tick"] == 4 and p["kind"] == "waiting" and p["bar"] == "waiting"
    # a request withdrawn by a mode switch says so
    v.on_request(req("r1", 4, 3, pending=False).model_copy(update={"reason": "mode"}))
    v.on_event(ev("r1", 5, "autonomous", action="Forward", mode="autonomous"))
    p = panel(v, "r1")
    assert p["bar"] == "executing" and p["withdrawn"]["id"] == 4 and p["withdrawn"]["reason"] == "mode"
    # a sure suggestion (the request came from the distance test): highlighted on the page
    v.on_request(req("r2", 1, 5, rec="Stop", conf=0.9).model_copy(update={"tau_conf": 0.62}))
    assert panel(v, "r2")["request"]["sure"] is True


def test_mode_hints_follow_the_docs_rule():
    from fleet.gui.view import mode_hint

    def ep(k, requests, corrections, modes=("cba",), done=True):
        return {"episode": k, "requests": requests, "corrections": corrections, "modes": list(modes), "done": done}

    rule = (2, 1, 1)  # the shipped beacon config: 2 quiet episodes, at most 1 request, back to CBA at 1 correction
    quiet = [ep(1, 5, 0), ep(2, 1, 0), ep(3, 0, 0), ep(4, 0, 0, done=False)]
    assert mode_hint("cba", quiet, rule)["to"] == "autonomous"
    assert mode_hint("cba", quiet[:2] + [ep(3, 2, 0), ep(4, 0, 0, done=False)], rule) is None  # asked twice
    assert mode_hint("cba", [ep(2, 1, 0), ep(3, 0, 1)], rule) is None  # needed a correction
    assert mode_hint("cba", [ep(2, 0, 0, ("cba", "autonomous")), ep(3, 0, 0)], rule) is None  # not a CBA episode
    assert mode_hint("cba", quiet, (0, 1, 1)) is None  # the rule is off
    # sent back to CBA in this episode (corrected while autonomous): no hint to autonomous again until
    # k whole CBA episodes more (issue 29: the hints alternated every few ticks for the rest of the episode)
    back = quiet[:3] + [ep(4, 0, 1, ("autonomous", "cba"), done=False)]
    assert mode_hint("autonomous", back, rule)["to"] == "cba" and mode_hint("cba", back, rule) is None
    assert mode_hint("autonomous", [ep(3, 0, 0), ep(4, 0, 1, ("autonomous",), done=False)], rule)["to"] == "cba"
    assert mode_hint("autonomous", [ep(3, 0, 1), ep(4, 0, 0, ("autonomous",), done=False)], rule) is None


def test_the_view_counts_requests_and_corrections_per_episode(cfg):
    v = live(cfg, mode_rule=(2, 1, 1))
    for k in (0, 1, 2):
        v.on_clock(ClockTick(tick=10 * k, time=5.0 * k, episode=k))
        e = ev("r1", 10 * k, "request", pending=True, rid=k + 1).model_copy(update={"episode": k})
        v.on_event(e)
    v.on_clock(ClockTick(tick=30, time=15.0, episode=3))
    v.on_event(ev("r1", 30, "autonomous", action="Forward").model_copy(update={"episode": 3}))
    p = panel(v, "r1")
    assert [(e["episode"], e["requests"], e["done"]) for e in p["episodes"]] == [
        (0, 1, True),
        (1, 1, True),
        (2, 1, True),
        (3, 0, False),
    ]
    assert p["hint"]["to"] == "autonomous"


def test_the_end_says_why_and_where_the_files_are(cfg, tmp_path):
    import json

    from fleet.gui.end import end_of, verdict

    assert verdict(True, 600, 1.0, 14400.0, 3).startswith("learned: 3 whole episodes in a row")
    assert "training cap" in verdict(False, 14400, 1.0, 14400.0, 3)
    assert "told to stop" in verdict(False, 100, 1.0, 14400.0, 3)
    e = end_of(cfg, tmp_path, 10, wait_s=0.0)  # no clock files here
    assert e["learned"] is None and e["files"]["summary"] == str(tmp_path.resolve() / "summary.json")
    (tmp_path / "episodes.json").write_text(
        json.dumps({"episodes": [], "learned": False, "ticks": 10, "tick_s": 1.0, "wall_time_s": 3.0})
    )
    (tmp_path / "events.jsonl").write_text("")
    e = end_of(cfg, tmp_path, 10, wait_s=0.0)
    assert e["learned"] is False and "told to stop" in e["why"] and e["rows"][0][0] == "training time (simulated)"
    assert "flexmlfd evaluate" in e["evaluate"]
    v = live(cfg)
    v.on_clock(ClockTick(tick=10, time=5.0, episode=1, stop=True))
    v.end = e
    s = v.snapshot()
    assert s["finished"] and s["end"]["learned"] is False
    assert all(r["bar"] == "finished" and not any(r["can"].values()) for r in s["robots"])


def test_a_person_can_hold_a_robot_still_to_judge_it(cfg):
    from fleet.bus.messages import ModeChange

    robots = cfg.robot_ids
    rid, op, msg = parse_command(
        {"robot": robots[0], "op": "hold", "hold": True, "mode": "autonomous"}, ACTIONS, robots
    )
    assert op == "hold" and msg == ModeChange(mode="autonomous", hold=True, teacher="gui:teacher")
    with pytest.raises(CommandError, match="not true or false"):
        parse_command({"robot": robots[0], "op": "hold", "hold": "yes", "mode": "cba"}, ACTIONS, robots)
    v = live(cfg)
    v.on_event(ev("r1", 3, "idle", mode="autonomous").model_copy(update={"held": True}))
    p = panel(v, "r1")
    assert p["bar"] == "held" and p["held"] is True
    v.on_event(ev("r1", 4, "autonomous", action="Forward", mode="autonomous"))
    assert panel(v, "r1")["bar"] == "executing"
