"""Ball sorting: the teacher's rules (pure), the arrival schedule, the PyBullet station (a ball rolls
down the ramp, a sort drops it in a bin, a handover puts a ball on the ramp), and one whole fleet
learning it (integration)."""

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from fleet.config import SHIPPED, load_config
from fleet.domains import load_domain
from fleet.domains.interface import Peers
from fleet.metrics import FROM_TEACHER_LOGS
from fleet.tasks.ball_sorting import DEFAULT_BINS, BallSorting, Ctx, colour_of, episode_done, oracle
from sim.ball_world import COLOURS, BallParams, BallSortingKind, BallWorld, bins_of, read_colour, schedule
from sim.ball_world import DEFAULT_BINS as WORLD_BINS
from sim.platforms import HUMANOID

ROOT = Path(__file__).resolve().parents[2]
CONFIG = SHIPPED / "ball_sorting.toml"
CTX = Ctx(stations=(("qrio1", "red", "yellow"), ("qrio2", "yellow", "blue")), feeder="qrio1")
Q1, Q2 = BallSorting().for_robot(CTX, "qrio1"), BallSorting().for_robot(CTX, "qrio2")


def state(have=1, sent=1, mate=1, colour=None, rgb=None):
    r, g, b = rgb if rgb is not None else (COLOURS[colour] if colour else (0.0, 0.0, 0.0))
    return {
        "HaveBall": float(have),
        "SentHaveBall": float(sent),
        "TeammateHaveBall": float(mate),
        "BallColorR": r,
        "BallColorG": g,
        "BallColorB": b,
    }


# ------------------------------------------------------------------ rules
def test_tell_first_then_wait_without_a_ball():
    assert oracle(state(have=1, sent=0, colour="red"), Q1) == ("SendHaveBall", frozenset({"SendHaveBall"}))
    assert oracle(state(have=0, sent=1), Q2)[0] == "SendHaveBall"
    for mate in (0, 1):
        assert oracle(state(have=0, sent=0, mate=mate), Q1)[0] == "Wait"
        assert oracle(state(have=0, sent=0, mate=mate), Q2)[0] == "Wait"


def test_sort_own_colours_pass_the_others():
    for mate in (0, 1):
        assert oracle(state(colour="red", mate=mate), Q1)[0] == "SortBallLeft"
        assert oracle(state(colour="blue", mate=mate), Q1)[0] == "PassBallRamp"
        assert oracle(state(colour="red", mate=mate), Q2)[0] == "PassBallRamp"
        assert oracle(state(colour="blue", mate=mate), Q2)[0] == "SortBallRight"


def test_yellow_is_shared_only_by_the_feeder():
    assert oracle(state(colour="yellow", mate=0), Q1)[0] == "PassBallRamp"  # teammate's queue empty
    assert oracle(state(colour="yellow", mate=1), Q1)[0] == "SortBallRight"
    # station 2 sorts every yellow ball it gets, so a yellow ball never goes back and forth
    assert oracle(state(colour="yellow", mate=0), Q2)[0] == "SortBallLeft"
    assert oracle(state(colour="yellow", mate=1), Q2)[0] == "SortBallLeft"


def test_every_label_is_crisp():
    for ctx in (Q1, Q2):
        for have in (0, 1):
            for sent in (0, 1):
                for mate in (0, 1):
                    for c in COLOURS:
                        best, ok = oracle(state(have, sent, mate, c if have else None), ctx)
                        assert ok == frozenset({best})


def test_colour_noise_never_changes_the_colour():
    rng = np.random.default_rng(3)
    sigma = BallParams().colour_sigma
    for c in COLOURS:
        for _ in range(3000):
            assert colour_of(*read_colour(c, sigma, rng)) == c


