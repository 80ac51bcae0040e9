"""The clock and episode manager: ``flexmlfd clock CONFIG --out DIR``.

lockstep: publish tick t, wait until every live LCI has published its event of t and every live robot
its pose of t (``ClockInputs.ready``), then judge the tick (fleet/lockstep/episodes.py) and publish
t+1, which carries the robots' poses of t (each robot places its teammates' copies from them). The
simulated teacher's "done with t" is not waited for here: each LCI waits for it before its tick t+1
(so t+1 still sees what was taught at t), while the robots already run t+1's physics. Only before the
stop tick does the clock wait for it. Deterministic for a seed and as fast as the slowest hop.
wall: tick every tick_s / speed of real time, waiting for nobody (a human teacher); an LCI event that
comes after its tick is over is still recorded, but not in that tick's episode verdict.

Every per-tick LCI event is kept as a record (fleet.metrics.EventRecord) in OUT/events.jsonl (the
summary is computed from it), every decision in OUT/clock.jsonl (a restarted clock goes on from both).
"""

from __future__ import annotations

import collections
import json
import logging
import statistics
import time as _time
from pathlib import Path

from fleet import metrics, topology, trace
from fleet.bus import plausible
from fleet.bus.keys import Keys
from fleet.bus.messages import ClockTick
from fleet.bus.node import Node
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.launch import formation
from fleet.launch.session_files import keep_earlier
from fleet.lockstep import clock_state
from fleet.lockstep.clock_inputs import REJOIN_REANNOUNCE_S, ClockInputs
from fleet.lockstep.episodes import Judge
from fleet.lockstep.loop import Waiter

log = logging.getLogger(__name__)
CHECKED = frozenset({"event", "pose", "status", "teacher"})  # inputs judged by fleet.bus.plausible.for_clock


