"""The session recorder: ``flexmlfd record CONFIG --out FILE [--topics KE ...]``, and the extra process
``flexmlfd run --record FILE`` starts first and stops last.

It subscribes to everything under the fleet's prefix (or the key expressions given) and writes one
MCAP file: channel topic = Zenoh key (one channel per key and encoding; the encoding is kept in the
channel's metadata), one jsonschema schema per message type (the pydantic model's JSON schema),
log_time = receipt (wall clock, ns), publish_time = the message's simulated time (its ``time``, else
``tick`` x tick_s, else the receipt time), sequence = per-channel count from 1. Metadata: the whole
config, versions (flexmlfd, zenoh, python, mcap, pydantic), seed, key expressions.

One channel is derived, not received: ``/foxglove/arena`` (``fleet.logs.foxglove.SCENE_TOPIC``), a
``foxglove.SceneUpdate`` with Foxglove's published JSON schema, the whole arena (walls, marks, every
robot's latest pose, red while its request is pending) once per tick of the robots' poses, so the
recording shows the arena in Foxglove's 3D panel. It has no ``zenoh.encoding``: replay leaves it out.

Every put is recorded; queries and their replies are not (a subscriber cannot see them, and a
queryable on ``**`` would change who answers a get). What a demonstration query carries is on the
bus anyway: the LCI's ``lci/<rid>/event`` of kind demonstration / correction / undo, put once the
record is durable, holds the action, the state and the cumulative counts. Every message is validated
like everywhere else: a malformed one is counted, logged and not written.

Chunks close every ``flush_s`` seconds or ``chunk_bytes`` of payload, whichever comes first, and each
closed chunk is flushed to the OS at once, so a SIGKILLed recorder loses at most the last chunk.
SIGTERM / SIGINT undeclare the subscriptions, write what is queued and close the file (summary,
indexes, footer), then close the Zenoh session; a Zenoh undeclare or close that does not return within
``TEARDOWN_S`` is left behind (the file is closed first, and the process exits without it).
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time

from fleet.bus.keys import Keys
from fleet.bus.messages import MessageError, decode
from fleet.logs.writer import SessionWriter, session_metadata

log = logging.getLogger(__name__)


def arena_of(cfg) -> dict | None:
    """The world's walls and marks for the Foxglove scene; None (no scene channel) if it has none."""
    try:
        from fleet.domains import arena_of

        return arena_of(cfg)
    except Exception as exc:  # a recording without a map is still a recording
        log.warning("recorder: no arena for the Foxglove scene (%s)", exc)
        return None


def check_key_exprs(key_exprs: list[str]) -> list[str]:
    import zenoh

    from fleet.bus.zconfig import zenoh_reason

    for ke in key_exprs:
        try:
            zenoh.KeyExpr(ke)
        except Exception as exc:
            raise ValueError(f"--topics {ke!r} is not a Zenoh key expression: {zenoh_reason(exc)}") from None
    return key_exprs


def _is_stop(clock_key, encoding: str, body: bytes) -> bool:
    """Whether a clock message is the stop tick (decoded, as every subscriber reads it)."""
    try:
        return decode(body, encoding, clock_key.schema, clock_key).stop
    except MessageError:
        return False


TEARDOWN_S = 5.0  # how long the recorder waits for a Zenoh undeclare or close before it goes on without it
DRAIN_S = 15.0  # how long it writes its backlog at the stop (the launcher's grace for it is 30 s)
STOP_DUMP_S = 27.0  # still alive this long after SIGTERM: every thread's stack to the log (a kill comes at 30 s)


def bounded(what: str, fn, timeout: float) -> bool:
    """Run ``fn`` on a daemon thread; whether it returned (or raised) within ``timeout`` seconds.

    Zenoh's undeclare and close wait for callbacks and tasks the recorder does not control (zenoh 1.8+
    blocks an undeclare until every running callback has returned); one that hangs must neither keep the
    recording open nor the process alive past the launcher's grace period (issue 16: a restarted
    recorder did not stop within 30 s of SIGTERM and its MCAP file was cut)."""
    done = threading.Event()

    def go() -> None:
        try:
            fn()
        except Exception as exc:  # already gone with the session, ...
            log.debug("recorder: %s: %s", what, exc)
        finally:
            done.set()

    threading.Thread(target=go, name=what, daemon=True).start()
    if done.wait(timeout):
        return True
    log.warning("recorder: %s did not return within %.0f s; going on without it", what, timeout)
    return False