def test_episode_done_needs_every_world_empty():
    empty = {"to_come": 0.0, "on_ramp": 0.0, "in_flight": 0.0}
    assert episode_done({"qrio1": {"world": empty}, "qrio2": {"world": empty}}, CTX)
    assert not episode_done({"qrio1": {"world": empty}, "qrio2": {"world": {**empty, "in_flight": 1.0}}}, CTX)
    assert not episode_done({"qrio1": {"world": {**empty, "to_come": 2.0}}, "qrio2": {"world": empty}}, CTX)
    assert not episode_done({"qrio1": {"world": {**empty, "on_ramp": 1.0}}, "qrio2": {"world": empty}}, CTX)
    assert not episode_done({"qrio1": {"world": empty}, "qrio2": {"world": {}}}, CTX)  # no facts yet
    assert not episode_done({}, CTX)


# ------------------------------------------------------------------ config
def test_config_is_valid_and_the_world_and_rules_agree_on_the_bins():
    from fleet.validate import validate

    cfg = load_config(CONFIG)
    validate(cfg, str(CONFIG))
    task = load_domain("ball_sorting").rules()
    assert task.uses_world_facts
    ctx = task.context(cfg)
    assert ctx.feeder == "qrio1"
    assert bins_of(cfg.task, cfg.robot_ids) == {r: (lb, rb) for r, lb, rb in ctx.stations}
    assert WORLD_BINS == DEFAULT_BINS
    assert bins_of({}, cfg.robot_ids) == {
        r: (lb, rb) for r, lb, rb in task.context(cfg.model_copy(update={"task": {}})).stations
    }
    assert cfg.clock.max_episode_s <= 120 and cfg.clock.tick_s <= 0.5


def test_config_errors_name_the_key():
    task = load_domain("ball_sorting").rules()
    cfg = load_config(CONFIG)
    with pytest.raises(ValueError, match="two robots"):
        task.check_config(
            load_config(CONFIG, {"robots.entries": [{"id": f"q{i}", "platform": "humanoid"} for i in range(3)]})
        )
    with pytest.raises(ValueError, match="no station sorts"):
        task.check_config(cfg.model_copy(update={"task": {"stations": {"qrio2": {"left": "yellow", "right": "red"}}}}))
    with pytest.raises(ValueError, match="feeder"):
        task.check_config(cfg.model_copy(update={"task": {"feeder": "nobody"}}))
    with pytest.raises(ValueError, match="SendHaveBall"):
        task.check_config(cfg.model_copy(update={"actions": ["Wait", "SortBallLeft", "SortBallRight", "PassBallRamp"]}))
    with pytest.raises(ValueError, match="unknown keys"):
        BallSortingKind().check(cfg.model_copy(update={"world": {"ramp_len": 1.0}}))


# ------------------------------------------------------------------ schedule
def test_schedule_is_deterministic_and_in_range():
    p = BallParams()
    for ep in range(20):
        for st in (0, 1):
            a = schedule(7, ep, st, p.balls[st], p.arrive_window_s)
            assert a == schedule(7, ep, st, p.balls[st], p.arrive_window_s)
            lo, hi = p.balls[st]
            assert lo <= len(a) <= hi
            assert all(0 <= t < p.arrive_window_s and c in COLOURS for t, c in a)
            assert [t for t, _ in a] == sorted(t for t, _ in a)
    assert any(schedule(7, 0, 0, (4, 6), 20.0) != schedule(7, e, 0, (4, 6), 20.0) for e in range(1, 5))
    assert schedule(7, 0, 0, (4, 6), 20.0) != schedule(8, 0, 0, (4, 6), 20.0)


# ------------------------------------------------------------------ the PyBullet station
@pytest.fixture
def station():
    w = BallWorld(BallParams(), 2, 0, 1, 0.5, ("red", "yellow"))
    w.reset(0)
    w.to_come = []  # the tests put balls where they want them
    yield w
    w.close()


def run_until_held(w, ticks=10):
    rng = np.random.default_rng(0)
    for _ in range(ticks):
        w.step(None)
        if w.sense(rng, Peers())["HaveBall"]:
            return True
    return False


