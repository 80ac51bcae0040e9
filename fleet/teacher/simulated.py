"""The simulated teacher: Algorithm 1 of the paper with the task's rules as the oracle.

    loop: if requests are pending: pick one with f(D) and demonstrate
          else: watch the robots acting autonomously and correct a wrong action

It sees only what a teacher could see: the requests and events the LCIs publish. Each
demonstration takes ``demo_response_s`` and each correction ``correction_response_s`` of simulated
time, during which the teacher attends to nothing else.
"""
from __future__ import annotations

import json
import logging
import queue
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from fleet.bus.keys import Keys
from fleet.bus.messages import (PER_TICK, Ack, ClockTick, Correction, Demonstration, DemoRequest, LciEvent,
                                TeacherTick)
from fleet.bus.node import Node, id_of
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.tasks import get_task

from .selection import Pending, SelectionState, get_selection

log = logging.getLogger(__name__)


def flat(state) -> dict[str, float]:
    return {**state.private, **state.shared, **state.calculated}


@dataclass
class Job:
    kind: str  # demonstration | correction
    robot: str
    due: float
    action: str
    request_id: Optional[int] = None
    tick: Optional[int] = None


@dataclass
class Command:
    kind: str
    robot: str
    action: str
    request_id: Optional[int] = None
    tick: Optional[int] = None


class TeacherCore:
    """Algorithm 1 on plain data."""

    def __init__(self, task, ctx, robots: list[str], selection: str, demo_s: float, corr_s: float, seed: int,
                 correct: bool = True):
        self.task, self.ctx, self.robots = task, ctx, robots
        self.select = get_selection(selection)
        self.sel = SelectionState(rng=np.random.default_rng([seed, 11]), robots=list(robots))
        self.demo_s, self.corr_s, self.correct = demo_s, corr_s, correct
        self.pending: dict[str, DemoRequest] = {}
        self.seen: dict[str, int] = {}  # highest request id heard of, per robot
        self.withdrawn: dict[str, int] = {}
        self.busy: Optional[Job] = None
        self.busy_s = 0.0  # teacher time spent

    def on_request(self, req: DemoRequest) -> None:
        self.seen[req.robot] = max(self.seen.get(req.robot, 0), req.request_id)
        if req.pending:
            if req.request_id > self.withdrawn.get(req.robot, 0):  # not already withdrawn
                self.pending[req.robot] = req
        else:
            self.withdrawn[req.robot] = max(self.withdrawn.get(req.robot, 0), req.request_id)
            if req.robot in self.pending and self.pending[req.robot].request_id == req.request_id:
                del self.pending[req.robot]

    def consistent(self, events: dict[str, LciEvent]) -> bool:
        """Whether D agrees with the tick's events (request messages travel apart from events)."""
        for rid, ev in events.items():
            if ev.pending and ev.request_id is not None:
                if self.seen.get(rid, 0) < ev.request_id:
                    return False
        return True

    def reconcile(self, events: dict[str, LciEvent]) -> None:
        for rid, ev in events.items():
            p = self.pending.get(rid)
            if p is not None and (not ev.pending or ev.request_id != p.request_id):
                del self.pending[rid]

    def _start(self, now: float, events: dict[str, LciEvent]) -> None:
        if self.pending:
            d = [Pending(r.robot, r.request_id, r.time, r.confidence, self.robots.index(r.robot))
                 for r in self.pending.values() if r.robot in self.robots]
            if d:
                rid = self.select(d, self.sel)
                req = self.pending[rid]
                best, _ok = self.task.oracle(flat(req.state), self.ctx)
                self.busy = Job("demonstration", rid, now + self.demo_s, best, request_id=req.request_id)
                return
        if not self.correct:
            return
        for rid in self.robots:
            ev = events.get(rid)
            if ev is None or ev.kind != "autonomous" or ev.state is None:
                continue
            best, ok = self.task.oracle(flat(ev.state), self.ctx)
            if ev.action not in ok:
                self.busy = Job("correction", rid, now + self.corr_s, best, tick=ev.tick)
                return

    def on_tick(self, now: float, events: dict[str, LciEvent]) -> list[Command]:
        """Commands to carry out now (the shell sends them and waits for each acknowledgement)."""
        out: list[Command] = []
        self.reconcile(events)
        for _ in range(len(self.robots) + 1):
            if self.busy is None:
                self._start(now, events)
                if self.busy is None:
                    break
            if now + 1e-9 < self.busy.due:
                break
            job, self.busy = self.busy, None
            self.busy_s += self.demo_s if job.kind == "demonstration" else self.corr_s
            if job.kind == "demonstration":
                req = self.pending.get(job.robot)
                if req is None or req.request_id != job.request_id:
                    continue  # withdrawn meanwhile: nothing to do
                del self.pending[job.robot]
                self.sel.last = job.robot
            out.append(Command(job.kind, job.robot, job.action, job.request_id, job.tick))
        return out


