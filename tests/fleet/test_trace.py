"""fleet.trace: opt-in timing marks (off without FLEXMLFD_TRACE; a file per process when on)."""

from fleet import trace


def test_off_marks_nothing(monkeypatch, tmp_path):
    monkeypatch.setattr(trace, "ON", False)
    monkeypatch.setattr(trace, "_rows", [])
    monkeypatch.setattr(trace, "_name", [])
    trace.start("lci", "robot1")
    trace.mark("tick", 3)
    trace.flush()
    assert trace._rows == [] and list(tmp_path.iterdir()) == []


def test_on_writes_one_file_per_process_and_reads_back(monkeypatch, tmp_path):
    monkeypatch.setattr(trace, "ON", True)
    monkeypatch.setattr(trace, "DIR", str(tmp_path / "t"))
    monkeypatch.setattr(trace, "_rows", [])
    monkeypatch.setattr(trace, "_name", [])
    trace.start("lci", "robot1")
    trace.start("lci", "other")  # the first name stays (one process, one node that counts)
    trace.mark("tick", 3)
    trace.mark("q_start", 3, "x y")
    trace.flush()
    rows = trace.read(tmp_path / "t" / "lci-robot1.tsv")
    assert [(w, k, d) for _, w, k, d in rows] == [("tick", 3, ""), ("q_start", 3, "x y")]
    assert rows[0][0] <= rows[1][0]
    trace.mark("tick", 4)
    trace.flush()  # appends
    assert len(trace.read(tmp_path / "t" / "lci-robot1.tsv")) == 3
