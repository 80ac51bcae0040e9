"""The clock and episode manager: ``flexmlfd clock CONFIG --out DIR``.

lockstep: publish tick t, wait until every live LCI has published its event of t and every live robot
its pose of t, then decide about the episode and publish t+1, which carries the robots' poses of t
(each robot places its teammates' copies from them). The simulated teacher's "done with t" is not
waited for here: each LCI waits for it before its tick t+1 (so t+1 still sees what was taught at t),
while the robots already run t+1's physics. Only before the stop tick does the clock wait for it. Deterministic for a seed and
as fast as the slowest hop. wall: tick every tick_s / speed of real time, waiting for nobody (a human
teacher); an LCI event that comes after its tick is over is still recorded, but not in that tick's
episode verdict.

Episodes: reset to the start; run until every robot occupies a beacon (the task's ``episode_done``);
repeat until one whole episode passes with no request and no correction (``clock.clean_episodes``:
that many in a row). Every per-tick LCI event is
kept as a compact record in OUT/events.jsonl, from which fleet.metrics computes the summary.
"""
from __future__ import annotations

import json
import logging
import queue
import time as _time
from pathlib import Path

from fleet import metrics

from fleet.lockstep import clock_state

from fleet.bus import plausible
from fleet.bus.keys import Keys
from fleet.bus.messages import PER_TICK, ClockTick, LciEvent, Pose, RobotStatus, TeacherTick
from fleet.bus.node import Node, id_of
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.tasks import get_task
from fleet.teacher.simulated import flat

log = logging.getLogger(__name__)
CHECKED = frozenset({"event", "pose", "status", "teacher"})  # inputs judged by fleet.bus.plausible.for_clock


def episode_verdict(task, ctx, states: dict[str, dict], modes: dict[str, str], joined) -> bool:
    """Whether this tick ends the episode: the task's ``episode_done`` over the robots that take part,
    i.e. have joined and are in a mode in which they act. A robot the teacher has switched off or to
    manual does not hold the episode up (DESIGN.md); one switched to autonomous does. ``states[rid]``:
    the robot's features with its action (as ``episode_done`` takes them); ``modes[rid]``: its mode."""
    who = [r for r in joined if modes.get(r, "cba") in metrics.ACTIVE]
    return bool(who) and all(r in states for r in who) and task.episode_done({r: states[r] for r in who}, ctx)


class Episodes:
    """Episode bookkeeping on plain data."""

    def __init__(self, tick_s: float, max_episode_s: float, all_in_s: float = 0.0, clean_needed: int = 1):
        self.tick_s, self.max_ticks = tick_s, max(1, int(round(max_episode_s / tick_s)))
        self.all_in_s = all_in_s  # staggered robots: only an episode started with every robot in can be clean
        self.clean_needed = clean_needed  # learned: this many clean episodes in a row (DESIGN.md: one)
        self.clean_run = 0
        self.episode = 0
        self.start_tick = 0
        self.start_counts: dict[str, tuple[int, int]] | None = None
        self.requests = 0
        self.list: list[dict] = []
        self.learned = False
        self.pending_verdict: dict | None = None

    def counts(self, events: dict[str, LciEvent]) -> dict[str, tuple[int, int]]:
        return {r: (e.demonstrations, e.corrections) for r, e in events.items()}

    def on_tick(self, tick: int, now: float, events: dict[str, LciEvent], done: bool) -> bool:
        """Record tick ``tick``; return True if the next tick starts a new episode."""
        counts = self.counts(events)
        if self.pending_verdict is not None:  # first tick of the next episode: the counts cover the last
            v = self.pending_verdict
            demos = sum(counts[r][0] - v["counts"][r][0] for r in counts if r in v["counts"])
            corrs = sum(counts[r][1] - v["counts"][r][1] for r in counts if r in v["counts"])
            v["record"].update(demonstrations=demos, corrections=corrs)
            v["record"]["clean"] = (v["record"]["completed"] and demos == 0 and corrs == 0 and v["record"]["requests"] == 0
                                    and v["record"]["start_tick"] * self.tick_s + 1e-9 >= self.all_in_s)
            self.clean_run = self.clean_run + 1 if v["record"]["clean"] else 0
            if not self.learned and self.clean_run >= self.clean_needed:
                self.learned = True
                v["record"]["learned"] = True
            self.pending_verdict = None
        if self.start_counts is None:
            self.start_counts = counts
        self.requests += sum(1 for e in events.values() if e.kind == "request")
        timed_out = tick - self.start_tick + 1 >= self.max_ticks
        if done or timed_out:
            rec = {"episode": self.episode, "start_tick": self.start_tick, "end_tick": tick,
                   "duration_s": (tick - self.start_tick + 1) * self.tick_s, "end_time": now + self.tick_s,
                   "completed": bool(done), "requests": self.requests}
            self.list.append(rec)
            self.pending_verdict = {"record": rec, "counts": self.start_counts}
            self.episode += 1
            self.start_tick = tick + 1
            self.start_counts = None
            self.requests = 0
            return True
        return False


