"""The launcher's supervision rules as plain logic: the restart budget, the log tail, what --resume keeps."""
from fleet.launcher import SESSION_FILES, keep_earlier
from fleet.supervision import RestartBudget, tail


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
