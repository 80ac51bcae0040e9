"""Reading MCAP logs (session logs of the recorder and the LCIs' demonstration logs), as pure functions.

``read_mcap`` yields every message of every complete chunk, also of a file whose writer was killed
(then ``truncated`` is set and says how much was recovered). ``info`` (fleet/logs/info.py) is the
rosbag-style summary of ``flexmlfd log info``; ``select`` filters by topic (glob or Zenoh key expression)
and time for ``log cat`` and ``log replay``; ``session_summary`` recomputes a run's summary.json from a
session log alone.
"""

from __future__ import annotations

import fnmatch
import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema

from fleet.bus.keys import Keys
from fleet.logs.recovery import read_complete

MAGIC = b"\x89MCAP0\r\n"
ZENOH_ENCODING = "zenoh.encoding"  # channel metadata: the Zenoh encoding the message arrived with
SESSION_PROFILE = "flexmlfd.session"


class LogError(ValueError):
    """A log file or a selection that cannot be used; the message names the file or the value."""


@dataclass
class LogMessage:
    topic: str
    schema: str  # schema name, e.g. flexmlfd.LciEvent
    encoding: str  # the Zenoh encoding to republish with
    log_time: int  # ns
    publish_time: int  # ns
    sequence: int
    data: bytes


@dataclass
class McapContents:
    path: str
    profile: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[LogMessage] = field(default_factory=list)
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    chunks: int = 0  # complete chunks read
    truncated: bool = False
    error: str = ""
    bytes_read: int = 0  # up to the end of the last complete record
    bytes_total: int = 0

    @property
    def kind(self) -> str:
        """session | demonstrations (an LCI's log) | mcap (something else)."""
        if self.profile == SESSION_PROFILE or "session" in self.metadata:
            return "session"
        if any(s.name == "flexmlfd.LogRecord" for s in self.schemas.values()) or "robot" in self.metadata.get(
            "flexmlfd", {}
        ):
            return "demonstrations"
        return "mcap"