class Clock:
    """One clock session: announces ticks, waits for them (lockstep) or for their time (wall), judges
    them and writes what it decided."""

    def __init__(self, cfg: Config, node: Node, out: Path, evf, stf, judge: Judge, resumed=None):
        self.cfg, self.node, self.out, self.evf, self.stf, self.judge = cfg, node, out, evf, stf, judge
        self.keys = Keys(cfg.fleet.name)
        self.ids = cfg.robot_ids
        self.lockstep = cfg.clock.mode == "lockstep"
        self.teachers = cfg.simulated_teachers  # waited for before the stop tick, each by its own done
        self.simulated = bool(self.teachers)
        self.tick_s = cfg.clock.tick_s
        self.max_ticks = int(round(cfg.clock.max_training_s / self.tick_s))
        self.inputs = ClockInputs(self.ids, self.keys, bool(getattr(self.judge.task, "uses_world_facts", False)))
        self.announced_at = 0.0  # when the tick was last announced (monotonic s)
        self.first_announced_at = 0.0  # ... and first
        self.took: collections.deque[float] = collections.deque(maxlen=21)  # the last ticks' wall times (s)
        self.tick, self.reset, self.stopping = 0, True, False
        if resumed is not None:
            self.tick, self.reset, self.stopping = resumed.tick, resumed.reset, resumed.stop
        self.winding = False  # told to stop: the next tick is announced as the last
        self.ended_by: str | None = None  # a teacher who ended this episode at the page (EpisodeEnd)
        self.hard = False  # told twice, or the wind-down stalled: stop at once
        self.wind_until: float | None = None
        self.learned = judge.episodes.learned
        self.wall0 = _time.monotonic()
        self.written: dict[int, set[str]] = {}  # tick -> robots whose event of it is in events.jsonl
        for r in resumed.records if resumed is not None else []:
            if r.tick >= self.tick - 100:
                self.written.setdefault(r.tick, set()).add(r.robot)

    def announcement(self, stop: bool = False) -> ClockTick:
        return ClockTick(
            tick=self.tick,
            time=self.tick * self.tick_s,
            episode=self.judge.episodes.episode,
            reset=self.reset,
            stop=stop,
            last=self.last,
            poses=self.poses,
        )

    def announce(self) -> bool:
        """Publish the next tick; False once that was the stop tick."""
        self.stopping = self.stopping or self.hard
        self.poses = self.inputs.poses_for(self.tick, self.lockstep)
        self.last = self.tick + 1 >= self.max_ticks or self.winding
        trace.mark("announce", self.tick)
        self.node.publish(self.keys.clock(), self.announcement(stop=self.stopping))
        self.announced_at = self.first_announced_at = _time.monotonic()
        return not self.stopping

    def typical_s(self) -> float:
        """How long a tick takes now: the median wall time of the last ticks (0 before the first)."""
        return statistics.median(self.took) if self.took else 0.0

    def reannounce(self) -> None:
        """Lockstep, while the tick waits: announce it again for a peer that (re)joined after it went out
        (often while one whose token came back has not put its part, else every second)."""
        now = _time.monotonic()
        if now - self.announced_at >= self.inputs.reannounce_s(self.tick, now, self.typical_s()) - 1e-3:
            self.node.publish(self.keys.clock(), self.announcement())
            self.announced_at = now

    def take(self, item) -> bool:
        """One inbox item while waiting for the tick; True: stop waiting (stop at once)."""
        if item.tag == "episode_end":
            if item.msg.tick > self.tick:  # a tick not yet announced: not one the teacher saw
                self.node.refuse(item.key, f"episode end for tick {item.msg.tick}, ahead of tick {self.tick}")
            elif self.ended_by is None:
                self.ended_by = item.msg.teacher
                log.info(
                    "clock: teacher %s ended episode %d at tick %d",
                    item.msg.teacher,
                    self.judge.episodes.episode,
                    self.tick,
                )
            return False
        if item.tag == "stop":
            if self.winding or self.tick + 1 >= self.max_ticks:
                self.hard = self.stopping = True
                return True
            self.winding = True  # this tick goes on as announced; the next one is the last
            self.wind_until = _time.monotonic() + 2 * self.cfg.clock.peer_timeout_s
            log.info("clock: told to stop; tick %d will be the last", self.tick + 1)
            return False
        if item.tag in CHECKED:  # a tick not yet put, a robot not in the fleet: dropped, logged
            why = plausible.for_clock(item.tag, item.msg, self.keys.robot_of(item.key), self.tick, self.ids)
            if why:
                self.node.refuse(item.key, why)
                return False
        late = self.inputs.take(item, self.tick, _time.monotonic())
        if late is not None and late.robot not in self.written.get(late.tick, ()):
            # wall clock: an event after its tick was decided is still a record. One that is already
            # recorded is a copy: an LCI puts its last event again when it hears its tick re-announced,
            # which may reach it after the clock moved on (a loaded machine); it is not recorded twice
            self.write_event(late)
        return False

    def write_event(self, ev) -> None:
        self.evf.write(json.dumps(metrics.EventRecord.of(ev).as_json()) + "\n")
        self.written.setdefault(ev.tick, set()).add(ev.robot)

    def wait(self) -> None:
        """Until the tick can be judged: lockstep, every input of it is in; wall, its time is up."""
        deadline = None if self.lockstep else self.wall0 + (self.tick + 1) * self.tick_s / self.cfg.clock.speed
        self.wind_until = _time.monotonic() + self.cfg.clock.peer_timeout_s if self.winding else None

        def stalled() -> bool:
            if self.wind_until is not None and _time.monotonic() > self.wind_until:
                log.warning(
                    "clock: the last tick %d stalled for %.0f s; stopping now", self.tick, self.cfg.clock.peer_timeout_s
                )
                self.hard = self.stopping = True
                return True
            return False

        # a peer that (re)joined after this tick went out hears it again (every second; every 0.2 s while
        # one whose token came back has not put its part: ``reannounce``); robots resend
        Waiter(
            self.node,
            self.take,
            ready=lambda: self.lockstep and self.inputs.ready(self.tick),
            missing=lambda: self.inputs.missing(self.tick) or ["the teacher"],
            what=f"clock: tick {self.tick}",
            warn_s=self.cfg.clock.peer_timeout_s,
            deadline=deadline,
            poll_s=0.2,
            idle=self.reannounce if self.lockstep else None,
            idle_s=REJOIN_REANNOUNCE_S,
            abort=stalled,
        ).run()

    def decide(self) -> None:
        """Judge the tick, write it, and move to the next."""
        self.took.append(_time.monotonic() - self.first_announced_at)
        trace.mark("ready", self.tick)
        got, seen = self.inputs.pop(self.tick)
        for r in self.ids:
            if r in got:
                self.write_event(got[r])
        for t in [t for t in self.written if t < self.tick - 100]:  # copies come within seconds
            del self.written[t]
        done, self.reset = self.judge.tick(self.tick, self.tick * self.tick_s, got, seen, self.ended_by is not None)
        self.ended_by = None
        if self.judge.episodes.learned:
            self.learned = self.stopping = True
        if self.last:  # the cap: this tick was announced as the last
            self.stopping = True
        if self.stopping and self.lockstep and self.simulated:
            self.wait_teacher()
        done_ticks = self.inputs.teacher_done
        for t in [t for t in done_ticks if t < self.tick]:
            del done_ticks[t]
        self.evf.flush()  # to the OS at every tick: a restarted clock goes on from these two files
        self.stf.write(clock_state.decision(self.tick, done, self.reset, self.stopping))
        self.stf.flush()
        self.tick += 1

    def wait_teacher(self) -> None:
        """Before the stop tick: let the teachers finish what they do at this tick."""
        inputs = self.inputs

        def take(item) -> bool:
            if item.tag == "teacher":
                why = plausible.for_clock(item.tag, item.msg, "", self.tick, self.ids)
                if why:
                    self.node.refuse(item.key, why)
                else:
                    inputs.take(item, self.tick)
            elif item.tag == "stop":
                self.hard = True
            elif item.tag == "alive_teacher":
                inputs.take(item, self.tick)
            return False

        Waiter(
            self.node,
            take,
            ready=lambda: inputs.teachers_done(self.tick, self.teachers) or self.hard,
            deadline=_time.monotonic() + self.cfg.clock.peer_timeout_s,
            poll_s=0.2,
        ).run()

    def write_episodes(self) -> None:
        eps, wall = self.judge.episodes, _time.monotonic() - self.wall0
        (self.out / "episodes.json").write_text(
            json.dumps(
                {
                    "episodes": eps.list,
                    "learned": self.learned,
                    "ticks": self.tick,
                    "tick_s": self.tick_s,
                    "wall_time_s": wall,
                },
                indent=1,
            )
        )
        log.info(
            "clock: %d ticks in %.1f s wall (%.0f ticks/s), learned=%s",
            self.tick,
            wall,
            self.tick / max(wall, 1e-9),
            self.learned,
        )


