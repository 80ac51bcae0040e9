import dataclasses
import json

import pytest

from fleet import metrics
from fleet.metrics import EventRecord


def r(t, robot, kind, pending=False, q=None, d=0, c=0, mode="cba"):
    return EventRecord(
        tick=t,
        time=t * 0.5,
        episode=0,
        robot=robot,
        kind=kind,
        action=None,
        pending=pending,
        request_id=q,
        demonstrations=d,
        corrections=c,
        mode=mode,
    )


# two robots, tick 0.5 s: A asks at t=1 (answered after 3 ticks), B asks at t=2 (answered after 1)
RECS = [
    r(0, "A", "autonomous"),
    r(0, "B", "autonomous"),
    r(1, "A", "request", True, 1),
    r(1, "B", "autonomous"),
    r(2, "A", "waiting", True, 1),
    r(2, "B", "request", True, 1),
    r(3, "A", "waiting", True, 1, d=0),
    r(3, "B", "autonomous", d=1),
    r(4, "A", "demonstrated", d=1),
    r(4, "B", "autonomous", d=1, c=1),
    r(5, "A", "autonomous", d=1),
    r(5, "B", "request", True, 2, d=1, c=1),
]


def test_longest_request_period_and_simultaneous_requests():
    assert metrics.longest_request_period(RECS, 0.5) == pytest.approx(1.5)  # ticks 1..3
    assert metrics.simultaneous_requests(RECS, 0.5) == {0: 1.0, 1: 1.5, 2: 0.5}


def test_waits_and_mean_wait():
    w = metrics.request_waits(RECS, 0.5)
    assert [(x["robot"], x["request_id"], x["wait_s"]) for x in w] == [("A", 1, 1.5), ("B", 1, 0.5), ("B", 2, 0.5)]
    assert metrics.mean_wait(RECS, 0.5) == pytest.approx(2.5 / 3)


def test_autonomy_and_waiting_fraction_and_counts():
    a = metrics.autonomy_series(RECS, 0.5, window_s=1.0, every_s=1.0)
    assert a[0] == [1.0, 0.75]  # ticks 0-1 (a window of 2 ticks): 3 of 4 steps autonomous
    assert metrics.waiting_fraction(RECS) == {"A": 0.5, "B": 2 / 6}
    assert metrics.final_counts(RECS) == ({"A": 1, "B": 1}, {"A": 0, "B": 1})


def test_training_time_is_the_end_of_the_first_clean_episode():
    eps = [{"end_time": 10.0, "clean": False}, {"end_time": 25.0, "clean": True}]
    assert metrics.training_time(eps, True, 200, 0.5) == 25.0
    assert metrics.training_time(eps[:1], False, 200, 0.5) == 100.0


def test_waiting_series_and_ticks_before_a_robot_joined():
    # C is off (not yet in the fleet) for ticks 0-3: its ticks count for nothing
    recs = RECS + [r(t, "C", "idle", mode="off") for t in range(4)] + [r(t, "C", "request", True, 1) for t in (4, 5)]
    assert metrics.waiting_fraction(recs)["C"] == 1.0
    s = metrics.waiting_series(RECS, 0.5, bin_s=1.0)  # bins of 2 ticks
    assert s == [[1.0, 0.25], [2.0, 0.75], [3.0, 0.25]]


def test_return_on_human_effort():
    assert metrics.return_on_human_effort(6, 120.0) == 3.0
    assert metrics.return_on_human_effort(0, 0.0) == 0.0
    # no teacher time: a run's summary says infinite, the experiments' aggregates 0 (what each said before)
    assert metrics.return_on_human_effort(2, 0.0) == float("inf")
    assert metrics.return_on_human_effort(2, 0.0, untaught=0.0) == 0.0


def test_the_aggregates_rohe_is_the_metrics_one():
    from fleet.experiments.aggregate import rohe

    s = {"episodes_completed": 9, "teacher_time_s": 120.0, "demonstrations_total": 0, "corrections_total": 0}
    assert rohe(s) == metrics.return_on_human_effort(9, 120.0) == 4.5
    assert rohe({**s, "teacher_time_s": 0.0}) == 0.0


def test_requests_per_episode_and_mode_changes():
    recs = [dataclasses.replace(x, episode=0 if x.tick < 3 else 1) for x in RECS]
    assert metrics.requests_per_episode(recs) == {"A": [1, 0], "B": [1, 1]}
    modes = [
        r(0, "A", "idle", mode="off"),
        r(1, "A", "request"),
        r(2, "A", "autonomous", mode="autonomous"),
        r(3, "A", "request"),
        r(0, "B", "autonomous"),
        r(1, "B", "idle", mode="manual"),
    ]
    # A's join from "off" is not a change; to autonomous and back to cba are two; B to manual is one
    assert metrics.mode_changes(modes) == {"A": 2, "B": 1}


def test_a_record_is_written_with_words_and_read_back_also_from_the_old_one_letter_keys(tmp_path):
    from fleet.bus.messages import LciEvent

    ev = LciEvent(
        robot="A",
        tick=3,
        time=1.5,
        episode=1,
        mode="cba",
        kind="request",
        action="Left",
        pending=True,
        request_id=2,
        demonstrations=4,
        corrections=1,
    )
    rec = EventRecord.of(ev)
    assert rec.as_json() == {
        "tick": 3,
        "time": 1.5,
        "episode": 1,
        "robot": "A",
        "kind": "request",
        "action": "Left",
        "pending": True,
        "request_id": 2,
        "demonstrations": 4,
        "corrections": 1,
        "mode": "cba",
    }
    assert EventRecord.from_json(json.loads(json.dumps(rec.as_json()))) == rec
    # a line of an events.jsonl an older version wrote (an experiment's finished run, read for its report)
    old = {
        "t": 3,
        "time": 1.5,
        "e": 1,
        "r": "A",
        "k": "request",
        "a": "Left",
        "p": True,
        "q": 2,
        "d": 4,
        "c": 1,
        "m": "cba",
    }
    assert EventRecord.from_json(old) == rec
    assert EventRecord.from_json({k: v for k, v in old.items() if k != "m"}) == rec  # before modes: CBA
    p = tmp_path / "events.jsonl"
    p.write_text(json.dumps(old) + "\n" + json.dumps(rec.as_json()) + "\n")
    assert metrics.read_records(p) == [rec, rec]