def stop_recording(
    writer: SessionWriter,
    inbox: queue.SimpleQueue,
    received: int,
    undeclare,
    close,
    ident: str = "session",
    timeout: float = TEARDOWN_S,
    drain_s: float = DRAIN_S,
) -> bool:
    """The recorder's stop, in an order that keeps the file whole whatever Zenoh does: undeclare the
    subscriptions (bounded), write what arrived before they went, close the MCAP file (summary, indexes,
    footer, fsync), then close the Zenoh session (bounded). The backlog is written for at most
    ``drain_s`` (the launcher waits 30 s, then kills); what is left is counted in the file's metadata
    (``not_written_at_stop``), so the file is closed whole in time. Whether Zenoh's teardown was clean: if not,
    the process exits without waiting for it (``main``); the file is closed either way."""
    log.info("recorder %s: stopping; %d messages queued", ident, inbox.qsize())
    clean = bounded("undeclaring the subscriptions", undeclare, timeout)
    deadline = time.monotonic() + drain_s
    left = 0
    while True:  # what arrived before the subscriptions went (a recorder far behind: what fits in drain_s)
        try:
            item = inbox.get_nowait()
        except queue.Empty:
            break
        received += 1
        if time.monotonic() < deadline:
            writer.add(*item)
        else:
            left += 1
    if left:
        log.warning(
            "recorder %s: %d messages queued at the stop not written (more than %.0f s of backlog)",
            ident,
            left,
            drain_s,
        )
    writer.close(
        {
            "received": received,
            "written": writer.written,
            "dropped_malformed": writer.dropped,
            "not_written_at_stop": left,
            "chunks": writer.chunks,
            "stopped_unix_ns": time.time_ns(),
        }
    )
    log.info(
        "recorder %s: %d messages written, %d malformed dropped, %d chunks",
        ident,
        writer.written,
        writer.dropped,
        writer.chunks,
    )
    return bounded("closing the Zenoh session", close, timeout) and clean


def record(writer: SessionWriter, inbox: queue.SimpleQueue, stop: threading.Event, stop_key: str | None) -> int:
    """Write what the subscriptions queue until ``stop`` is set or, with ``stop_key`` (the clock's key),
    the clock's stop tick has been written; returns how many messages were taken."""
    received = 0
    while not stop.is_set():
        try:
            item = inbox.get(timeout=0.1)
        except queue.Empty:
            writer.maybe_flush()
            continue
        received += 1
        ok = writer.add(*item)
        writer.maybe_flush()
        if stop_key is not None and ok and item[0] == stop_key and _is_stop(stop_key, item[1], item[2]):
            break
    return received


def main(
    cfg,
    settings,
    out: str,
    key_exprs: list[str] | None = None,
    ident: str = "session",
    until_stop: bool = False,
    flush_s: float = 0.5,
) -> int:
    """The process shell: Zenoh callbacks only enqueue (key, encoding, bytes, receipt time), on Zenoh's
    own thread (``direct``, as every node's subscriptions: no extra Python thread per subscription)."""
    import zenoh

    from fleet.bus.node import Node, direct

    keys = Keys(cfg.fleet.name)
    kes = check_key_exprs(list(key_exprs or [keys.all()]))
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    writer = SessionWriter(out, session_metadata(cfg, kes), cfg.clock.tick_s, flush_s=flush_s, arena=arena_of(cfg))
    received = 0
    # a SIGTERM while the session opens (a restarted recorder the launcher stops at once) stops it as
    # one later does, with its file closed
    early = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: early.set())
    node = Node(keys, "recorder", ident, settings)
    subs: list = []
    try:
        stop = node.stop_on_signals(dump_after_s=STOP_DUMP_S)
        if early.is_set():
            stop.set()

        def callback(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                k, body = str(sample.key_expr), sample.payload.to_bytes()
                why = node.foreign(k, body, sample.attachment)  # not this session's: not in its log
                if why:
                    node.refuse(k, why)
                    return
                inbox.put((k, str(sample.encoding), body, time.time_ns()))

        subs = [node.session.declare_subscriber(ke, direct(callback)) for ke in kes]
        log.info("recorder %s: recording %s to %s", ident, kes, out)
        received = record(writer, inbox, stop, keys.clock() if until_stop else None)
    finally:

        def undeclare() -> None:
            for s in subs:
                try:
                    s.undeclare()
                except Exception:
                    pass

        # the file is closed either way; a Zenoh thread that hangs does not keep the process alive, as
        # the process leaves without the interpreter's finalization (fleet.cli.common.bounded_exit)
        stop_recording(writer, inbox, received, undeclare, node.close, ident)
    return 0
