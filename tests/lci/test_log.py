import os

from fleet.bus.messages import StateSnapshot
from lci.log import DemoLog, LogRecord, ModeRecord, effective, read_log, recovered_mode

TOPICS = {
    "demonstration": "flexmlfd/f/lci/r1/demonstration",
    "correction": "flexmlfd/f/lci/r1/correction",
    "undo": "flexmlfd/f/lci/r1/undo",
}


def rec(seq, kind="demonstration", action="Left", undoes=None):
    return LogRecord(
        seq=seq,
        kind=kind,
        robot="r1",
        policy="r1",
        tick=seq,
        time=seq * 0.25,
        episode=0,
        action=action if kind != "undo" else None,
        state=StateSnapshot(vector=[float(seq)], private={"x": float(seq)}) if kind != "undo" else None,
        undoes=undoes,
    )


def test_round_trip_with_metadata(tmp_path):
    p = tmp_path / "r1.mcap"
    log = DemoLog(p, TOPICS, {"flexmlfd": {"robot": "r1"}})
    for r in (rec(1), rec(2, "correction", "Stop"), rec(3, "undo", undoes=2)):
        log.append(r, int(r.time * 1e9))
    log.close()
    out = read_log(p)
    assert not out.truncated
    assert [r.seq for _, r, _ in out.records] == [1, 2, 3]
    assert out.records[1][0] == TOPICS["correction"]
    assert out.metadata["flexmlfd"]["robot"] == "r1"
    assert [r.seq for r in effective([r for _, r, _ in out.records])] == [1]


def test_every_appended_record_is_on_disk_before_close(tmp_path):
    p = tmp_path / "r1.mcap"
    log = DemoLog(p, TOPICS, {})
    for i in range(1, 6):
        log.append(rec(i), i)
    # the writer is still open (as when a process is killed): the file already holds all five
    out = read_log(p)
    assert [r.seq for _, r, _ in out.records] == [1, 2, 3, 4, 5]
    assert out.truncated


def test_truncated_log_is_recovered_and_reopened(tmp_path):
    p = tmp_path / "r1.mcap"
    log = DemoLog(p, TOPICS, {})
    for i in range(1, 4):
        log.append(rec(i), i)
    three = os.path.getsize(p)
    log.append(rec(4), 4)
    four = os.path.getsize(p)
    with open(p, "r+b") as f:
        f.truncate((three + four) // 2)  # the writer died in the middle of the fourth record
    out = read_log(p)
    assert out.truncated and [r.seq for _, r, _ in out.records] == [1, 2, 3]
    again = DemoLog(p, TOPICS, {})
    assert [r.seq for r in again.records] == [1, 2, 3] and again.next_seq == 4
    again.append(rec(4), 4)
    again.close()
    assert [r.seq for _, r, _ in read_log(p).records] == [1, 2, 3, 4]


MODE_TOPICS = {**TOPICS, "mode": "flexmlfd/f/lci/r1/mode"}


def mode(m, t=1.0):
    return ModeRecord(mode=m, robot="r1", tick=int(t), time=t, episode=0)


def test_a_mode_change_is_on_disk_at_once_and_a_reopened_log_keeps_it(tmp_path):
    p = tmp_path / "r1.mcap"
    log = DemoLog(p, MODE_TOPICS, {})
    log.append(rec(1), 1)
    log.append_mode(mode("autonomous", 3.0), 3)
    log.append(rec(2, "correction", "Stop"), 4)
    # still open, as when the LCI is killed: the mode change is already in the file
    out = read_log(p)
    assert [m.mode for _, m, _ in out.modes] == ["autonomous"] and out.modes[0][0] == MODE_TOPICS["mode"]
    assert [r.seq for _, r, _ in out.records] == [1, 2]  # the records are what they were
    again = DemoLog(p, MODE_TOPICS, {})  # the restarted LCI
    assert [m.mode for m in again.modes] == ["autonomous"] and [r.seq for r in again.records] == [1, 2]
    again.append_mode(mode("cba", 9.0), 9)
    again.close()
    assert [m.mode for _, m, _ in read_log(p).modes] == ["autonomous", "cba"]


def test_a_log_without_mode_changes_reads_as_before(tmp_path):
    p = tmp_path / "r1.mcap"
    log = DemoLog(p, TOPICS, {})  # the topics of a log written before mode changes were logged
    log.append(rec(1), 1)
    log.close()
    out = read_log(p)
    assert out.modes == [] and [r.seq for _, r, _ in out.records] == [1]
    assert [r.seq for r in DemoLog(p, MODE_TOPICS, {}).records] == [1]


def test_the_mode_a_restarted_lci_comes_back_in():
    # nothing logged: the config's mode; a staggered robot is off until it joins
    assert recovered_mode([], "cba", 0.0) == ("cba", None)
    assert recovered_mode([], "cba", 30.0) == ("off", "cba")
    # the last change logged
    assert recovered_mode([mode("autonomous", 5.0), mode("manual", 8.0)], "cba", 0.0) == ("manual", None)
    # a change after the staggered robot joined: no join to come (it would undo the change) ...
    assert recovered_mode([mode("autonomous", 40.0)], "cba", 30.0) == ("autonomous", None)
    # ... one before it joined: it still joins in the config's mode, as it would have without the restart
    assert recovered_mode([mode("manual", 10.0)], "cba", 30.0) == ("manual", "cba")