def wait_for_fleet(node: Node, cfg: Config, wait_for: list[str], stop, out: Path | None = None) -> int | None:
    """Every process of the fleet's topology (and ``wait_for``'s extras) up before tick 0, within
    ``formation.form_timeout_s``. None: up; else the exit status (0: told to stop meanwhile,
    ``formation.FORMATION_FAILED``: some never came up; they are logged, all in one line, and written
    to OUT/formation.json for the launcher to explain)."""
    t0 = _time.monotonic()
    peers = topology.clock_waits_for(cfg) + [
        (role, ident) for role, _, ident in (w.partition("/") for w in wait_for or [])
    ]
    groups: dict[str, set[str]] = {}  # one wait per role, in the topology's order
    for role, ident in peers:
        groups.setdefault(role, set()).add(ident)
    deadline = t0 + formation.form_timeout_s(cfg, len(peers))
    seen: dict[str, set[str]] = {}
    for role, want in groups.items():
        seen[role] = node.wait_alive(role, set(want), timeout=max(0.5, deadline - _time.monotonic()))
        if stop.is_set():  # told to stop before tick 0: a session of no ticks
            return 0
        if not set(want) <= seen[role]:
            for later in groups:  # who else is missing, for one complete list
                if later not in seen:
                    seen[later] = node.alive_now(later)
            gone = formation.missing(peers, seen)
            waited = _time.monotonic() - t0
            log.error(
                "clock: the fleet did not form in %.0f s: %d of %d missing: %s",
                waited,
                len(gone),
                len(peers),
                " ".join(gone),
            )
            if out is not None:
                formation.write_failure(out, gone, waited, len(peers))
            return formation.FORMATION_FAILED
    _time.sleep(0.3)  # let every peer's subscriptions settle before tick 0
    log.info("clock: fleet up in %.1f s; %s, tick %.3f s", _time.monotonic() - t0, cfg.clock.mode, cfg.clock.tick_s)
    return None


