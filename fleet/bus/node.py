"""The shell every process is built on: one Zenoh session, a liveliness token, and one inbox.

Zenoh callbacks only validate and enqueue; the process's own thread takes items from the inbox and
does the work, so no handler blocks a Zenoh thread and no state needs a lock. A malformed message is
logged with its key and reason and dropped; it never reaches the process's logic.

Callbacks run directly on Zenoh's network thread (``Callback(..., indirect=False)``), not on one extra
Python thread per subscription as zenoh-python does by default: they only validate and enqueue, so
they never hold that thread for long, and each message then costs one thread hand-off (network
thread -> the process's own thread) instead of two. The inbox is a ``queue.SimpleQueue`` (C, no
Condition), which is also safe to put into from a signal handler.

With a keyring in the environment (``fleet.bus.trust``: the launcher hands each child its own), every
put, query and reply carries this member's signed header and MACs as its attachment. Whatever arrives
without a valid MAC for this member, from a member that does not own the key, signed too long ago, or
not newer than the last message taken from that sender on that key (a replay) is dropped, the MAC and
the owner checked before it is even decoded; a reply counts only if it is bound to the nonce of the
query it answers. Every drop and every refusal goes through ``refuse``: logged with its reason,
rate-limited per key, and counted in the node's last log line.
"""

from __future__ import annotations

import faulthandler
import logging
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from fleet import trace
from fleet.bus.keys import Keys, Topic
from fleet.bus.messages import Ack, MessageError, Msg, decode, encode
from fleet.bus.trust import PUT, QUERY, Auth, Rejections, Signer, keyring_from_env
from fleet.bus.zconfig import ZenohSettings, build_config, open_session

log = logging.getLogger(__name__)
# a role still alive this long after SIGTERM logs every thread's stack (the launcher kills it at 10 s)
STOP_DUMP_S = 8.0


@dataclass
class Item:
    tag: str
    key: str
    msg: Any = None
    query: Any = None  # a zenoh.Query to reply to, for queryable items
    auth: Auth | None = None  # its checked signature header (who sent it; a query's nonce), when signed

    @property
    def sender(self) -> str | None:
        """The member ("role/id") that signed it, or None (nothing is signed in this session)."""
        return self.auth.sender if self.auth is not None else None


