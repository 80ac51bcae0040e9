"""The simulated teacher's process: ``flexmlfd teacher CONFIG --id sim --out DIR``. A thin shell around
``fleet.teacher.simulated.TeacherCore`` (Algorithm 1, pure): it hears the clock's ticks, the LCIs'
requests and events, runs the core once every LCI's event of a tick is in (lockstep), gives each
command to its LCI and waits for the acknowledgement, writes both to OUT/teacher-<id>.jsonl, and says
when it is done with a tick (``clock/teacher/<id>``: each LCI waits for it before its next tick).

In a team (``teacher.count`` > 1 or ``teacher.team``) that done is also its claim, and it decides a tick
only once it has the claims it decides with (fleet/teacher/allocation.py ``claims_for``): so several
teacher processes never take one robot, and a lockstep run stays deterministic.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from fleet import trace
from fleet.bus import plausible
from fleet.bus.keys import Keys
from fleet.bus.messages import (
    PER_TICK,
    Ack,
    ClockTick,
    Correction,
    Demonstration,
    LciEvent,
    ModeChange,
    TeacherJob,
    TeacherTick,
)
from fleet.bus.node import Node, id_of
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.lockstep.loop import Waiter
from fleet.teacher.allocation import Claim, claims_for, get_allocation, view_of
from fleet.teacher.simulated import Command, TeacherCore

log = logging.getLogger(__name__)


def recover_account(core: TeacherCore, path: Path) -> None:
    """What an earlier incarnation of this teacher did, from its command log: its teacher time and
    counts go on from there (the summary's teacher time is the whole session's)."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):  # a line cut short by the kill: dropped, so appending stays JSON lines
        data = data[: data.rfind(b"\n") + 1]
        with open(path, "r+b") as f:
            f.truncate(len(data))
    for line in data.decode("utf-8", "replace").splitlines():
        try:
            row = json.loads(line)
            core.busy_s += float(row.get("dur", 0.0))
            core.counts[row["kind"]] = core.counts.get(row["kind"], 0) + 1
        except (ValueError, KeyError, TypeError):
            continue