def resume(cfg: Config, out: Path, rejoin: str, judge: Judge) -> clock_state.Resumed | None:
    """The session this clock goes on with in OUT (``clock_state.how_to_start``), its decided ticks fed
    back through ``judge``; None: a new session (a finished one in OUT is kept in OUT/earlier/<n>/)."""
    resumed = None
    start = clock_state.how_to_start(out, rejoin)
    if start == "after":  # a finished session in OUT: its records kept in OUT/earlier/<n>/
        kept = keep_earlier(out, clock_state.CLOCK_FILES)
        log.info("clock: %s holds a finished session; its records are kept in %s; a new session starts", out, kept)
    if start == "rejoin":
        resumed = clock_state.rebuild(
            judge.episodes,
            clock_state.read_lines(out / "events.jsonl"),
            clock_state.read_lines(out / clock_state.STATE_FILE),
            cfg.clock.tick_s,
        )
    if resumed is not None:  # only the decided ticks' events stay; the others come again
        tmp = out / "events.jsonl.tmp"
        tmp.write_text("".join(json.dumps(e) + "\n" for e in resumed.events))
        tmp.replace(out / "events.jsonl")
    return resumed


def main(
    cfg: Config, settings: ZenohSettings, out_dir: str = ".", wait_for: list[str] | None = None, rejoin: str = "never"
) -> int:
    """``wait_for``: more peers ("role/id", e.g. "recorder/main") that must be up before tick 0.
    ``rejoin`` (``clock_state.how_to_start``): "always", a restart (the launcher's): go on from
    OUT/events.jsonl and OUT/clock.jsonl (fleet/lockstep/clock_state.py) instead of starting the
    session; "unfinished" (compose's): go on only if this clock had not finished the session there."""
    keys = Keys(cfg.fleet.name)
    out = Path(out_dir)
    judge = Judge(cfg)
    resumed = resume(cfg, out, rejoin, judge)
    mode = "a" if resumed is not None else "w"
    with (
        Node(keys, "clock", topology.MAIN_ID, settings) as node,
        open(out / "events.jsonl", mode) as evf,
        open(out / clock_state.STATE_FILE, mode) as stf,
    ):
        # SIGTERM / SIGINT: the next tick is the last, then the session stops as at the training cap (the
        # teacher teaches nothing at the last tick, so the summary and the logs agree); a second one, or
        # a wind-down that stalls for peer_timeout_s, stops at once
        stop = node.stop_on_signals()
        clock = Clock(cfg, node, out, evf, stf, judge, resumed)
        node.subscribe(keys.event("*"), "event")
        node.subscribe(keys.teacher_tick("*"), "teacher")
        node.subscribe(keys.episode_end("*"), "episode_end")
        if clock.inputs.facts_needed:  # a task whose goal only the world can see (all balls sorted)
            node.subscribe(keys.status("*"), "status")
        # the robots' poses, relayed to every robot in the next tick's message: one message per robot
        # and tick instead of one from each of its teammates
        node.subscribe(keys.pose("*"), "pose")
        for role in ("lci", "robot", "teacher"):
            node.watch_alive(role, f"alive_{role}")
        # a clock that died after it announced the stop tick: the others may have ended on it already
        early = None if resumed is not None and resumed.stop else wait_for_fleet(node, cfg, wait_for, stop, out)
        if early is not None:
            if early == 0:
                clock.write_episodes()
            return early
        if resumed is not None:
            log.info(
                "clock: rejoined; going on with tick %d (episode %d, %d episodes so far)",
                clock.tick,
                judge.episodes.episode,
                len(judge.episodes.list),
            )
        clock.wall0 = _time.monotonic()
        while clock.announce():
            clock.wait()
            clock.decide()
        clock.write_episodes()
    return 0
