"""The session recorder's MCAP file (``SessionWriter``, plain state, no Zenoh): channels, schemas,
sequences, chunking, the derived Foxglove scene, and the session's metadata. What goes in it and
why: the recorder, fleet/logs/recorder.py.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import time
from importlib import metadata as _md
from pathlib import Path

from mcap.writer import CompressionType, Writer

from fleet.bus.keys import Keys, fleet_of
from fleet.bus.messages import SCHEMAS, DemoRequest, MessageError, Pose, decode
from fleet.logs import foxglove
from fleet.logs.reader import SESSION_PROFILE, ZENOH_ENCODING

log = logging.getLogger("fleet.logs.recorder")  # the recorder's own lines, as before the split


def versions() -> dict[str, str]:
    from fleet import __version__

    out = {"flexmlfd": __version__, "python": platform.python_version()}
    for dist, name in (("eclipse-zenoh", "zenoh"), ("mcap", "mcap"), ("pydantic", "pydantic")):
        try:
            out[name] = _md.version(dist)
        except _md.PackageNotFoundError:
            out[name] = "?"
    return out


def publish_time_ns(msg, tick_s: float, log_time: int) -> int:
    """The source's simulated time: ``time`` if the message has one, else ``tick`` x tick_s."""
    t = getattr(msg, "time", None)
    if isinstance(t, (int, float)):
        return int(round(t * 1e9))
    tick = getattr(msg, "tick", None)
    if isinstance(tick, int):
        return int(round(tick * tick_s * 1e9))
    return log_time