class TeacherShell:
    """The simulated teacher's process state around its ``TeacherCore``: the clock's ticks and the LCIs'
    events by tick, which LCIs are gone, and what it last said it is done with."""

    def __init__(self, cfg: Config, tid: str, node: Node, core: TeacherCore, acks):
        self.cfg, self.tid, self.node, self.core, self.acks = cfg, tid, node, core, acks
        self.keys = node.keys
        self.lockstep = cfg.clock.mode == "lockstep"
        self.robots = cfg.robot_ids  # once: the property builds the robot entries anew at each call
        self.gone: set[str] = set()  # LCIs whose liveliness token went away: not waited for
        # an LCI that comes back is waited for from the first tick it takes part in (its first event), not
        # before: the clock may be ticks ahead of this teacher, so it may (re)join at a later tick
        self.joined_at: dict[str, int] = {}
        self.back: set[str] = set()  # gone LCIs whose liveliness token is there again
        self.clocks: dict[int, ClockTick] = {}
        self.events: dict[int, dict[str, LciEvent]] = {}
        self.tick: int | None = None
        self.latest_clock: int | None = None
        self.rejoined = False  # came up while the fleet ran (a restart): LCIs are waited for once heard from
        self.done: TeacherTick | None = None  # the last "done with t" published
        self.since = time.monotonic()  # when it came to the tick it is at
        # a team: the others' claims by tick, who of them is gone, who came back (waited for from the first
        # claim heard after that), who was given up on at a stalled tick
        self.team = cfg.team
        self.mates = [t for t in cfg.teacher_ids if t != tid]
        self.lockstep_mates = [t for t in cfg.simulated_teachers if t != tid]
        self.rule = get_allocation(cfg.teacher_for(tid).allocation) if self.team else None
        self.heard: dict[str, dict[int, Claim]] = {t: {} for t in self.mates}
        self.mates_gone: set[str] = set()
        self.mates_from: dict[str, int] = {}  # a teacher that came back: the first tick it is waited for
        self.given_up: set[str] = set()
        self.first: int | None = None  # the first tick it took part in
        # shared policy -> the model version its LCIs' acks of this tick's commands reported: said with the
        # done, so each LCI of that policy knows which copy of it is current (lci/shared_copy.py)
        self.versions: dict[str, int] = {}

    def say_done(self) -> None:
        """Say again what is done, for an LCI that (re)joined and missed it (it waits for the teacher's
        done with t-1 before its tick t), as the clock re-announces ticks."""
        if self.done is not None:
            self.node.publish(self.keys.teacher_tick(self.tid), self.done)

    def take(self, item) -> bool:
        """One inbox item, then every tick that is ready; True once the stop tick came."""
        msg, keys = item.msg, self.keys
        if item.tag in ("clock", "request", "event"):  # implausible for the teacher's view of time: dropped
            why = plausible.for_teacher(
                item.tag,
                msg,
                None if item.tag == "clock" else keys.robot_of(item.key),
                self.tick,
                self.latest_clock,
                self.lockstep,
            )
            if why:
                self.node.refuse(item.key, why)
                return False
        if item.tag == "clock":
            self.on_clock(msg)
        elif item.tag == "request":
            self.core.on_request(msg)
        elif item.tag == "event" and msg.kind in PER_TICK:
            self.events.setdefault(msg.tick, {})[msg.robot] = msg
            if self.rejoined and msg.robot not in self.joined_at:
                self.joined_at[msg.robot] = msg.tick
            if msg.robot in self.gone and msg.robot in self.back:
                self.gone.discard(msg.robot)
                self.back.discard(msg.robot)
                self.joined_at[msg.robot] = msg.tick
        elif item.tag == "alive":
            r = id_of(item.key)
            if not msg:
                self.gone.add(r)
                self.back.discard(r)
            elif r in self.gone:  # back again: waited for once its first event comes (above)
                self.back.add(r)
        elif item.tag == "claim":
            self.on_claim(id_of(item.key), msg)
        elif item.tag == "alive_teacher":
            t = id_of(item.key)
            if t in self.heard:
                if not msg:
                    self.mates_gone.add(t)
                elif t in self.mates_gone:  # back: waited for from the first claim it puts
                    self.mates_gone.discard(t)
                    self.mates_from[t] = -1
        return self.advance()

    def on_claim(self, t: str, msg: TeacherTick) -> None:
        """Another teacher's done with a tick, and its claim."""
        if t not in self.heard:
            return
        why = plausible.for_teacher("claim", msg, None, self.tick, self.latest_clock, self.lockstep)
        if why:
            self.node.refuse(self.keys.teacher_tick(t), why)
            return
        self.heard[t][msg.tick] = Claim.of(msg)
        if self.mates_from.get(t) == -1:
            self.mates_from[t] = msg.tick + 1
        self.given_up.discard(t)

    def ranked(self, tick: int) -> list[str]:
        """The team taking part at ``tick`` in rank order (this teacher too): not gone, heard from since it
        came back, not given up on at this stalled tick; in wall mode every teacher heard of."""
        out = []
        for t in self.cfg.teacher_ids:
            if t == self.tid:
                out.append(t)
            elif not self.lockstep:
                if t in self.heard and self.heard[t] and t not in self.mates_gone:
                    out.append(t)
            elif t in self.lockstep_mates and t not in self.mates_gone and t not in self.given_up:
                if self.mates_from.get(t, 0) <= tick:
                    out.append(t)
        return out

    def team_claims(self, tick: int, now: float) -> tuple[dict[str, Claim], list[str]]:
        """The claims this teacher decides ``tick`` with, and the teachers it still waits for (lockstep;
        wall mode: the latest claim of each, waiting for nobody)."""
        if not self.lockstep or (self.rejoined and tick == self.first):  # (a restart: the latest it hears)
            return {t: c[max(c)] for t, c in self.heard.items() if c and t not in self.mates_gone}, []
        return claims_for(self.tid, self.ranked(tick), self.heard, tick, now)

    def on_clock(self, msg: ClockTick) -> None:
        self.clocks[msg.tick] = msg
        self.latest_clock = max(msg.tick, -1 if self.latest_clock is None else self.latest_clock)
        if self.tick is None:
            self.tick = self.first = msg.tick
            if self.tick > 0 and self.lockstep:
                # a restart: the LCIs may wait for a done with tick-1 that the last incarnation never said;
                # saying it also tells each LCI this teacher listens, so it sends its pending request again
                # (the requests are the teacher's whole view of the fleet)
                self.rejoined = True
                self.done = TeacherTick(tick=self.tick - 1, teacher=self.tid, busy_s=round(self.core.busy_s, 6))
                self.node.publish(self.keys.teacher_tick(self.tid), self.done)
                log.info("simulated teacher %s rejoined at tick %d", self.tid, self.tick)

    def ready(self, tick: int, got: dict[str, LciEvent]) -> bool:
        """Lockstep: every LCI that takes part at ``tick`` (not gone; a rejoined teacher's LCIs from
        their first event) has sent its event, and the events agree with the requests heard."""
        return all(r in got for r in self.taking_part(tick)) and self.core.consistent(got)

    def taking_part(self, tick: int) -> list[str]:
        """The LCIs waited for at ``tick``: not gone, and (a rejoined teacher's) heard from by then."""
        return [
            r
            for r in self.robots
            if r not in self.gone and self.joined_at.get(r, tick + 1 if self.rejoined else -1) <= tick
        ]

    def missing(self, stalled_s: float = 0.0) -> list[str]:
        """What the tick this teacher is at still waits for, for the log: nothing unless it has been at
        that tick for ``stalled_s`` (the teacher waits all along; only a stalled tick is news)."""
        if time.monotonic() - self.since < stalled_s:
            return []
        if self.tick is None:
            return ["the clock's first tick"]
        if self.tick not in self.clocks:  # not announced yet: nothing is late, unless later ones were
            later = self.latest_clock is not None and self.latest_clock > self.tick
            return [f"the clock's tick {self.tick} (heard up to {self.latest_clock})"] if later else []
        if not self.lockstep:
            return []
        tick, got = self.tick, self.events.get(self.tick, {})
        out = [f"lci/{r}'s event of tick {tick}" for r in self.taking_part(tick) if r not in got]
        if self.team:
            late = self.team_claims(tick, self.clocks[tick].time)[1]
            out += [f"teacher/{t}'s claim of tick {tick} or {tick - 1}" for t in late]
            if late and time.monotonic() - self.since > 3 * stalled_s:  # it stopped without its token going
                log.warning("teacher %s: giving up on %s at tick %d", self.tid, ", ".join(late), tick)
                self.given_up.update(late)
        for rid, request_id in self.core.unheard(got).items():
            out.append(
                f"lci/{rid}'s request {request_id} (its event of tick {tick} says it is pending; "
                f"heard up to {self.core.seen.get(rid, 0)})"
            )
        return out

    def advance(self) -> bool:
        while self.tick is not None and self.tick in self.clocks:
            tick, clk = self.tick, self.clocks[self.tick]
            if clk.stop:
                return True
            got = self.events.get(tick, {})
            if self.lockstep and not self.ready(tick, got):
                break
            view = None
            if self.team:
                claims, late = self.team_claims(tick, clk.time)
                if late:
                    break
                view = view_of(self.tid, self.ranked(tick), self.robots, self.rule, claims, tick)
            trace.mark("events_in", tick)
            self.versions = {}
            for cmd in [] if clk.last else self.core.on_tick(clk.time, got, view):
                self.command(cmd, tick, clk.time)
            if self.lockstep or self.team:
                self.done = self.done_of(tick)
                self.node.publish(self.keys.teacher_tick(self.tid), self.done)
                trace.mark("done", tick)
            for d in (self.clocks, self.events):
                for k in [k for k in d if k <= tick]:
                    del d[k]
            for c in self.heard.values():
                for k in [k for k in c if k < tick - 1]:
                    del c[k]
            self.tick += 1
            self.since = time.monotonic()
        return False

    def done_of(self, tick: int) -> TeacherTick:
        """This teacher's done with ``tick``: in a team also its claim (what it holds, what it finished)."""
        c = self.core.claim(self.tid, tick)

        def job(h):
            return TeacherJob(kind=h.kind, robot=h.robot, due=h.due, request_id=h.request_id)

        return TeacherTick(
            tick=tick,
            teacher=self.tid,
            busy_s=round(self.core.busy_s, 6),
            job=job(c.job) if self.team and c.job is not None else None,
            done=[job(h) for h in c.done] if self.team else [],
            policies=dict(self.versions),
        )

    def command(self, cmd: Command, tick: int, time: float) -> None:
        """Give one command to its LCI, wait for the acknowledgement, and log both."""
        keys, tid = self.keys, self.tid
        if cmd.kind == "demonstration":
            msg, key = (
                Demonstration(action=cmd.action, request_id=cmd.request_id, teacher=tid),
                keys.demonstration(cmd.robot),
            )
        elif cmd.kind == "mode":
            msg, key = ModeChange(mode=cmd.action, teacher=tid), keys.mode(cmd.robot)
        else:
            msg, key = Correction(action=cmd.action, tick=cmd.tick, teacher=tid), keys.correction(cmd.robot)
        trace.mark("cmd_start", tick, f"{cmd.kind} {cmd.robot}")
        replies = self.node.get(key, msg, timeout=self.cfg.clock.peer_timeout_s)
        trace.mark("cmd_end", tick, f"{cmd.kind} {cmd.robot}")
        ack = replies[0][1] if replies else Ack(ok=False, error="no reply")
        if not ack.ok:
            log.warning("teacher: %s for %s refused: %s", cmd.kind, cmd.robot, ack.error)
        elif ack.policy_version is not None:
            pid = self.cfg.policy_id(cmd.robot)
            self.versions[pid] = max(self.versions.get(pid, 0), ack.policy_version)
        self.acks.write(
            json.dumps(
                {
                    "tick": tick,
                    "time": time,
                    "kind": cmd.kind,
                    "robot": cmd.robot,
                    "action": cmd.action,
                    "ok": ack.ok,
                    "seq": ack.seq,
                    "error": ack.error,
                    "dur": round(cmd.dur, 6),
                }
            )
            + "\n"
        )