def main(cfg: Config, tid: str, settings: ZenohSettings, out_dir: str = ".") -> int:
    keys = Keys(cfg.fleet.name)
    task = get_task(cfg.fleet.task)
    core = TeacherCore(task, task.context(cfg), cfg.robot_ids, cfg.teacher.selection, cfg.teacher.demo_response_s,
                       cfg.teacher.correction_response_s, cfg.fleet.seed, cfg.teacher.correct)
    lockstep = cfg.clock.mode == "lockstep"
    acks = open(Path(out_dir) / f"teacher-{tid}.jsonl", "a", buffering=1)
    with Node(keys, "teacher", tid, settings) as node:
        stop = node.stop_on_signals()
        node.subscribe(keys.clock(), ClockTick, "clock")
        node.subscribe(keys.request("*"), DemoRequest, "request")
        node.subscribe(keys.event("*"), LciEvent, "event")
        node.watch_alive("lci", "alive")
        gone: set[str] = set()  # LCIs whose liveliness token went away: not waited for
        clocks: dict[int, ClockTick] = {}
        events: dict[int, dict[str, LciEvent]] = {}
        tick = None
        log.info("simulated teacher %s up (selection %s)", tid, cfg.teacher.selection)
        while not stop.is_set():
            try:
                item = node.inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            if item.tag == "clock":
                clocks[item.msg.tick] = item.msg
                if tick is None:
                    tick = item.msg.tick
            elif item.tag == "request":
                core.on_request(item.msg)
            elif item.tag == "event":
                if item.msg.kind in PER_TICK:
                    events.setdefault(item.msg.tick, {})[item.msg.robot] = item.msg
            elif item.tag == "alive":
                (gone.discard if item.msg else gone.add)(id_of(item.key))
            while tick is not None and tick in clocks:
                clk = clocks[tick]
                if clk.stop:
                    stop.set()
                    break
                got = events.get(tick, {})
                if lockstep and not (all(r in got for r in cfg.robot_ids if r not in gone) and core.consistent(got)):
                    break
                for cmd in core.on_tick(clk.time, got):
                    if cmd.kind == "demonstration":
                        msg, key = Demonstration(action=cmd.action, request_id=cmd.request_id, teacher=tid), keys.demonstration(cmd.robot)
                    else:
                        msg, key = Correction(action=cmd.action, tick=cmd.tick, teacher=tid), keys.correction(cmd.robot)
                    replies = node.get(key, msg, Ack, timeout=cfg.clock.peer_timeout_s)
                    ack = replies[0][1] if replies else Ack(ok=False, error="no reply")
                    if not ack.ok:
                        log.warning("teacher: %s for %s refused: %s", cmd.kind, cmd.robot, ack.error)
                    acks.write(json.dumps({"tick": tick, "time": clk.time, "kind": cmd.kind, "robot": cmd.robot,
                                           "action": cmd.action, "ok": ack.ok, "seq": ack.seq, "error": ack.error}) + "\n")
                if lockstep:
                    node.publish(keys.teacher_tick(tid), TeacherTick(tick=tick, teacher=tid))
                for d in (clocks, events):
                    for k in [k for k in d if k <= tick]:
                        del d[k]
                tick += 1
        acks.close()
    return 0
