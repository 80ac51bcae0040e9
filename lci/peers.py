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

    def on_teacher_done(self, tick: int, tid: str) -> None:
        if tid in self.teacher_done:  # (a person's page puts its claims there too: not waited for)
            self.teacher_done[tid] = max(self.teacher_done[tid], tick)
        if self.teacher_back:  # a restarted teacher listens now (it says done only once subscribed)
            self.teacher_back = False
            if self.core.pending is not None:
                self.publish_request(self.core.pending, pending=True)

    def teacher_alive(self, up: bool, tid: str) -> None:
        """A teacher's token went or came (a team: each teacher's own; a person's page while it is open)."""
        if not up:
            self.teachers_gone[tid] = time.monotonic()
            return
        if self.teachers_gone.pop(tid, None) is not None or tid not in self.teacher_done:
            # back, or a person's page opened: say the pending request again (a restarted simulated teacher
            # hears it once it says done: it has subscribed by then)
            self.teacher_back = self.teacher_back or tid in self.teacher_done
            if (not self.wait_teacher or tid not in self.teacher_done) and self.core.pending is not None:
                self.publish_request(self.core.pending, pending=True)

    def policy_alive(self, up: bool) -> None:
        if self.shared_copy is not None:  # a restarted service counts its versions again: the copy is not its
            self.shared_copy.reset()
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
        """Every simulated teacher is done with t-1 (or is not waited for: gone for peer_timeout_s, or t is
        the first tick back)."""
        return (
            not self.wait_teacher
            or not self.teachers_behind(t)
            or (self.first_tick is not None and t <= self.first_tick)
        )

    def teachers_behind(self, t: int) -> list[str]:
        """The simulated teachers tick ``t`` still waits for (not done with t-1, not given up on)."""
        now, limit = time.monotonic(), self.cfg.clock.peer_timeout_s
        return [
            tid
            for tid, done in self.teacher_done.items()
            if done < t - 1 and not (tid in self.teachers_gone and now - self.teachers_gone[tid] > limit)
        ]