def test_a_ball_rolls_down_to_the_pick_up_spot(station):
    w = station
    w.to_come = [(0.0, "red")]
    w.step(None)
    (ball,) = w.balls
    z0 = w.bc.getBasePositionAndOrientation(ball.body)[0][2]
    assert w.front() is None  # at the top, not yet at the pick-up spot
    assert run_until_held(w)
    pos, _ = w.bc.getBasePositionAndOrientation(ball.body)
    assert np.linalg.norm(np.array(pos) - w.pick) < w.p.pick_tol and pos[2] < z0 - 0.1
    s = w.sense(np.random.default_rng(1), Peers())
    assert s["HaveBall"] == 1.0 and colour_of(s["BallColorR"], s["BallColorG"], s["BallColorB"]) == "red"


def test_balls_queue_behind_the_front_one(station):
    w = station
    w.to_come = [(0.0, c) for c in ("red", "yellow", "blue")]
    for _ in range(8):
        w.step(None)
    assert len(w.balls) == 3 and w.front() is not None and w.front().colour == "red"
    w.step("SortBallLeft")
    assert run_until_held(w, 4) and w.front().colour == "yellow"


def test_a_sort_drops_the_ball_in_the_bin(station):
    w = station
    w.to_come = [(0.0, "red"), (0.0, "yellow")]
    assert run_until_held(w)
    w.step("SortBallLeft")  # red: the left bin is red
    for _ in range(3):
        w.step(None)
    (binned,) = w.binned
    pos, _ = w.bc.getBasePositionAndOrientation(binned.body)
    bx, by = w.bin_xy["left"]
    assert abs(pos[0] - bx) < 0.1 and abs(pos[1] - by) < 0.1 and pos[2] < 0.05  # lying in the bin
    assert w.facts()["sorted_right"] == 1 and w.facts()["sorted_wrong"] == 0
    assert run_until_held(w)
    w.step("SortBallLeft")  # yellow into the red bin
    assert w.facts()["sorted_wrong"] == 1
    w.step("SortBallRight")  # nothing held: nothing happens
    assert w.facts()["sorted_right"] == 1 and w.facts()["sorted_wrong"] == 1


def test_a_pass_leaves_the_world_and_a_handover_arrives_on_the_ramp(station):
    w = station
    w.to_come = [(0.0, "blue")]
    assert run_until_held(w)
    w.step("PassBallRamp")
    assert w.take_handovers() == [(1, {"colour": "blue"})]
    f = w.facts()
    assert f["in_flight"] == 1 and f["on_ramp"] == 0 and f["passed"] == 1
    w.step(None)
    assert w.take_handovers() == [] and w.facts()["in_flight"] == 0
    # the other way: the teammate hands a ball over, it appears at the top and rolls down
    w.receive(1, {"colour": "yellow"})
    assert w.facts()["to_come"] == 1
    w.step(None)
    assert len(w.balls) == 1 and w.facts()["to_come"] == 0 and w.facts()["received"] == 1
    pos, _ = w.bc.getBasePositionAndOrientation(w.balls[0].body)
    assert pos[0] < w.top[0] + 0.3 and pos[2] > w.pick[2] + 0.05  # it came in at the top, half a second ago
    assert run_until_held(w) and w.front().colour == "yellow"
    with pytest.raises(ValueError):
        w.receive(1, {"colour": "green"})


def test_send_have_ball_and_the_teammates_word(station):
    w = station
    rng = np.random.default_rng(0)
    assert w.sense(rng, Peers())["SentHaveBall"] == 0
    w.to_come = [(0.0, "red")]
    assert run_until_held(w)
    assert w.sense(rng, Peers())["SentHaveBall"] == 0  # not told yet
    w.step("SendHaveBall")
    assert w.sense(rng, Peers())["SentHaveBall"] == 1
    w.step("SortBallLeft")
    w.step("SendHaveBall")
    assert w.sense(rng, Peers())["SentHaveBall"] == 0
    mate = Peers(shared={1: {"SentHaveBall": 1.0}}, platforms={1: "humanoid"})
    assert w.sense(rng, mate)["TeammateHaveBall"] == 1
    assert w.sense(rng, Peers(shared={1: {"SentHaveBall": 0.0}}, platforms={1: "humanoid"}))["TeammateHaveBall"] == 0
    assert w.sense(rng, Peers(platforms={1: "humanoid"}))["TeammateHaveBall"] == 0  # said nothing yet


