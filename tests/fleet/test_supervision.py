"""The launcher's supervision rules as plain logic: the restart budget, the log tail, what --resume keeps."""

import pytest

from fleet.launch.session_files import SESSION_FILES, free_part, keep_earlier
from fleet.launch.supervision import RestartBudget, tail
from fleet.lockstep.clock_state import CLOCK_FILES, how_to_start


def test_the_budget_allows_intensity_restarts_in_any_window_of_period():
    b = RestartBudget(intensity=3, period_s=60.0)
    assert [b.allow(t) for t in (0.0, 1.0, 2.0)] == [True, True, True]
    assert b.allow(3.0) is False  # a fourth within the minute
    assert b.recent(3.0) == 3
    assert b.allow(60.5) is True  # the one at 0 s has left the window
    assert b.allow(61.5) is True and b.allow(61.6) is False
    assert b.total == 5  # refused restarts are not counted


def test_a_process_that_dies_now_and_then_is_restarted_however_long_the_run():
    b = RestartBudget(intensity=5, period_s=60.0)
    assert all(b.allow(t * 13.0) for t in range(100))  # 100 deaths, one every 13 s
    assert b.total == 100


def test_a_budget_of_zero_restarts_nothing():
    assert RestartBudget(intensity=0, period_s=1.0).allow(0.0) is False


def test_tail_quotes_the_last_lines(tmp_path):
    f = tmp_path / "p.log"
    f.write_text("".join(f"line {i}\n" for i in range(100)))
    assert tail(f, 3) == "line 97\nline 98\nline 99"
    assert "cannot read" in tail(tmp_path / "missing.log")


def test_resume_keeps_the_earlier_sessions_records_beside(tmp_path):
    assert keep_earlier(tmp_path) is None  # nothing yet
    for name in SESSION_FILES:
        (tmp_path / name).write_text(f"first {name}\n")
    first = keep_earlier(tmp_path)
    assert first == tmp_path / "earlier" / "1"
    assert not any((tmp_path / n).exists() for n in SESSION_FILES)
    (tmp_path / "events.jsonl").write_text("second\n")
    second = keep_earlier(tmp_path)
    assert second == tmp_path / "earlier" / "2"
    assert (first / "teacher-sim.jsonl").read_text() == "first teacher-sim.jsonl\n"
    assert (second / "events.jsonl").read_text() == "second\n"


def test_a_clock_started_again_under_compose_goes_on_only_with_a_session_it_had_not_finished(tmp_path):
    assert how_to_start(tmp_path, "unfinished") == "fresh"  # an empty volume
    (tmp_path / "events.jsonl").write_text("")  # killed before its first decision: nothing to go on from
    assert how_to_start(tmp_path, "unfinished") == "fresh"
    (tmp_path / "clock.jsonl").write_text('{"tick": 0, "done": false, "reset": false, "stop": false}\n')
    assert how_to_start(tmp_path, "unfinished") == "rejoin"  # the restart policy brought it back mid-session
    (tmp_path / "episodes.json").write_text("{}")
    assert how_to_start(tmp_path, "unfinished") == "after"  # another `docker compose up` on a finished session
    # the launcher says which: a first start never rejoins, a restart always does
    assert how_to_start(tmp_path, "never") == "fresh" and how_to_start(tmp_path, "always") == "rejoin"
    with pytest.raises(ValueError, match="'sometimes'"):
        how_to_start(tmp_path, "sometimes")
    # after a finished session the clock keeps only its own records: the teacher's file, which its
    # container may have open for appending, stays where it is
    (tmp_path / "teacher-sim.jsonl").write_text("teacher\n")
    kept = keep_earlier(tmp_path, CLOCK_FILES)
    assert sorted(p.name for p in kept.iterdir()) == ["clock.jsonl", "episodes.json", "events.jsonl"]
    assert (tmp_path / "teacher-sim.jsonl").exists() and how_to_start(tmp_path, "unfinished") == "fresh"


def test_a_recorder_started_again_on_its_file_goes_on_in_the_next_free_part(tmp_path):
    first = tmp_path / "session.mcap"
    assert free_part(first) == first
    first.write_bytes(b"x")
    assert free_part(first) == tmp_path / "session.1.mcap"
    (tmp_path / "session.1.mcap").write_bytes(b"x")
    assert free_part(first) == tmp_path / "session.2.mcap"


def test_a_restarted_clock_rebuilds_its_episodes_from_what_it_wrote(tmp_path):
    """The clock's bookkeeping fed the same ticks live and from its two files ends in the same state."""
    import copy
    import json
    import random

    from fleet.lockstep import clock_state
    from fleet.lockstep.episodes import Episodes
    from fleet.metrics import EventRecord

    rng = random.Random(3)
    live = Episodes(tick_s=1.0, max_episode_s=8.0)
    counts = {"r1": [0, 0], "r2": [0, 0]}
    events, decisions = [], []
    for t in range(60):
        got = {}
        for r in counts:
            kind = rng.choice(["autonomous", "autonomous", "request", "waiting"])
            counts[r][0] += kind == "request" and rng.random() < 0.5
            counts[r][1] += kind == "autonomous" and rng.random() < 0.1
            got[r] = EventRecord(
                tick=t,
                time=float(t),
                episode=live.episode,
                robot=r,
                kind=kind,
                action=None,
                pending=kind != "autonomous",
                request_id=None,
                demonstrations=counts[r][0],
                corrections=counts[r][1],
            )
            events.append(got[r])
        done = rng.random() < 0.15
        reset = live.on_tick(t, float(t), got, done)
        decisions.append(json.loads(clock_state.decision(t, done, reset, False)))
        if t == 49:
            at_49 = copy.deepcopy(live)  # the clock as it was when it died, after deciding tick 49
    (tmp_path / "events.jsonl").write_text("".join(json.dumps(e.as_json()) + "\n" for e in events) + '{"tick": 60, "r')
    (tmp_path / "clock.jsonl").write_text("".join(json.dumps(d) + "\n" for d in decisions[:50]))
    again = Episodes(tick_s=1.0, max_episode_s=8.0)
    r = clock_state.rebuild(
        again, clock_state.read_lines(tmp_path / "events.jsonl"), clock_state.read_lines(tmp_path / "clock.jsonl"), 1.0
    )
    assert r.tick == 50 and r.reset == decisions[49]["reset"] and r.stop is False
    assert r.records == [e for e in events if e.tick < 50]  # the undecided ticks' events come again
    assert r.events == [e.as_json() for e in r.records]
    assert (tmp_path / "events.jsonl").read_text().endswith("}\n")  # the cut-short line is gone
    assert again.list and again.list == at_49.list
    assert (again.episode, again.start_tick, again.requests, again.learned, again.start_counts) == (
        at_49.episode,
        at_49.start_tick,
        at_49.requests,
        at_49.learned,
        at_49.start_counts,
    )
    assert (again.pending_verdict is None) == (at_49.pending_verdict is None)
    assert clock_state.rebuild(Episodes(1.0, 8.0), [], [], 1.0) is None  # nothing decided: a fresh start