def main(cfg: Config, tid: str, settings: ZenohSettings, out_dir: str = ".") -> int:
    keys = Keys(cfg.fleet.name)
    core = TeacherCore.from_config(cfg, tid if tid in cfg.teacher_ids else None)
    acks_path = Path(out_dir) / f"teacher-{tid}.jsonl"
    recover_account(core, acks_path)  # a restarted teacher: the time the earlier one spent counts too
    with Node(keys, "teacher", tid, settings) as node, open(acks_path, "a", buffering=1) as acks:
        stop = node.stop_on_signals()
        node.subscribe(keys.clock(), "clock")
        node.subscribe(keys.request("*"), "request")
        node.subscribe(keys.event("*"), "event")
        node.watch_alive("lci", "alive")
        if cfg.team:  # the others' claims, and who of them is there
            node.subscribe(keys.teacher_tick("*"), "claim")
            node.watch_alive("teacher", "alive_teacher")
        shell = TeacherShell(cfg, tid, node, core, acks)
        log.info(
            "simulated teacher %s up (selection %s%s)",
            tid,
            cfg.teacher.selection,
            f", allocation {shell.rule.name}, team {', '.join(cfg.teacher_ids)}" if cfg.team else "",
        )
        Waiter(
            node,
            shell.take,
            ready=lambda: False,
            stop=stop,
            poll_s=0.5,
            idle=shell.say_done,
            idle_s=0.5,
            missing=lambda: shell.missing(cfg.clock.peer_timeout_s),
            what=f"simulated teacher {tid}: its tick",
            warn_s=cfg.clock.peer_timeout_s,
        ).run()
    (Path(out_dir) / f"teacher-{tid}.json").write_text(json.dumps(core.report(), indent=1))
    return 0
