import os

from fleet.bus.messages import StateSnapshot
from lci.log import DemoLog, LogRecord, effective, read_log

TOPICS = {"demonstration": "flexmlfd/f/lci/r1/demonstration", "correction": "flexmlfd/f/lci/r1/correction",
          "undo": "flexmlfd/f/lci/r1/undo"}


def rec(seq, kind="demonstration", action="Left", undoes=None):
    return LogRecord(seq=seq, kind=kind, robot="r1", policy="r1", tick=seq, time=seq * 0.25, episode=0,
                     action=action if kind != "undo" else None,
                     state=StateSnapshot(vector=[float(seq)], private={"x": float(seq)}) if kind != "undo" else None,
                     undoes=undoes)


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
