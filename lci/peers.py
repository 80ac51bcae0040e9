"""The LCI's two peers that come and go: the simulated teacher and the policy service.

Their liveliness tokens tell the LCI when one went or came back: a restarted teacher is told the
pending request again, a restarted policy service is sent every point again. In lockstep a tick waits
for them (``teacher_ok``, ``policy_ok``), up to ``clock.peer_timeout_s`` after one went.

``Peers`` is that part of the LCI process (a base of ``lci.node.Lci``): it uses the LCI's core, config
and publishing methods.
"""

from __future__ import annotations

import logging
import time

from .log import effective

log = logging.getLogger("lci.node")  # the LCI's own lines, as before the split


class Peers:
    """The teacher's and the policy service's comings and goings, and what a tick waits for of them."""

    def policy_restarted(self) -> None:
        """The policy service came back with nothing: send it every point this robot's policy holds
        (the log's effective records; point ids make a resend harmless). Sent with the next tick, or
        now if the service already listens."""
        self.untrained = effective(self.core.records)
        self.unremoved = []
        log.info("lci %s: policy service back; resending %d points", self.rid, len(self.untrained))

    def on_teacher_done(self, tick: int) -> None:
        self.teacher_done = max(self.teacher_done, tick)
        if self.teacher_back:  # a restarted teacher listens now (it says done only once subscribed)
            self.teacher_back = False
            if self.core.pending is not None:
                self.publish_request(self.core.pending, pending=True)

    def teacher_alive(self, up: bool) -> None:
        if not up:
            self.gone_since["teacher"] = time.monotonic()
        if up and self.teacher_gone:
            self.teacher_back = True
            if not self.wait_teacher and self.core.pending is not None:  # no "done" to wait for
                self.publish_request(self.core.pending, pending=True)
        self.teacher_gone = not up

    def policy_alive(self, up: bool) -> None:
        if not up:
            self.policy_gone = True
            self.gone_since["policy"] = time.monotonic()
        elif self.policy_gone:
            self.policy_gone = False
            self.policy_restarted()

    def policy_ok(self) -> bool:
        """Lockstep: a tick waits while the policy service is gone (restarting), up to peer_timeout_s: it
        would only answer every state with a request. The wall clock waits for nobody."""
        return not (self.policy_gone and self.cfg.clock.mode == "lockstep" and not self.given_up("policy"))

    def given_up(self, role: str) -> bool:
        return time.monotonic() - self.gone_since[role] > self.cfg.clock.peer_timeout_s

    def teacher_ok(self, t: int) -> bool:
        """The simulated teacher is done with t-1 (or is not waited for: gone, or t is the first tick back)."""
        return (
            not self.wait_teacher
            or (self.teacher_gone and self.given_up("teacher"))
            or self.teacher_done >= t - 1
            or (self.first_tick is not None and t <= self.first_tick)
        )
