"""The shell every process is built on: one Zenoh session, a liveliness token, and one inbox.

Zenoh callbacks only validate and enqueue; the process's own thread takes items from the inbox and
does the work, so no handler blocks a Zenoh thread and no state needs a lock. A malformed message is
logged with its key and reason and dropped; it never reaches the process's logic.

Callbacks run directly on Zenoh's network thread (``Callback(..., indirect=False)``), not on one extra
Python thread per subscription as zenoh-python does by default: they only validate and enqueue, so
they never hold that thread for long, and each message then costs one thread hand-off (network
thread -> the process's own thread) instead of two. The inbox is a ``queue.SimpleQueue`` (C, no
Condition), which is also safe to put into from a signal handler.
"""
from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import zenoh

from .keys import Keys
from .messages import Ack, Msg, MessageError, decode, encode
from .zconfig import ZenohSettings, build_config, open_session

log = logging.getLogger(__name__)


@dataclass
class Item:
    tag: str
    key: str
    msg: Any = None
    query: Any = None  # a zenoh.Query to reply to, for queryable items


class Node:
    """One process's Zenoh presence. Use as a context manager; ``close`` undeclares everything."""

    def __init__(self, keys: Keys, role: str, ident: str, settings: ZenohSettings | None = None):
        self.keys = keys
        self.role = role
        self.ident = ident
        self.inbox: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self.dropped = 0  # malformed messages dropped
        self._decls: list[Any] = []
        self._stop = threading.Event()
        self.session = open_session(build_config(settings or ZenohSettings()))
        self._publishers: dict[str, Any] = {}
        self._token = self.session.liveliness().declare_token(keys.alive(role, ident))

    # ------------------------------------------------------------ lifecycle
    def __enter__(self) -> "Node":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.session is None:
            return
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

    def stop_on_signals(self) -> threading.Event:
        """SIGTERM/SIGINT set the returned event (and wake the inbox) so the process can exit cleanly."""
        def handler(signum, _frame):
            log.info("%s/%s: signal %d, stopping", self.role, self.ident, signum)
            self._stop.set()
            self.inbox.put(Item("stop", ""))
        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)
        return self._stop

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # ------------------------------------------------------------ pub/sub
    def publish(self, key: str, msg: Msg) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(key, encoding=zenoh.Encoding(msg.encoding()))
            self._publishers[key] = pub
        pub.put(encode(msg))

    def subscribe(self, key: str, expected, tag: str, on_item: Callable[[Item], None] | None = None,
                  remote_only: bool = False) -> None:
        """Validate every sample on ``key`` against ``expected``; enqueue valid ones (or call ``on_item``).
        ``remote_only``: not this session's own puts (a robot subscribed to every robot's pose does not
        need its own back)."""
        sink = on_item or self.inbox.put

        def callback(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            if sample.kind != zenoh.SampleKind.PUT:
                return
            try:
                msg = decode(sample.payload.to_bytes(), str(sample.encoding), expected, k)
            except MessageError as exc:
                self.dropped += 1
                log.warning("dropped malformed message: %s", exc)
                return
            sink(Item(tag, k, msg))

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._decls.append(self.session.declare_subscriber(key, direct(callback), allowed_origin=origin))

    def queryable(self, key: str, expected, tag: str) -> None:
        """Enqueue valid queries; a malformed query gets an error reply at once (and is logged)."""
        def callback(query: zenoh.Query) -> None:
            k = str(query.key_expr)
            if expected is None:  # a plain read (e.g. a late joiner's get of passive-shared values)
                self.inbox.put(Item(tag, k, None, query))
                return
            try:
                payload = query.payload
                if payload is None:
                    raise MessageError(f"{k}: query has no payload")
                msg = decode(payload.to_bytes(), str(query.encoding), expected, k)
            except MessageError as exc:
                self.dropped += 1
                log.warning("dropped malformed query: %s", exc)
                query.reply(k, encode(Ack(ok=False, error=str(exc))), encoding=zenoh.Encoding(Ack.encoding()))
                query.drop()
                return
            self.inbox.put(Item(tag, k, msg, query))

        self._decls.append(self.session.declare_queryable(key, direct(callback)))

    def reply(self, item: Item, msg: Msg, key: str | None = None, final: bool = True) -> None:
        item.query.reply(key or item.key, encode(msg), encoding=zenoh.Encoding(msg.encoding()))
        if final:
            item.query.drop()

    def get(self, key: str, msg: Msg | None, expected, timeout: float = 5.0) -> list[tuple[str, Msg]]:
        """Query ``key``; return (key, message) of the valid replies (malformed ones are logged, dropped)."""
        out: list[tuple[str, Msg]] = []
        if msg is None:
            replies = self.session.get(key, timeout=timeout)
        else:
            replies = self.session.get(key, payload=encode(msg), encoding=zenoh.Encoding(msg.encoding()),
                                       timeout=timeout)
        for reply in replies:
            if reply.ok is None:
                why = reply.err.payload.to_string() if reply.err else "?"
                # a timeout only means some matching queryable did not answer in time; callers see
                # which replies they got and decide
                log.log(logging.DEBUG if why == "Timeout" else logging.WARNING, "%s: error reply: %s", key, why)
                continue
            sample = reply.ok
            k = str(sample.key_expr)
            try:
                out.append((k, decode(sample.payload.to_bytes(), str(sample.encoding), expected, k)))
            except MessageError as exc:
                self.dropped += 1
                log.warning("dropped malformed reply: %s", exc)
        return out

    # ------------------------------------------------------------ liveliness
    def watch_alive(self, role: str, tag: str = "alive") -> None:
        """Enqueue Item(tag, key, msg=True|False) for every token of ``role`` appearing or going."""
        def callback(sample: zenoh.Sample) -> None:
            self.inbox.put(Item(tag, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._decls.append(self.session.liveliness().declare_subscriber(self.keys.alive(role, "*"),
                                                                         direct(callback), history=True))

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


def direct(callback: Callable) -> "zenoh.handlers.Callback":
    """``callback`` run on the Zenoh thread that received the data (see the module's docstring)."""
    return zenoh.handlers.Callback(callback, indirect=False)


def id_of(key: str) -> str:
    return key.rsplit("/", 1)[-1]