class SessionWriter:
    """Plain state of the recorder (no Zenoh): channels, schemas, sequences, chunking."""

    def __init__(
        self,
        path: str | Path,
        metadata: dict[str, dict[str, str]],
        tick_s: float,
        chunk_bytes: int = 256 * 1024,
        flush_s: float = 0.5,
        compression: str = "zstd",
        arena: dict | None = None,
    ):
        """``arena``: the world's {"half_size", "marks"} (``sim.world``): with it, the Foxglove scene
        channel is written too."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tick_s = tick_s
        self.chunk_bytes, self.flush_s = chunk_bytes, flush_s
        self._f = open(self.path, "wb")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        # the writer never closes a chunk by itself (its threshold is far above ours): every chunk is
        # closed by ``flush`` and reaches the OS at once
        self._w = Writer(self._f, chunk_size=max(16 * chunk_bytes, 1 << 24), compression=comp)
        self._w.start(profile=SESSION_PROFILE, library="flexmlfd recorder")
        for name, md in metadata.items():
            self._w.add_metadata(name, {k: str(v) for k, v in md.items()})
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._seq: dict[int, int] = {}
        self.written = 0
        self.dropped = 0
        self.chunks = 0
        self._pending_bytes = 0
        self._pending = 0
        self._last_flush = time.monotonic()
        self.arena = arena
        self._poses: dict[str, dict] = {}  # robot -> its latest pose, for the scene
        self._states: dict[str, str] = {}  # robot -> executing | waiting (a request pending)
        self._scene: tuple[int, int, int] | None = None  # (tick, log_time, publish_time) not written yet
        self._scene_channel: int | None = None
        self.scenes = 0  # derived foxglove.SceneUpdate messages written (not counted in ``written``)
        self.flush()

    def _schema_id(self, name: str) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            model = SCHEMAS[name]
            sid = self._w.register_schema(name, "jsonschema", json.dumps(model.model_json_schema()).encode())
            self._schemas[name] = sid
        return sid

    def _channel_id(self, key: str, encoding: str, schema: str) -> int:
        cid = self._channels.get((key, encoding))
        if cid is None:
            cid = self._w.register_channel(key, "json", self._schema_id(schema), {ZENOH_ENCODING: encoding})
            self._channels[(key, encoding)] = cid
            self._seq[cid] = 0
        return cid

    def add(self, key: str, encoding: str, payload: bytes, log_time: int) -> bool:
        """Validate and write one received put; False (and counted) if it was malformed."""
        schema = encoding.split(";", 1)[1] if ";" in encoding else ""
        model = SCHEMAS.get(schema)
        try:
            if model is None:
                raise MessageError(f"{key}: encoding {encoding!r} names no flexmlfd message type")
            msg = decode(payload, encoding, model, key)
        except MessageError as exc:
            self.dropped += 1
            log.warning("recorder: dropped malformed message: %s", exc)
            return False
        cid = self._channel_id(key, encoding, schema)
        self._seq[cid] += 1
        self._w.add_message(
            cid,
            log_time=log_time,
            data=payload,
            publish_time=publish_time_ns(msg, self.tick_s, log_time),
            sequence=self._seq[cid],
        )
        self.written += 1
        self._pending += 1
        self._pending_bytes += len(payload)
        if self.arena is not None and isinstance(msg, (Pose, DemoRequest)):
            self._fold_scene(key, msg, log_time)
        if self._pending_bytes >= self.chunk_bytes:
            self.flush()
        return True

    def _fold_scene(self, key: str, msg, log_time: int) -> None:
        """A pose of a new tick closes the scene of the tick before (written once per tick)."""
        if isinstance(msg, DemoRequest):
            self._states[msg.robot] = "waiting" if msg.pending else "executing"
            return
        try:
            rid = Keys(fleet_of(key)).robot_of(key)
        except (ValueError, IndexError):
            return
        if self._scene is not None and msg.tick != self._scene[0]:
            self._write_scene()
        self._poses[rid] = {"x": msg.x, "y": msg.y, "yaw": msg.yaw, "r": msg.radius, "tick": msg.tick}
        self._scene = (msg.tick, log_time, int(round(msg.time * 1e9)))

    def _write_scene(self) -> None:
        if self._scene is None:
            return
        _tick, log_time, pub = self._scene
        self._scene = None
        if self._scene_channel is None:
            sid = self._w.register_schema(foxglove.SCENE_SCHEMA, "jsonschema", foxglove.scene_schema())
            self._scene_channel = self._w.register_channel(foxglove.SCENE_TOPIC, "json", sid)
            self._seq[self._scene_channel] = 0
        cid = self._scene_channel
        self._seq[cid] += 1
        data = foxglove.encode(foxglove.scene_update(self._poses, self.arena, log_time, self._states))
        self._w.add_message(cid, log_time=log_time, data=data, publish_time=pub, sequence=self._seq[cid])
        self.scenes += 1
        self._pending += 1
        self._pending_bytes += len(data)

    def maybe_flush(self) -> None:
        if self._pending and time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (survives a SIGKILL, not a power cut)."""
        if self._pending:
            self.chunks += 1
        self._w.flush()
        self._pending = self._pending_bytes = 0
        self._last_flush = time.monotonic()

    def close(self, stats: dict[str, str] | None = None) -> None:
        if self._f.closed:
            return
        self._write_scene()
        self.flush()
        if stats:
            stats = {**stats, "scenes": self.scenes}  # the last scene is written just above
            self._w.add_metadata("recorder", {k: str(v) for k, v in stats.items()})
        self._w.finish()
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()


def session_metadata(cfg, key_exprs: list[str]) -> dict[str, dict[str, str]]:
    return {
        "session": {
            "fleet": cfg.fleet.name,
            "task": cfg.fleet.task,
            "seed": str(cfg.fleet.seed),
            "robots": json.dumps(cfg.robot_ids),
            "policy": cfg.policy.mode,
            "tick_s": repr(cfg.clock.tick_s),
            "clock": cfg.clock.mode,
            "keys": json.dumps(key_exprs),
            "started_unix_ns": str(time.time_ns()),
        },
        "versions": versions(),
        "config": {"json": cfg.model_dump_json()},
        "features": {
            "order": json.dumps(cfg.feature_names),
            "kinds": json.dumps({f.name: f.kind for f in cfg.features}),
        },
    }