class Node:
    """One process's Zenoh presence. Use as a context manager; ``close`` undeclares everything."""

    def __init__(self, keys: Keys, role: str, ident: str, settings: ZenohSettings | None = None):
        self.keys = keys
        self.role = role
        self.ident = ident
        self.inbox: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self.dropped = 0  # messages dropped (malformed, foreign, implausible)
        self.signer = Signer(keyring_from_env(f"{role}/{ident}"))
        self._send_locks: dict[str, threading.Lock] = {}  # per key: numbered and sent in one order
        self.rejections = Rejections()
        self._decls: list[Any] = []
        self._stop = threading.Event()
        self.session = open_session(build_config(settings or ZenohSettings()))
        self._publishers: dict[str, Any] = {}
        self._token = self.session.liveliness().declare_token(keys.alive(role, ident))
        trace.start(role, ident)

    # ------------------------------------------------------------ lifecycle
    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.session is None:
            return
        for line in self.rejections.flush():
            log.warning("%s/%s: rejected %s", self.role, self.ident, line)
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        for p in self._publishers.values():
            try:
                p.undeclare()
            except Exception:
                pass
        try:
            self._token.undeclare()
        except Exception:
            pass
        self.session.close()
        self.session = None
        trace.flush()
        log.info("%s/%s: closed; %s", self.role, self.ident, self.rejections.summary())

    # ------------------------------------------------------------ what is not taken
    def refuse(self, key: str, reason: str, kind: str = "rejected") -> None:
        """A message dropped (``rejected``) or a command refused (``refused``): logged with its reason,
        the first few per key and then a count every 10 s, and counted for the last log line."""
        if kind == "rejected":
            self.dropped += 1
        for line in self.rejections.note(key, reason, kind):
            log.warning("%s/%s: %s", self.role, self.ident, line)

    def foreign(self, key: str, payload: bytes, attachment) -> str | None:
        """Why a put may not be taken (no or a wrong MAC, another role's key, a replay), or None (taken;
        without keys nothing is checked)."""
        if not self.signer.active:
            return None
        return self.signer.check(key, payload, attachment.to_bytes() if attachment is not None else None)

    def _send_lock(self, key: str) -> threading.Lock:
        lock = self._send_locks.get(key)
        if lock is None:
            lock = self._send_locks.setdefault(key, threading.Lock())
        return lock

    def stop_on_signals(self, dump_after_s: float = STOP_DUMP_S) -> threading.Event:
        """SIGTERM/SIGINT set the returned event (and wake the inbox) so the process can exit cleanly.
        A process still alive ``dump_after_s`` after the signal writes every thread's stack to its log
        (stderr), from faulthandler's own C thread: it needs no GIL, so it works even when a thread that
        holds it hangs; the supervisor's SIGKILL comes after that, with the log saying where it hung."""

        def handler(signum, _frame):
            log.info("%s/%s: signal %d, stopping", self.role, self.ident, signum)
            faulthandler.dump_traceback_later(dump_after_s, exit=False)
            self._stop.set()
            self.inbox.put(Item("stop", ""))

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)
        return self._stop

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # ------------------------------------------------------------ pub/sub
    def publish(self, key: Topic, msg: Msg) -> None:
        if getattr(key, "schema", None) is not None and not isinstance(msg, key.schema):
            raise TypeError(f"{key} carries {key.schema.__name__}, not {type(msg).__name__}")
        pub = self._publishers.get(key)
        if pub is None:
            # BLOCK, not Zenoh's default DROP: a put whose transmission queue stays full for 1 ms
            # (wait_before_drop) is dropped silently (benchmarks/zenoh_drops.py: 7,054 of 10,000 puts
            # of a burst to one slow subscriber), and every lockstep message is waited for by some
            # peer: a 100-robot run stalled for good at tick 1, its teacher never done with tick 0.
            # Blocked, the sender waits for the slow link instead.
            pub = self.session.declare_publisher(
                key, encoding=zenoh.Encoding(msg.encoding()), congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._publishers[key] = pub
        payload = encode(msg)
        if not self.signer.active:
            pub.put(payload)
            return
        with self._send_lock(key):  # two threads on one key: numbered in the order they go out
            pub.put(payload, attachment=self.signer.put(key, payload))

    def subscribe(
        self, key: Topic, tag: str, on_item: Callable[[Item], None] | None = None, remote_only: bool = False
    ) -> None:
        """Validate every sample on ``key`` against its schema; enqueue valid ones (or call ``on_item``).
        ``remote_only``: not this session's own puts (a robot subscribed to every robot's pose does not
        need its own back)."""
        sink = on_item or self.inbox.put
        expected = key.schema
        signer = self.signer

        def callback(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            if sample.kind != zenoh.SampleKind.PUT:
                return
            payload = sample.payload.to_bytes()
            auth = None
            if signer.active:
                att = sample.attachment
                why, auth = signer.verify(PUT, k, payload, att.to_bytes() if att is not None else None)
                if why:
                    self.refuse(k, why)
                    return
            try:
                msg = decode(payload, str(sample.encoding), expected, k)
            except MessageError as exc:
                self.refuse(k, f"dropped malformed message: {exc}")
                return
            if auth is not None:  # newer than the last taken from its sender on this key (after decoding:
                why = signer.fresh(k, auth)  # a malformed one takes nobody's place)
                if why:
                    self.refuse(k, why)
                    return
            sink(Item(tag, k, msg, auth=auth))

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._decls.append(self.session.declare_subscriber(key, direct(callback), allowed_origin=origin))

    def queryable(self, key: Topic, tag: str, plain: bool = False) -> None:
        """Enqueue valid queries (of the topic's schema; ``plain``: reads that carry nothing); a
        malformed query gets an error reply at once (and is logged)."""
        expected = None if plain else key.schema
        signer = self.signer

        def callback(query: zenoh.Query) -> None:
            k = str(query.key_expr)
            payload = query.payload.to_bytes() if query.payload is not None else b""
            why, auth, latest = None, None, None
            if signer.active:
                att = query.attachment
                why, auth = signer.verify(QUERY, k, payload, att.to_bytes() if att is not None else None)
            if expected is None:  # a plain read (e.g. a late joiner's get of passive-shared values)
                why = why or (signer.fresh(k, auth) if auth is not None else None)
                if why:  # not answered at all: a member's reads are signed
                    self.refuse(k, f"read {why}")
                    query.drop()
                    return
                self.inbox.put(Item(tag, k, None, query, auth))
                return
            try:
                if why:
                    raise MessageError(f"{k}: {why}")
                if query.payload is None:
                    raise MessageError(f"{k}: query has no payload")
                msg = decode(payload, str(query.encoding), expected, k)
                why = signer.fresh(k, auth) if auth is not None else None
                if why:
                    latest = signer.freshness.latest(auth.sender, k, auth.incarnation)
                    raise MessageError(f"{k}: {why}")
            except MessageError as exc:
                self.refuse(k, why or f"dropped malformed query: {exc}")
                body = encode(Ack(ok=False, error=str(exc), latest=latest))
                att = signer.reply(k, body, auth)  # bound to its nonce (if it was one of ours)
                query.reply(k, body, encoding=zenoh.Encoding(Ack.encoding()), attachment=att)
                query.drop()
                return
            trace.mark("in:" + tag, -1, k)  # on Zenoh's thread, as the query arrives (FLEXMLFD_TRACE only)
            self.inbox.put(Item(tag, k, msg, query, auth))

        self._decls.append(self.session.declare_queryable(key, direct(callback)))

    def reply(self, item: Item, msg: Msg, key: str | None = None, final: bool = True) -> None:
        k, body = key or item.key, encode(msg)
        att = self.signer.reply(k, body, item.auth)  # one MAC, for the querier, bound to its query's nonce
        item.query.reply(k, body, encoding=zenoh.Encoding(msg.encoding()), attachment=att)
        if final:
            item.query.drop()

    def get(self, key: Topic, msg: Msg | None, timeout: float = 5.0) -> list[tuple[str, Msg]]:
        """Query ``key``; return (key, message) of the valid replies, of the topic's reply schema
        (malformed ones are logged, dropped). A query refused as a replay of this member's own number
        (someone else holding its keys sent that number first) is sent again once, numbered past it."""
        out, latest = self._get(key, msg, timeout)
        if not out and latest is not None:
            self.signer.skip_past(latest)
            out, _ = self._get(key, msg, timeout)
        return out

    def _get(self, key: Topic, msg: Msg | None, timeout: float) -> tuple[list[tuple[str, Msg]], int | None]:
        expected = key.reply
        out: list[tuple[str, Msg]] = []
        latest = None  # a refusal as a replay: the latest number the answerer took from us on this key
        # every reply, not one per key: a foreign queryable answering on the same key must not be the
        # one Zenoh keeps (its reply is dropped below, the genuine one is still there)
        every = zenoh.ConsolidationMode.NONE
        body = b"" if msg is None else encode(msg)
        with self._send_lock(key):  # numbered in the order the queries go out
            att, nonce = self.signer.query(key, body)
            if msg is None:
                replies = self.session.get(key, timeout=timeout, consolidation=every, attachment=att)
            else:
                replies = self.session.get(
                    key,
                    payload=body,
                    encoding=zenoh.Encoding(msg.encoding()),
                    attachment=att,
                    timeout=timeout,
                    consolidation=every,
                )
        seen: set = set()
        for reply in replies:
            if reply.ok is None:
                why = reply.err.payload.to_string() if reply.err else "?"
                # a timeout only means some matching queryable did not answer in time; callers see
                # which replies they got and decide
                log.log(logging.DEBUG if why == "Timeout" else logging.WARNING, "%s: error reply: %s", key, why)
                continue
            sample = reply.ok
            k = str(sample.key_expr)
            body = sample.payload.to_bytes()
            if self.signer.active:  # a foreign queryable answering in the session's name, an old reply
                a = sample.attachment
                why = self.signer.check_reply(k, body, a.to_bytes() if a is not None else None, nonce, seen)
                if why:
                    self.refuse(k, f"reply {why}")
                    continue
            encoding = str(sample.encoding)
            try:
                out.append((k, decode(body, encoding, expected, k)))
            except MessageError as exc:
                refusal = self._refusal(body, encoding, expected, k)
                if refusal is None:
                    self.refuse(k, f"dropped malformed reply: {exc}")
                    continue
                self.refuse(k, f"the query was refused: {refusal.error}", "refused")
                if refusal.latest is not None and self.signer.active:
                    latest = max(latest or 0, refusal.latest)
        return out, latest

    @staticmethod
    def _refusal(body: bytes, encoding: str, expected, key: str) -> Ack | None:
        """A reply that is an answerer's refusal of the query (an ``Ack`` that is not ok), or None."""
        if Ack in (expected if isinstance(expected, tuple) else (expected,)) or encoding != Ack.encoding():
            return None
        try:
            ack = decode(body, encoding, Ack, key)
        except MessageError:
            return None
        return ack if not ack.ok else None

    # ------------------------------------------------------------ liveliness
    def watch_alive(self, role: str, tag: str = "alive") -> None:
        """Enqueue Item(tag, key, msg=True|False) for every token of ``role`` appearing or going."""

        def callback(sample: zenoh.Sample) -> None:
            self.inbox.put(Item(tag, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._decls.append(
            self.session.liveliness().declare_subscriber(self.keys.alive(role, "*"), direct(callback), history=True)
        )

    def alive_now(self, role: str, timeout: float = 1.0) -> set[str]:
        ids = set()
        for reply in self.session.liveliness().get(self.keys.alive(role, "*"), timeout=timeout):
            if reply.ok is not None:
                ids.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return ids

    def wait_alive(self, role: str, ids: set[str], timeout: float = 60.0) -> set[str]:
        """Block until every id in ``ids`` has a liveliness token (peers may start in any order)."""
        deadline = time.monotonic() + timeout
        seen: set[str] = set()
        while time.monotonic() < deadline and not self.stopping:
            seen = self.alive_now(role)
            if ids <= seen:
                return seen
            time.sleep(0.05)
        return seen


def direct(callback: Callable) -> zenoh.handlers.Callback:
    """``callback`` run on the Zenoh thread that received the data (see the module's docstring)."""
    return zenoh.handlers.Callback(callback, indirect=False)


def id_of(key: str) -> str:
    return key.rsplit("/", 1)[-1]
