"""The live status line of `flexmlfd run` as plain logic: records of OUT/events.jsonl and
OUT/clock.jsonl folded into figures, and the line that says them."""

import io
import json

from fleet.launch.status import Follow, Progress, StatusLine, figures, line, rate, starting_line
from fleet.metrics import EventRecord


def ev(t, r, k="autonomous", d=0, c=0, p=False, e=0):
    return EventRecord(
        tick=t,
        time=round(0.1 * t, 3),
        episode=e,
        robot=r,
        kind=k,
        action="Forward",
        pending=p,
        request_id=None,
        demonstrations=d,
        corrections=c,
        mode="cba",
    )


def test_figures_are_the_latest_tick_and_every_robots_latest_counts():
    p = Progress()
    assert figures(p)["tick"] is None and line(figures(p)) == "fleet up: waiting for tick 0"
    for rec in (
        ev(0, "robot1", "request", p=True),
        ev(0, "robot2", "request", p=True),
        ev(1, "robot1", "demonstrated", d=1),
        ev(1, "robot2", "autonomous", d=2, c=1, e=1),
    ):
        p.take_event(rec)
    p.take_event(ev(0, "robot1", "request", p=True))  # a late copy of an older tick changes nothing
    for t in (0, 1):
        p.take_decision({"tick": t, "done": False, "reset": False, "stop": False})
    f = figures(p)
    assert f == {
        "tick": 1,
        "time": 0.1,
        "episode": 1,
        "demonstrations": 3,
        "corrections": 1,
        "pending": 0,
        "autonomy": 0.5,
        "robots": 2,
    }
    assert line(f, 12.34) == (
        "tick 1  t 0.1 s  episode 1  demos 3  corrections 1  pending 0/2  autonomy 50%  12.3 ticks/s"
    )
    assert not p.stop
    p.take_decision({"tick": 2, "done": True, "reset": True, "stop": True})
    assert p.stop and figures(p)["tick"] == 2


def test_pending_counts_robots_whose_latest_event_has_a_request():
    p = Progress()
    for rec in (ev(5, "robot1", "request", p=True), ev(5, "robot2", "waiting", p=True), ev(5, "robot3")):
        p.take_event(rec)
    f = figures(p)
    assert f["pending"] == 2 and abs(f["autonomy"] - 1 / 3) < 1e-9


def test_rate_and_starting_line():
    assert rate([]) is None and rate([(1.0, 3)]) is None and rate([(1.0, 3), (1.0, 4)]) is None
    assert rate([(10.0, 0), (12.0, 50)]) == 25.0
    assert (
        starting_line(5, 9, ["lci robot1", "clock main"])
        == "starting: 5/9 processes up: waiting for lci robot1, clock main"
    )
    assert starting_line(2, 9, [f"robot robot{i}" for i in range(7)]).endswith("robot robot3, ...")
    assert starting_line(9, 9, []) == "starting: 9/9 processes up"


def test_follow_reads_complete_lines_as_a_file_grows_and_again_when_it_is_replaced(tmp_path):
    f = tmp_path / "events.jsonl"
    fol = Follow(f)
    assert fol.new() == ([], False)  # not there yet
    f.write_text(json.dumps({"tick": 0}) + "\n" + '{"tick": 1')  # the second line half written
    assert fol.new() == ([{"tick": 0}], False)
    with open(f, "a") as w:
        w.write("}\n")
    assert fol.new() == ([{"tick": 1}], False)
    tmp = tmp_path / "events.jsonl.tmp"  # as a restarted clock rewrites it
    tmp.write_text(json.dumps({"tick": 0}) + "\n")
    tmp.replace(f)
    assert fol.new() == ([{"tick": 0}], True)


def test_not_on_a_terminal_a_plain_line_at_once_then_at_most_every_period(tmp_path):
    out = io.StringIO()
    s = StatusLine(tmp_path, stream=out, tty=False, every_s=3600)
    s.starting(0, 9, ["policy policy"])
    s.starting(3, 9, ["clock main"])  # within the period: not printed
    (tmp_path / "clock.jsonl").write_text(json.dumps({"tick": 0, "done": False, "reset": False, "stop": False}) + "\n")
    (tmp_path / "events.jsonl").write_text(json.dumps(ev(0, "robot1").as_json()) + "\n")
    s.update()
    s.close()  # the last state, once
    assert out.getvalue().splitlines() == [
        "starting: 0/9 processes up: waiting for policy policy",
        "tick 0  t 0.0 s  episode 0  demos 0  corrections 0  pending 0/1  autonomy 100%",
    ]
