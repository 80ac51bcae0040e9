"""The demonstration log of one robot, in MCAP (JSON messages with jsonschema schemas).

Every demonstration, correction and undo is one message, each closing its own chunk, flushed and
fsynced before the teacher is acknowledged. A message's log time is the wall clock when it was
recorded (ns since 1970, so viewers show the session's date); its publish time, like the record's
``time``, is the simulated time. Logs written before this kept simulated time in both; every reader
here uses the record's ``time`` and reads both. Metadata records (``log_metadata``): versions,
robot, policy, seed, the config's text and hash, the features. A log whose writer was killed still yields every complete
record; reopening such a log rewrites the recovered records into a fresh file (atomically) and goes on.

The LCI's mode is durable too: every mode change the LCI takes is a ``ModeRecord`` on its own channel
(the LCI's mode key, schema ``flexmlfd.ModeRecord``), fsynced before the teacher is acknowledged, so a
restarted LCI comes back in the mode it had (``recovered_mode``). ``ReadResult.records`` holds the
demonstration records only, as before; the mode changes are in ``ReadResult.modes``. A log written
before this has no mode channel: it reads as before, with no mode changes.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel, ConfigDict

from fleet import __version__
from fleet.bus.messages import StateSnapshot
from fleet.config import Config
from fleet.logs.recovery import read_complete


class LogRecord(BaseModel):
    model_config = ConfigDict(extra="forbid")

    seq: int
    kind: Literal["demonstration", "correction", "undo"]
    robot: str
    policy: str
    tick: int
    time: float
    episode: int
    action: str | None = None
    state: StateSnapshot | None = None
    undoes: int | None = None  # for an undo: the seq it removes
    teacher: str = "teacher"
    request_id: int | None = None

    @property
    def point_id(self) -> str:
        return f"{self.robot}:{self.seq}"


class ModeRecord(BaseModel):
    """A mode change the LCI took (the teacher's ``ModeChange``), as logged."""

    model_config = ConfigDict(extra="forbid")

    mode: str
    robot: str
    tick: int
    time: float
    episode: int
    teacher: str = "teacher"


MODE_SCHEMA = "flexmlfd.ModeRecord"


def recovered_mode(modes: list[ModeRecord], initial: str, start_s: float) -> tuple[str, str | None]:
    """The mode a (re)started LCI takes and the mode it switches to when its robot joins the fleet
    (``join_mode``, None: no join to come), from the log's mode changes.

    With no mode change logged: the config's initial mode, or "off" until a staggered robot
    (``start_s`` > 0) joins, then the initial mode. With one: the last one logged; a change logged at
    or after the robot's start time means it had joined, so no join is to come (it would undo the
    teacher's change)."""
    join = initial if start_s > 0 else None
    if not modes:
        return ("off" if join else initial), join
    last = modes[-1]
    if join is not None and last.time + 1e-9 >= start_s:
        join = None
    return last.mode, join


def effective(records: list[LogRecord]) -> list[LogRecord]:
    """Demonstrations and corrections that no undo removed, in order."""
    undone = {r.undoes for r in records if r.kind == "undo"}
    return [r for r in records if r.kind != "undo" and r.seq not in undone]


def counts(records: list[LogRecord]) -> dict[str, int]:
    """Records of each kind (demonstration, correction, undo) as the LCI counts them: undone ones too."""
    out = {"demonstration": 0, "correction": 0, "undo": 0}
    for r in records:
        out[r.kind] = out.get(r.kind, 0) + 1
    return out


def last_undoable(records: list[LogRecord]) -> LogRecord | None:
    rest = effective(records)
    return rest[-1] if rest else None


@dataclass
class ReadResult:
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    records: list[tuple[str, LogRecord, int]] = field(default_factory=list)  # (topic, record, log_time ns)
    modes: list[tuple[str, ModeRecord, int]] = field(default_factory=list)  # the mode changes, the same way
    truncated: bool = False
    bytes_read: int = 0
    bytes_total: int = 0
    error: str = ""


def read_log(path: str | Path) -> ReadResult:
    """Every complete record of a log, also of one whose writer died mid-file (``fleet.logs.recovery``:
    a record that does not validate ends the reading as a cut does)."""
    out = ReadResult()
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}  # id -> (topic, schema name)

    def take(rec) -> None:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec.name
        elif isinstance(rec, Channel):
            channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
        elif isinstance(rec, Message):
            topic, schema = channels.get(rec.channel_id, ("?", ""))
            if schema == MODE_SCHEMA:
                out.modes.append((topic, ModeRecord.model_validate_json(rec.data), rec.log_time))
            else:
                out.records.append((topic, LogRecord.model_validate_json(rec.data), rec.log_time))
        elif isinstance(rec, Metadata):
            out.metadata[rec.name] = dict(rec.metadata)

    got = read_complete(path, take)
    out.truncated, out.error, out.bytes_read, out.bytes_total = (
        got.truncated,
        got.error,
        got.bytes_read,
        got.bytes_total,
    )
    return out