def test_stop_announced_reads_the_clocks_last_decision(tmp_path):
    from fleet.launch.supervision import stop_announced

    p = tmp_path / "clock.jsonl"
    assert not stop_announced(p)  # no clock yet
    p.write_text('{"tick": 0, "done": false, "reset": true, "stop": false}\n')
    assert not stop_announced(p)
    p.write_text(p.read_text() + '{"tick": 1, "done": true, "reset": false, "stop": true}\n{"tick": 2, "do')
    assert stop_announced(p)  # a half-written line after it is skipped


def test_cause_is_the_exception_that_ended_the_traceback_or_the_last_error_logged():
    from fleet.launch.supervision import cause

    log = (
        'INFO policy: starting\nTraceback (most recent call last):\n  File "x.py", line 3, in <module>\n'
        "    raise ValueError('no')\nValueError: classifier sklearn.svm.LinearSVC has no predict_proba: CBA "
        "needs a confidence\n"
    )
    assert cause(log) == "ValueError: classifier sklearn.svm.LinearSVC has no predict_proba: CBA needs a confidence"
    chained = (
        log + "\nDuring handling of the above exception, another exception occurred:\n\nTraceback (most "
        'recent call last):\n  File "y.py"\nzenoh.ZError: session closed\n'
    )
    assert cause(chained) == "zenoh.ZError: session closed"  # the last one raised
    assert (
        cause("12:00 WARNING lci: slow\n12:01 ERROR lci: cannot open robot1.mcap: disk full\nbye\n")
        == "12:01 ERROR lci: cannot open robot1.mcap: disk full"
    )
    assert cause("ValueError: printed, not raised\n") is None  # no traceback, no ERROR line
    assert cause("") is None


def test_a_failure_names_the_role_its_cause_and_quotes_its_log(tmp_path):
    from fleet.launch.processes import Proc, failure

    p = Proc("policy", "policy", [], tmp_path / "policy-service.log")
    p.log_path.write_text('Traceback (most recent call last):\n  File "n.py"\nValueError: bad thing\n')
    msg = failure(p, 1, "it died 6 times in 60 s")
    first, second = msg.splitlines()[:2]
    assert first == "policy policy exited with 1: ValueError: bad thing"
    assert second == f"it died 6 times in 60 s. The last lines of {p.log_path}:"
    assert msg.endswith("ValueError: bad thing")


def test_logs_without_records_are_not_demonstration_logs_to_protect(tmp_path):
    from fleet.launch.launcher import demonstration_logs
    from lci.log import DemoLog, LogRecord

    assert demonstration_logs(tmp_path / "none") == ([], [])
    empty = DemoLog(tmp_path / "robot1.mcap", {}, {})
    empty.close()
    assert demonstration_logs(tmp_path) == ([], [tmp_path / "robot1.mcap"])
    full = DemoLog(tmp_path / "robot2.mcap", {"demonstration": "demonstration"}, {})
    full.append(
        LogRecord(
            seq=1, kind="demonstration", robot="robot2", policy="robot2", tick=3, time=0.3, episode=0, action="Stop"
        ),
        1,
    )
    full.close()
    assert demonstration_logs(tmp_path) == ([tmp_path / "robot2.mcap"], [tmp_path / "robot1.mcap"])
    (tmp_path / "robot3.mcap").write_bytes(b"x")  # not a log at all: kept (and protected)
    assert demonstration_logs(tmp_path)[0] == [tmp_path / "robot2.mcap", tmp_path / "robot3.mcap"]
    (tmp_path / "robot3.mcap").unlink()
    cut = (tmp_path / "robot1.mcap").read_bytes()
    (tmp_path / "robot1.mcap").write_bytes(cut[: len(cut) // 2])  # a writer killed before its footer
    assert demonstration_logs(tmp_path) == ([tmp_path / "robot2.mcap"], [tmp_path / "robot1.mcap"])


def test_cause_is_the_command_lines_own_error_when_there_is_no_traceback():
    from fleet.launch.supervision import cause

    log = "INFO lci/robot2: closed\nflexmlfd: [Errno 20] Not a directory: '/x/logs'\n"
    assert cause(log) == "flexmlfd: [Errno 20] Not a directory: '/x/logs'"
    assert (
        cause("flexmlfd: bad config:\nx.toml: robots.count = 0: too few\n")
        == "flexmlfd: bad config: x.toml: robots.count = 0: too few"
    )