def _check_magic(p: Path) -> None:
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if p.is_dir():
        raise LogError(f"{p}: is a directory, not an MCAP file")
    with open(p, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise LogError(f"{p}: not an MCAP file (it starts with {head!r}; an MCAP file starts with {MAGIC!r})")


def read_mcap(path: str | Path) -> McapContents:
    """Every message of every complete record; a file cut short (writer killed) is read up to its last
    complete chunk and marked truncated (``fleet.logs.recovery``)."""
    p = Path(path)
    _check_magic(p)
    out = McapContents(str(p))
    got = read_complete(p, lambda r: _take(out, r))
    out.chunks, out.truncated, out.error = got.chunks, got.truncated, got.error
    out.bytes_read, out.bytes_total = got.bytes_read, got.bytes_total
    return out


def _take(out: McapContents, r) -> None:
    from mcap.records import Header

    if isinstance(r, Header):
        out.profile = r.profile
    elif isinstance(r, Schema):
        out.schemas[r.id] = r
    elif isinstance(r, Channel):
        out.channels[r.id] = r
    elif isinstance(r, Metadata):
        out.metadata[r.name] = dict(r.metadata)
    elif isinstance(r, Message):
        ch = out.channels.get(r.channel_id)
        if ch is None:  # a message before its channel: not a file this project writes
            raise McapError(f"message on unknown channel {r.channel_id}")
        sc = out.schemas.get(ch.schema_id)
        name = sc.name if sc else ""
        enc = ch.metadata.get(ZENOH_ENCODING) or (f"application/json;{name}" if name else "application/json")
        out.messages.append(LogMessage(ch.topic, name, enc, r.log_time, r.publish_time, r.sequence, r.data))


# ------------------------------------------------------------------ selection
def topic_matcher(patterns: list[str] | None, topics: list[str], source: str):
    """A predicate on topics for ``--topics``: each pattern is a glob (fnmatch) or a Zenoh key
    expression. A pattern that matches no topic of the log is an error that names it."""
    if not patterns:
        return lambda t: True
    import zenoh

    tests = []
    for pat in patterns:
        ke = None
        try:
            ke = zenoh.KeyExpr(pat)
        except Exception:  # not a key expression: a glob only
            ke = None

        def test(t, pat=pat, ke=ke):
            if fnmatch.fnmatchcase(t, pat):
                return True
            if ke is not None:
                try:
                    return ke.includes(zenoh.KeyExpr(t))
                except Exception:
                    return False
            return False

        if not any(test(t) for t in topics):
            shown = ", ".join(sorted(topics)[:8]) + (", ..." if len(topics) > 8 else "")
            raise LogError(f"--topics {pat!r}: matches no channel of {source} (channels: {shown or 'none'})")
        tests.append(test)
    return lambda t: any(x(t) for x in tests)


def select(
    contents: McapContents,
    topics: list[str] | None = None,
    start: float | None = None,
    end: float | None = None,
    clock: str = "log",
) -> list[LogMessage]:
    """Messages in file order whose topic matches and whose time, in seconds from the first message
    (log time, or publish time = simulated time with ``clock="publish"``), is in [start, end]."""
    clock = {"wall": "log", "sim": "publish"}.get(clock, clock)  # replay's names for the same two clocks
    if clock not in ("log", "publish"):
        raise LogError(f"--clock {clock!r}: choose log (wall) or publish (sim)")
    msgs = contents.messages
    match = topic_matcher(topics, sorted({m.topic for m in msgs}), contents.path)
    if not msgs:
        return []
    attr = "log_time" if clock == "log" else "publish_time"
    t0 = min(getattr(m, attr) for m in msgs)
    lo = None if start is None else t0 + int(start * 1e9)
    hi = None if end is None else t0 + int(end * 1e9)
    if start is not None and end is not None and end < start:
        raise LogError(f"--end {end} is before --start {start}")
    return [
        m
        for m in msgs
        if match(m.topic) and (lo is None or getattr(m, attr) >= lo) and (hi is None or getattr(m, attr) <= hi)
    ]


def as_json(m: LogMessage) -> dict:
    try:
        body = json.loads(m.data)
    except ValueError:
        body = {"_raw": m.data.decode("utf-8", "replace")}
    return {
        "topic": m.topic,
        "schema": m.schema,
        "log_time": m.log_time,
        "publish_time": m.publish_time,
        "sequence": m.sequence,
        "message": body,
    }


# ------------------------------------------------------------------ a run's summary from its session log
def session_config(c: McapContents):
    from fleet.config import parse_config

    raw = c.metadata.get("config", {}).get("json")
    if not raw:
        raise LogError(f"{c.path}: has no config metadata (not a session log of `flexmlfd record`?)")
    return parse_config(json.loads(raw), f"{c.path} (config metadata)")


def _judge_ticks(judge, ids: list[str], tick_s: float, ticks: int, events: dict, facts: dict) -> tuple[list, bool]:
    """The recorded ticks through the clock's episode bookkeeping, in order: the event records (by
    tick, in the fleet's robot order) and whether the run learned."""
    from fleet.metrics import EventRecord

    eps = judge.episodes
    records = []
    learned = False
    for t in range(ticks):
        got = events.get(t, {})
        for r in ids:
            if r in got:
                records.append(EventRecord.of(got[r]))
        judge.tick(t, t * tick_s, got, facts.pop(t, {}))
        learned = learned or eps.learned
    return records, learned


def session_summary(c: McapContents, cfg=None) -> dict:
    """summary.json of the recorded run, from the session log alone: the LCIs' per-tick events and the
    clock's ticks go through the same episode bookkeeping and metrics as in the clock and launcher
    (wall-clock figures aside)."""
    from fleet import metrics
    from fleet.bus.messages import PER_TICK, ClockTick, LciEvent, RobotStatus, TeacherTick
    from fleet.lockstep.episodes import Judge

    cfg = cfg or session_config(c)
    judge = Judge(cfg)
    ids = cfg.robot_ids
    keys = Keys(cfg.fleet.name)
    events: dict[int, dict[str, LciEvent]] = defaultdict(dict)
    ticks = 0
    last_tick = -1
    busy: dict[str, float] = {}  # teacher -> its time spent, as of its last tick
    facts: dict[int, dict[str, dict]] = defaultdict(dict)  # what the worlds said, by tick and robot
    for m in c.messages:
        if m.topic == keys.clock() and m.schema == "flexmlfd.ClockTick":
            ck = ClockTick.model_validate_json(m.data)
            last_tick = max(last_tick, ck.tick)
            if ck.stop:
                ticks = ck.tick
        elif m.schema == "flexmlfd.TeacherTick":
            tt = TeacherTick.model_validate_json(m.data)
            busy[tt.teacher] = max(busy.get(tt.teacher, 0.0), tt.busy_s)
        elif m.schema == "flexmlfd.RobotStatus":
            st = RobotStatus.model_validate_json(m.data)
            facts[st.tick][keys.robot_of(m.topic)] = st.world
        elif m.schema == "flexmlfd.LciEvent":
            ev = LciEvent.model_validate_json(m.data)
            if ev.kind in PER_TICK:
                events[ev.tick][ev.robot] = ev  # the last one of a tick wins, as in the clock
    if last_tick < 0 or not events:
        raise LogError(
            f"{c.path}: holds no clock ticks or no LCI events (recorded with --topics that leave "
            f"them out?); a run's summary needs {keys.clock()} and {keys.event('*')}"
        )
    if not ticks:
        ticks = last_tick + 1  # no stop tick (a truncated log): what was recorded
    eps = judge.episodes
    records, learned = _judge_ticks(judge, ids, cfg.clock.tick_s, ticks, events, facts)
    s = metrics.summary(
        records,
        eps.list,
        learned,
        ticks,
        cfg.clock.tick_s,
        robots=ids,
        policy=cfg.policy_kind,
        seed=cfg.fleet.seed,
        window_s=cfg.clock.autonomy_window_s,
        teacher_busy_s=sum(busy.values()) if busy else None,
    )
    s["policy_of"] = {r: cfg.policy_id(r) for r in ids}
    # the team's figures the recording holds (not metrics.FROM_TEACHER_LOGS)
    s.update(metrics.team_keys(cfg.teacher_ids, cfg.teacher.allocation if cfg.team else None))
    s.update(metrics.waits_and_resets(records, eps.list, cfg.clock.tick_s, cfg.clock.max_episode_s))
    return s