def main(cfg: Config, settings: ZenohSettings, out_dir: str = ".", wait_for: list[str] | None = None,
         rejoin: bool = False) -> int:
    """``wait_for``: more peers ("role/id", e.g. "recorder/main") that must be up before tick 0.
    ``rejoin``: a restart (the launcher's): go on from OUT/events.jsonl and OUT/clock.jsonl
    (fleet/lockstep/clock_state.py) instead of starting the session."""
    keys = Keys(cfg.fleet.name)
    task = get_task(cfg.fleet.task)
    ctx = task.context(cfg)
    lockstep = cfg.clock.mode == "lockstep"
    simulated = cfg.teacher.kind == "simulated"
    tick_s = cfg.clock.tick_s
    out = Path(out_dir)
    ids = cfg.robot_ids
    eps = Episodes(tick_s, cfg.clock.max_episode_s, cfg.all_started_s, cfg.clock.clean_episodes)
    max_ticks = int(round(cfg.clock.max_training_s / tick_s))
    def write_episodes(ticks: int, learned: bool, wall: float) -> None:
        (out / "episodes.json").write_text(json.dumps({"episodes": eps.list, "learned": learned, "ticks": ticks,
                                                       "tick_s": tick_s, "wall_time_s": wall}, indent=1))

    resumed = None
    if rejoin:
        resumed = clock_state.rebuild(eps, clock_state.read_lines(out / "events.jsonl"),
                                      clock_state.read_lines(out / clock_state.STATE_FILE), tick_s)
    if resumed is not None:  # only the decided ticks' events stay; the others come again
        tmp = out / "events.jsonl.tmp"
        tmp.write_text("".join(json.dumps(e) + "\n" for e in resumed.events))
        tmp.replace(out / "events.jsonl")
    mode = "a" if resumed is not None else "w"
    with Node(keys, "clock", "main", settings) as node, open(out / "events.jsonl", mode) as evf, \
            open(out / clock_state.STATE_FILE, mode) as stf:
        # SIGTERM / SIGINT: the next tick is the last, then the session stops as at the training cap (the
        # teacher teaches nothing at the last tick, so the summary and the logs agree); a second one, or
        # a wind-down that stalls for peer_timeout_s, stops at once
        stop = node.stop_on_signals()
        node.subscribe(keys.event("*"), LciEvent, "event")
        node.subscribe(keys.teacher_tick("*"), TeacherTick, "teacher")
        # a task whose goal only the world can see (all balls sorted) reads the robots' status facts
        facts_needed = bool(getattr(task, "uses_world_facts", False))
        if facts_needed:
            node.subscribe(keys.status("*"), RobotStatus, "status")
        facts: dict[int, dict[str, dict]] = {}
        # the robots' poses, relayed to every robot in the next tick's message: one message per robot
        # and tick instead of one from each of its teammates
        node.subscribe(keys.pose("*"), Pose, "pose")
        heard: dict[int, dict[str, Pose]] = {}  # tick -> robot -> pose (lockstep)
        latest: dict[str, Pose] = {}  # robot -> its latest pose (wall clock)
        robots_gone: set[str] = set()
        node.watch_alive("lci", "alive_lci")
        node.watch_alive("robot", "alive_robot")
        node.watch_alive("teacher", "alive_teacher")
        need = {("robot", r) for r in ids} | {("lci", r) for r in ids} | {("policy", "service")}
        t0 = _time.monotonic()
        for role in ("policy", "robot", "lci", "teacher"):
            want = {i for rl, i in need if rl == role}
            if role == "teacher":
                if not (simulated and lockstep):
                    continue
                want = {"sim"}
            got = node.wait_alive(role, want, timeout=cfg.clock.peer_timeout_s * 6)
            if stop.is_set():  # told to stop before tick 0: a session of no ticks
                write_episodes(0, False, 0.0)
                return 0
            if not want <= got:
                log.error("clock: %s %s never came up", role, sorted(want - got))
                return 2
        for extra in wait_for or []:
            role, _, ident = extra.partition("/")
            got = node.wait_alive(role, {ident}, timeout=cfg.clock.peer_timeout_s * 6)
            if stop.is_set():
                write_episodes(0, False, 0.0)
                return 0
            if ident not in got:
                log.error("clock: %s never came up", extra)
                return 2
        _time.sleep(0.3)  # let every peer's subscriptions settle before tick 0
        log.info("clock: fleet up in %.1f s; %s, tick %.3f s", _time.monotonic() - t0, cfg.clock.mode, tick_s)
        events: dict[int, dict[str, LciEvent]] = {}
        teacher_done: set[int] = set()
        gone: set[str] = set()
        teacher_gone = False
        tick, reset, stopping = 0, True, False
        if resumed is not None:
            tick, reset, stopping = resumed.tick, resumed.reset, resumed.stop
            log.info("clock: rejoined; going on with tick %d (episode %d, %d episodes so far)", tick, eps.episode,
                     len(eps.list))
        winding = False  # told to stop: the next tick is announced as the last
        hard = False  # told twice, or the wind-down stalled: stop at once
        starts = {r: cfg.start_time(r) for r in ids}  # once: cfg.start_time rebuilds the robot list
        wall0 = _time.monotonic()
        learned = eps.learned
        while True:
            now = tick * tick_s
            stopping = stopping or hard
            poses = ({r: p for r, p in heard.get(tick - 1, {}).items() if r not in robots_gone} if lockstep
                     else {r: p for r, p in latest.items() if r not in robots_gone})
            # a robot the clock has no pose of t-1 from (gone, or restarting) is relayed at the last pose
            # heard: a restarted robot comes back there, teammates keep its copy there and do not wait
            for r in ids:
                if r not in poses and r in latest:
                    poses[r] = latest[r]
            for t in [t for t in heard if t < tick]:
                del heard[t]
            last = tick + 1 >= max_ticks or winding
            node.publish(keys.clock(), ClockTick(tick=tick, time=now, episode=eps.episode, reset=reset, stop=stopping,
                                                 last=last, poses=poses))
            if stopping:
                break
            deadline = wall0 + (tick + 1) * tick_s / cfg.clock.speed if not lockstep else None
            wait_until = _time.monotonic() + cfg.clock.peer_timeout_s
            reannounce = _time.monotonic() + 1.0
            wind_until = _time.monotonic() + cfg.clock.peer_timeout_s if winding else None
            live_lcis, live_robots = set(ids) - gone, set(ids) - robots_gone
            while True:
                got = events.get(tick, {})
                # set comparisons: this is checked after every message the clock takes
                have_all = (live_lcis <= got.keys() and (not facts_needed or live_lcis <= facts.get(tick, {}).keys())
                            and live_robots <= heard.get(tick, {}).keys())
                if lockstep and have_all:
                    break
                if deadline is not None and _time.monotonic() >= deadline:
                    break
                if lockstep and _time.monotonic() > reannounce:
                    # a peer that (re)joined after this tick went out hears it now; robots resend their state
                    node.publish(keys.clock(), ClockTick(tick=tick, time=now, episode=eps.episode, reset=reset,
                                                         last=last, poses=poses))
                    reannounce = _time.monotonic() + 1.0
                if wind_until is not None and _time.monotonic() > wind_until:
                    log.warning("clock: the last tick %d stalled for %.0f s; stopping now", tick,
                                cfg.clock.peer_timeout_s)
                    hard = stopping = True
                    break
                if lockstep and _time.monotonic() > wait_until:
                    log.warning("clock: tick %d still waiting for %s", tick,
                                sorted(set(ids) - set(got) - gone) or "the teacher")
                    wait_until = _time.monotonic() + cfg.clock.peer_timeout_s
                timeout = 0.2 if deadline is None else max(0.0, min(0.2, deadline - _time.monotonic()))
                try:
                    item = node.inbox.get(timeout=timeout)
                except queue.Empty:
                    continue
                if item.tag == "stop":
                    if winding or tick + 1 >= max_ticks:
                        hard = stopping = True
                        break
                    winding = True  # this tick goes on as announced; the next one is the last
                    wind_until = _time.monotonic() + 2 * cfg.clock.peer_timeout_s
                    log.info("clock: told to stop; tick %d will be the last", tick + 1)
                    continue
                if item.tag in CHECKED:  # a tick not yet put, a robot not in the fleet: dropped, logged
                    why = plausible.for_clock(item.tag, item.msg, keys.robot_of(item.key), tick, ids)
                    if why:
                        node.refuse(item.key, why)
                        continue
                if item.tag == "event" and item.msg.kind in PER_TICK:
                    if item.msg.tick < tick:  # wall mode: late for its tick's verdict, still a record
                        evf.write(json.dumps(metrics.compact(item.msg)) + "\n")
                    else:
                        events.setdefault(item.msg.tick, {})[item.msg.robot] = item.msg
                elif item.tag == "status":
                    if item.msg.tick >= tick:
                        facts.setdefault(item.msg.tick, {})[keys.robot_of(item.key)] = item.msg.world
                elif item.tag == "pose":
                    r = keys.robot_of(item.key)
                    if r not in ids:
                        continue
                    if item.msg.tick >= tick:
                        heard.setdefault(item.msg.tick, {})[r] = item.msg
                    if r not in latest or item.msg.tick >= latest[r].tick:
                        latest[r] = item.msg
                elif item.tag == "teacher":
                    teacher_done.add(item.msg.tick)
                elif item.tag == "alive_lci":
                    (gone.discard if item.msg else gone.add)(id_of(item.key))
                    live_lcis = set(ids) - gone
                elif item.tag == "alive_robot":
                    (robots_gone.discard if item.msg else robots_gone.add)(id_of(item.key))
                    live_robots = set(ids) - robots_gone
                elif item.tag == "alive_teacher":
                    teacher_gone = not item.msg
            got = events.pop(tick, {})
            for r in ids:
                if r in got:
                    evf.write(json.dumps(metrics.compact(got[r])) + "\n")
            seen = facts.pop(tick, {})
            for t in [t for t in facts if t < tick]:
                del facts[t]
            states = {r: {**flat(e.state), "action": e.action, "world": seen.get(r, {})}
                      for r, e in got.items() if e.state is not None}
            joined = [r for r in ids if now + 1e-9 >= starts[r]]  # all of them unless staggered
            done = episode_verdict(task, ctx, states, {r: e.mode for r, e in got.items()}, joined)
            reset = eps.on_tick(tick, now, got, done)
            if eps.learned:
                learned = True
                stopping = True
            if last:  # the cap: this tick was announced as the last
                stopping = True
            if stopping and lockstep and simulated:  # let the teacher finish what it does at this tick
                until = _time.monotonic() + cfg.clock.peer_timeout_s
                while tick not in teacher_done and not hard and not teacher_gone and _time.monotonic() < until:
                    try:
                        item = node.inbox.get(timeout=0.2)
                    except queue.Empty:
                        continue
                    if item.tag == "teacher":
                        why = plausible.for_clock(item.tag, item.msg, "", tick, ids)
                        if why:
                            node.refuse(item.key, why)
                        else:
                            teacher_done.add(item.msg.tick)
                    elif item.tag == "stop":
                        hard = True
                    elif item.tag == "alive_teacher":
                        teacher_gone = not item.msg
            for t in [t for t in teacher_done if t < tick]:
                teacher_done.discard(t)
            evf.flush()  # to the OS at every tick: a restarted clock goes on from these two files
            stf.write(clock_state.decision(tick, done, reset, stopping))
            stf.flush()
            tick += 1
        wall = _time.monotonic() - wall0
        write_episodes(tick, learned, wall)
        log.info("clock: %d ticks in %.1f s wall (%.0f ticks/s), learned=%s", tick, wall, tick / max(wall, 1e-9), learned)
    return 0
