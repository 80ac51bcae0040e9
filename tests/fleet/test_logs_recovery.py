"""The truncation recovery both MCAP readers share (fleet/logs/recovery.py), on real files cut at every byte."""

from mcap.records import Footer, Header, Message

from fleet.bus.messages import StateSnapshot
from fleet.logs.reader import read_mcap
from fleet.logs.recovery import read_complete
from lci.log import DemoLog, LogRecord, read_log

TOPICS = {
    "demonstration": "flexmlfd/f/lci/r1/demonstration",
    "correction": "flexmlfd/f/lci/r1/correction",
    "undo": "flexmlfd/f/lci/r1/undo",
}


def write(path, n=6, close=True):
    """A demonstration log of ``n`` records, each closing its own chunk; its size after each record."""
    log = DemoLog(path, TOPICS, {"flexmlfd": {"robot": "r1"}})
    ends = []
    for i in range(1, n + 1):
        log.append(
            LogRecord(
                seq=i,
                kind="demonstration",
                robot="r1",
                policy="r1",
                tick=i,
                time=i * 0.25,
                episode=0,
                action="Left",
                state=StateSnapshot(vector=[float(i)]),
            ),
            i,
        )
        ends.append(path.stat().st_size)
    if close:
        log.close()
    return ends


def read(path):
    got = []
    return got, read_complete(path, got.append)


def test_a_whole_file_is_read_to_its_footer(tmp_path):
    p = tmp_path / "a.mcap"
    write(p)
    got, r = read(p)
    assert not r.truncated and r.error == "" and r.chunks == 6
    assert r.bytes_read == r.bytes_total == p.stat().st_size
    assert isinstance(got[0], Header) and isinstance(got[-1], Footer)
    assert [m.sequence for m in got if isinstance(m, Message)] == [1, 2, 3, 4, 5, 6]


def test_a_file_cut_anywhere_yields_the_records_of_every_complete_chunk_before_the_cut(tmp_path):
    p, q = tmp_path / "a.mcap", tmp_path / "cut.mcap"
    ends = write(p, close=False)  # the writer was killed: no footer
    data = p.read_bytes()
    last = 0
    for cut in range(len(data) + 1):
        q.write_bytes(data[:cut])
        got, r = read(q)
        assert r.truncated and r.error and r.bytes_total == cut and r.bytes_read <= cut, cut
        # one record to a chunk: the records taken are those of the complete chunks, in order
        assert [m.sequence for m in got if isinstance(m, Message)] == list(range(1, r.chunks + 1)), cut
        assert r.chunks >= last, cut
        last = r.chunks
        if cut in ends:  # cut right after a record (and its index): everything up to there
            assert r.chunks == ends.index(cut) + 1 and r.bytes_read == cut, cut
    assert last == 6
    assert read(q)[1].error == "EndOfFile"  # an exception without a message: its name alone


def test_a_record_the_reader_cannot_use_ends_the_reading_as_a_cut_does(tmp_path):
    p = tmp_path / "a.mcap"
    ends = write(p)
    seen = []

    def take(rec):
        if isinstance(rec, Message) and rec.sequence == 4:
            raise ValueError("does not validate")
        seen.append(rec)

    r = read_complete(p, take)
    assert r.truncated and r.error == "ValueError: does not validate"
    assert [m.sequence for m in seen if isinstance(m, Message)] == [1, 2, 3]  # taken before stay taken
    assert r.bytes_read == ends[2]  # the end of the last record used


def test_not_mcap_at_all_is_read_as_nothing(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"not an mcap file")
    got, r = read(p)
    assert got == [] and r.truncated and r.bytes_read == 0 and r.chunks == 0


def test_both_readers_say_what_the_shared_recovery_says(tmp_path):
    p, q = tmp_path / "a.mcap", tmp_path / "cut.mcap"
    write(p, close=False)
    data = p.read_bytes()
    for cut in range(8, len(data) + 1, 7):  # from the magic on: read_mcap refuses a file without it
        q.write_bytes(data[:cut])
        _, r = read(q)
        c, d = read_mcap(q), read_log(q)
        assert (c.truncated, c.error, c.bytes_read, c.bytes_total, c.chunks) == (
            r.truncated,
            r.error,
            r.bytes_read,
            r.bytes_total,
            r.chunks,
        )
        assert (d.truncated, d.bytes_read, d.bytes_total) == (r.truncated, r.bytes_read, r.bytes_total)