def test_senses_every_configured_feature_within_its_range():
    cfg = load_config(CONFIG)
    for rid in cfg.robot_ids:
        w = BallSortingKind().make(cfg, rid)
        try:
            w.reset(0)
            rng = np.random.default_rng(0)
            for k in range(60):
                s = w.sense(rng, Peers(shared={1 - cfg.index_of(rid): {"SentHaveBall": float(k % 2)}}))
                for f in cfg.for_robot(rid).features:
                    assert f.name in s and f.min <= s[f.name] <= f.max, (f.name, s)
                    offered = HUMANOID.feature(f.name)
                    assert offered is not None and offered.kind == f.kind
                w.step("SortBallLeft" if s["HaveBall"] and k % 3 == 0 else None)
        finally:
            w.close()


def test_a_reset_starts_the_schedule_again(station):
    w = station
    w.reset(3)
    first = list(w.to_come)
    for _ in range(50):
        w.step("SortBallLeft")
    w.reset(3)
    assert w.to_come == first and w.balls == [] and w.binned == [] and w.facts()["sorted_right"] == 0


def test_the_map_marks_four_bins():
    a = BallSortingKind().arena(load_config(CONFIG))
    assert a["half_size"] > 0 and len(a["marks"]) == 4
    assert all(abs(m["x"]) <= a["half_size"] and abs(m["y"]) <= a["half_size"] for m in a["marks"])


# ------------------------------------------------------------------ the whole fleet
WALL = {"wall_time_s", "clock_wall_time_s", "ticks_per_s"}


@pytest.mark.integration
def test_ball_sorting_learns(tmp_path):
    from fleet.launch.launcher import run
    from fleet.logs.reader import read_mcap, session_summary
    from lci.log import read_log

    session = tmp_path / "session.mcap"
    s = run(str(CONFIG), str(tmp_path), {}, record=str(session))
    assert s["learned"] is True and s["robots"] == 2 and s["policy"] == "individual"
    demonstrated = Counter()
    for rid, n in s["demonstrations_per_robot"].items():
        log = read_log(tmp_path / "logs" / f"{rid}.mcap")
        recs = [r for _, r, _ in log.records]
        assert sum(r.kind == "demonstration" for r in recs) == n > 0
        assert set(recs[0].state.private) == {"HaveBall", "BallColorR", "BallColorG", "BallColorB"}
        assert set(recs[0].state.shared) == {"SentHaveBall"}
        assert set(recs[0].state.calculated) == {"TeammateHaveBall"}
        demonstrated.update(r.action for r in recs if r.kind == "demonstration")
    assert demonstrated["PassBallRamp"] >= 1 and demonstrated["SendHaveBall"] >= 1
    # a passed ball really left one world and arrived in the other: the handover went over Zenoh and
    # the receiving robot's world counted it
    rec = read_mcap(session)
    handovers = [m for m in rec.messages if "/handover/" in m.topic]
    assert handovers
    received = {}
    for m in rec.messages:
        if m.topic.endswith("/status"):
            rid = m.topic.split("/")[-2]
            received[rid] = max(received.get(rid, 0), json.loads(m.data).get("world", {}).get("received", 0))
    targets = {m.topic.split("/")[-1] for m in handovers}
    assert all(received.get(t, 0) >= 1 for t in targets)
    # the session log alone gives the same summary (episodes end on the worlds' facts there too)
    again = session_summary(rec)
    assert {k: v for k, v in s.items() if k not in WALL | set(FROM_TEACHER_LOGS)} == {
        k: v for k, v in again.items() if k not in WALL
    }