def log_path(cfg: Config, out_dir: str | Path, rid: str) -> Path:
    d = Path(cfg.log.dir)
    if not d.is_absolute():
        d = Path(out_dir) / d
    return d / f"{rid}.mcap"


def log_metadata(cfg: Config, rid: str, pid: str) -> dict[str, dict[str, str]]:
    """The demonstration log's metadata records: who wrote it with what (versions), for which robot,
    policy, fleet, seed and config (its text and sha256), and the features in the policy's order."""
    import hashlib
    import platform
    from importlib import metadata as md

    text = cfg.model_dump_json()
    vers = {"flexmlfd": __version__, "python": platform.python_version()}
    for dist in ("eclipse-zenoh", "mcap", "pydantic", "scikit-learn", "numpy"):
        try:
            vers[dist] = md.version(dist)
        except md.PackageNotFoundError:
            vers[dist] = "?"
    return {
        "flexmlfd": {
            "version": __version__,
            "robot": rid,
            "policy": pid,
            "task": cfg.fleet.task,
            "fleet": cfg.fleet.name,
            "seed": str(cfg.fleet.seed),
            "log_time": "wall clock, ns since 1970",
            "publish_time": "simulated time, ns since the run's start",
        },
        "versions": vers,
        "config": {"json": text, "sha256": hashlib.sha256(text.encode()).hexdigest()},
        "features": {
            "order": json.dumps(cfg.feature_names),
            "kinds": json.dumps({f.name: f.kind for f in cfg.features}),
            "types": json.dumps({f.name: f.type for f in cfg.features}),
            "ranges": json.dumps({f.name: [f.min, f.max] for f in cfg.features}),
        },
    }


class DemoLog:
    """Append-only demonstration log. ``append`` and ``append_mode`` return once the record is on disk.

    ``topics``: kind (demonstration, correction, undo; and "mode" for the mode channel) -> topic."""

    def __init__(self, path: str | Path, topics: dict[str, str], metadata: dict[str, dict[str, str]]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.records: list[LogRecord] = []
        self.modes: list[ModeRecord] = []
        self.recovered = ReadResult()
        old: list[tuple[str, LogRecord, int]] = []
        old_modes: list[tuple[str, ModeRecord, int]] = []
        if self.path.exists() and self.path.stat().st_size > 0:
            self.recovered = read_log(self.path)
            old, old_modes = self.recovered.records, self.recovered.modes
        tmp = self.path.with_suffix(".mcap.tmp")
        self._f = open(tmp, "wb")
        self._w = Writer(self._f, chunk_size=1, compression=CompressionType.NONE)
        self._w.start(profile="", library="flexmlfd")
        schema = self._w.register_schema(
            "flexmlfd.LogRecord", "jsonschema", json.dumps(LogRecord.model_json_schema()).encode()
        )
        self._channels = {
            kind: self._w.register_channel(topic, "json", schema) for kind, topic in topics.items() if kind != "mode"
        }
        self._mode_channel: int | None = None
        self._mode_topic = topics.get("mode", "mode")
        for name, md in metadata.items():
            self._w.add_metadata(name, {k: str(v) for k, v in md.items()})
        for _topic, rec, log_time in old:
            self._write(rec, log_time)
        for _topic, mrec, log_time in old_modes:
            self._write_mode(mrec, log_time)
        self._sync()
        os.replace(tmp, self.path)  # atomic: the old file stays whole until the new one holds it all
        self._dir_sync()

    def _write(self, rec: LogRecord, log_time: int) -> None:
        self._w.add_message(
            self._channels[rec.kind],
            log_time=log_time,
            data=rec.model_dump_json().encode(),
            publish_time=int(rec.time * 1e9),
            sequence=rec.seq,
        )
        self.records.append(rec)

    def _write_mode(self, rec: ModeRecord, log_time: int) -> None:
        if self._mode_channel is None:
            sid = self._w.register_schema(
                MODE_SCHEMA, "jsonschema", json.dumps(ModeRecord.model_json_schema()).encode()
            )
            self._mode_channel = self._w.register_channel(self._mode_topic, "json", sid)
        self._w.add_message(
            self._mode_channel,
            log_time=log_time,
            data=rec.model_dump_json().encode(),
            publish_time=int(rec.time * 1e9),
            sequence=len(self.modes) + 1,
        )
        self.modes.append(rec)

    def _sync(self) -> None:
        self._f.flush()
        os.fsync(self._f.fileno())

    def _dir_sync(self) -> None:
        fd = os.open(self.path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    @property
    def next_seq(self) -> int:
        return (self.records[-1].seq + 1) if self.records else 1

    def append(self, rec: LogRecord, log_time_ns: int) -> None:
        self._write(rec, log_time_ns)
        self._sync()

    def append_mode(self, rec: ModeRecord, log_time_ns: int) -> None:
        self._write_mode(rec, log_time_ns)
        self._sync()

    def close(self) -> None:
        if self._f.closed:
            return
        self._w.finish()
        self._sync()
        self._f.close()
