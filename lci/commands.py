"""The teacher's commands to an LCI: a demonstration, a correction, an undo or a mode change, each a
query on the LCI's own keys. Planned by the core (``lci.cba.LciCore``), written to the demonstration
log and fsynced, sent to the policy service, and only then acknowledged (``Ack``); a refused command
(``Refused``) or one whose record cannot be written is answered ``ok=False``.

``TeacherCommands`` is the part of the LCI process (``lci.node.Lci``) that does this: it uses the
LCI's core, log, node and its policy and publishing methods.
"""

from __future__ import annotations

import logging
import time

from fleet import trace
from fleet.bus.messages import Ack, Correction, Demonstration, ModeChange, Undo
from fleet.bus.node import Item

from .cba import Refused
from .log import LogRecord, ModeRecord

log = logging.getLogger("lci.node")  # the LCI's own lines, as before the split


class TeacherCommands:
    """The LCI's answers to its teacher's queries (a base of ``lci.node.Lci``)."""

    def durable(self, rec: LogRecord) -> bool:
        """Log ``rec`` (fsynced), commit it to the core, send it to the policy; False if the policy did not
        take it yet (it is sent again with the next tick)."""
        self.log.append(rec, time.time_ns())  # log time: wall clock (viewers' dates); simulated time: publish time
        trace.mark("logged", self.tick)
        answered = self.core.commit(rec)
        if rec.kind == "undo":
            self.unremoved.append(f"{self.rid}:{rec.undoes}")
        else:
            self.untrained.append(rec)
        trained = self.train()
        trace.mark("trained", self.tick)
        if answered is not None:
            self.publish_request(answered, pending=False, reason="answered")
        self.publish_event(
            rec.kind,
            rec.action,
            state=rec.state,
            step=rec.tick if rec.kind == "correction" else None,
            teacher=rec.teacher,
        )
        return trained

    def ack(self, rec: LogRecord, trained: bool) -> Ack:
        """A durable command's acknowledgement; for a shared policy with the model version it trained (the
        teacher's done carries it to every LCI of that policy: lci/shared_copy.py)."""
        version = self.policy_version if trained and self.shared_policy else None
        return Ack(ok=True, seq=rec.seq, trained=trained, mode=self.core.mode, policy_version=version)

    def handle(self, item: Item) -> None:
        """Answer one of the teacher's queries (``item``), once what it changes is on disk."""
        msg = item.msg
        trace.mark("command", self.tick, type(msg).__name__)
        try:
            if isinstance(msg, Demonstration):
                rec = self.core.plan_demonstration(msg.action, msg.request_id, self.episode, msg.teacher)
                if rec is None:  # manual mode: drive the robot, learn nothing
                    self.node.reply(item, Ack(ok=True, mode=self.core.mode))
                    return
                trained = self.durable(rec)
                self.node.reply(item, self.ack(rec, trained))
            elif isinstance(msg, Correction):
                rec = self.core.plan_correction(msg.action, msg.tick, msg.teacher)
                trained = self.durable(rec)
                self.node.reply(item, self.ack(rec, trained))
            elif isinstance(msg, Undo):
                rec = self.core.plan_undo(max(self.tick, 0), self.time, self.episode, msg.teacher)
                trained = self.durable(rec)
                self.node.reply(item, self.ack(rec, trained))
            elif isinstance(msg, ModeChange) and msg.hold is not None:  # hold still / go on: not a mode change
                self.core.set_hold(msg.mode, msg.hold)
                log.info("lci %s: %s by %s", self.rid, "held" if msg.hold else "let go", msg.teacher)
                self.node.reply(item, Ack(ok=True, mode=self.core.mode))
            elif isinstance(msg, ModeChange):  # a valid mode (the message's type); logged before it is taken
                self.log.append_mode(
                    ModeRecord(
                        mode=msg.mode,
                        robot=self.rid,
                        tick=max(self.tick, 0),
                        time=self.time,
                        episode=self.episode,
                        teacher=msg.teacher,
                    ),
                    time.time_ns(),
                )
                old = self.core.set_mode(msg.mode)
                if old is not None:
                    self.publish_request(old, pending=False, reason="mode")
                self.publish_event("mode", None, teacher=msg.teacher)
                self.node.reply(item, Ack(ok=True, mode=self.core.mode))
            else:
                self.node.reply(item, Ack(ok=False, error=f"unexpected {type(msg).__name__}"))
        except Refused as exc:
            self.node.refuse(item.key, f"{type(msg).__name__} from {getattr(msg, 'teacher', '?')}: {exc}", "refused")
            self.node.reply(item, Ack(ok=False, error=str(exc), mode=self.core.mode))
        except OSError as exc:  # the log could not be written: nothing is acknowledged
            log.error("lci %s: log write failed: %s", self.rid, exc)
            self.node.reply(item, Ack(ok=False, error=f"log write failed: {exc}", mode=self.core.mode))
