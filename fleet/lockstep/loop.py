"""The one tick-loop shell of every role: wait, taking inbox items, until something is ready.

A role is plain state (what it has heard, by tick) with ``take(item)``, ``ready()`` and ``missing()``;
this shell is the only place that reads the Zenoh inbox in a loop, says again what a peer that
(re)joined may have missed (``idle`` every ``idle_s``), and logs what a stalled tick still waits for
(every ``warn_s``). It knows no role and no task.
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable

log = logging.getLogger(__name__)


class Waiter:
    """Wait until ``ready()``; each inbox item goes to ``take(item)`` (True: stop waiting now).

    Stops waiting, without being ready, at ``deadline`` (monotonic s), when ``abort()`` says so, when
    ``stop`` (a threading.Event) is set, or after ``give_up_s`` (then ``run`` returns False and logs it).
    """

    def __init__(
        self,
        node,
        take: Callable[[object], bool | None],
        ready: Callable[[], bool],
        missing: Callable[[], list[str]] | None = None,
        what: str = "",
        warn_s: float | None = None,
        deadline: float | None = None,
        poll_s: float = 0.5,
        idle: Callable[[], None] | None = None,
        idle_s: float = 1.0,
        abort: Callable[[], bool] | None = None,
        stop=None,
        give_up_s: float | None = None,
    ):
        self.node, self.take, self.ready, self.missing = node, take, ready, missing
        self.what, self.warn_s, self.deadline, self.poll_s = what, warn_s, deadline, poll_s
        self.idle, self.idle_s, self.abort, self.stop, self.give_up_s = idle, idle_s, abort, stop, give_up_s

    def run(self) -> bool:
        """True once ready; False if it stopped waiting for any other reason."""
        now = time.monotonic()
        idle_at = now + self.idle_s
        warn_at = now + self.warn_s if self.warn_s is not None else None
        give_up_at = now + self.give_up_s if self.give_up_s is not None else None
        while True:
            if self.ready():
                return True
            now = time.monotonic()
            if self.stop is not None and self.stop.is_set():
                return False
            if self.deadline is not None and now >= self.deadline:
                return False
            if give_up_at is not None and now >= give_up_at:
                log.warning("%s: gave up waiting after %.0f s", self.what, self.give_up_s)
                return False
            if self.idle is not None and now > idle_at:
                self.idle()
                idle_at = now + self.idle_s
            if self.abort is not None and self.abort():
                return False
            if warn_at is not None and now > warn_at:
                late = self.missing() if self.missing else ["?"]
                if late:  # a role that waits all along (the teacher) says so only when something is late
                    log.warning("%s still waiting for %s", self.what, ", ".join(late))
                warn_at = now + self.warn_s
            limit = [self.poll_s] + [t - now for t in (self.deadline, give_up_at) if t is not None]
            try:
                item = self.node.inbox.get(timeout=max(0.0, min(limit)))
            except queue.Empty:
                continue
            if self.take(item):
                return False
