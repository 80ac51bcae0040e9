"""A whole lockstep training session in this one process: the robots' worlds (``InProcessFleet``), one
``LciCore`` per robot, the policies (``policy_service.policy``), the simulated teacher's
``TeacherCore`` and the clock's ``Episodes``: the same pure logic the processes run, wired together with
plain calls instead of Zenoh messages, in the order a lockstep tick has (see ``lci/node.py``,
``fleet/teacher/simulated.py``, ``fleet/lockstep/clock.py``).

It is for studies that need many runs (a classifier's parameters, a task's thresholds): it gives the
same session as ``flexmlfd run`` for the same config and seed, every LCI event of every tick, so the
same demonstrations, episodes and simulated times (``tests/fleet/test_fleet_integration.py`` checks
that on short runs: an unstaggered, a staggered and a heterogeneous fleet), at a fraction of the wall
time, because no message is serialised, sent and validated. It is not the product's run: that one is the fleet of
processes, and every figure quoted as a result comes from it.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

from fleet.bus.messages import LciEvent, StateSnapshot
from fleet.config import Config
from fleet.inproc.worlds import InProcessFleet
from fleet.lockstep.episodes import Judge
from fleet.metrics import EventRecord, training_time
from fleet.teacher.allocation import Team, get_allocation
from fleet.teacher.simulated import TeacherCore
from lci.cba import Answer, LciCore, Refused, needs_query
from lci.log import recovered_mode
from policy_service.model import decide
from policy_service.node import PolicyService
from policy_service.policy import fit


@dataclass
class Result:
    robots: int
    learned: bool
    ticks: int
    training_time_s: float
    episodes: int
    demonstrations: dict[str, int] = field(default_factory=dict)
    corrections: dict[str, int] = field(default_factory=dict)
    requests: int = 0
    wall_time_s: float = 0.0
    fit_s: float = 0.0
    switches: int = 0  # the teacher's mode changes
    teacher_s: float = 0.0  # simulated seconds the teacher spent (demonstrations, corrections, mode changes)
    records: list = field(default_factory=list)  # every LCI event as a fleet.metrics.EventRecord (keep=True)
    models: dict = field(default_factory=dict)  # pid -> the final policy_service.policy.Model
    params: dict = field(default_factory=dict)  # pid -> its Params

    @property
    def demonstrations_total(self) -> int:
        return sum(self.demonstrations.values())


class Session:
    """One in-process session: the LCIs' cores, the policies, the teacher's core and the episode judge,
    stepped in the order of a lockstep tick."""

    def __init__(self, cfg: Config, observe=None, keep: bool = False):
        if cfg.clock.mode != "lockstep" or cfg.people:
            raise ValueError("in-process training needs clock.mode = lockstep and simulated teachers")
        self.cfg, self.observe, self.keep = cfg, observe, keep
        self.judge = Judge(cfg)
        self.ids = ids = cfg.robot_ids
        self.service = PolicyService(cfg)
        cfgs = {r: cfg.for_robot(r) for r in ids}
        self.kinds = {r: {f.name: f.kind for f in cfgs[r].features} for r in ids}
        self.pids = pids = {r: cfg.policy_id(r) for r in ids}
        self.shared_policy = {r: sum(p == pids[r] for p in pids.values()) > 1 for r in ids}
        self.starts = {r: cfg.start_time(r) for r in ids}
        # a staggered robot's LCI is off until its robot joins the fleet, then in the config's mode (lci/node.py)
        modes = {r: recovered_mode([], cfg.lci.initial_mode, self.starts[r]) for r in ids}
        self.join_modes = {r: modes[r][1] for r in ids}
        self.cores = {r: LciCore(r, pids[r], tuple(cfgs[r].actions), mode=modes[r][0]) for r in ids}
        # a team: its teachers in rank order, each with the claims its process would hear (allocation.Team)
        self.teacher = (
            Team(
                {t: TeacherCore.from_config(cfg, t) for t in cfg.teacher_ids},
                ids,
                get_allocation(cfg.teacher.allocation),
            )
            if cfg.team
            else TeacherCore.from_config(cfg)
        )
        self.fit_s = 0.0
        self.requests = 0
        self.records: list[EventRecord] = []

    def refit(self, pid: str) -> None:
        t0 = _time.perf_counter()
        svc = self.service
        ds = svc.datasets[pid]
        svc.models[pid] = fit(dict(ds.points), ds.version, svc.params_by[pid], svc.estimator)
        self.fit_s += _time.perf_counter() - t0

    def add(self, rid: str, rec) -> None:
        pid = self.pids[rid]
        self.service.datasets[pid].apply(
            [(f"{rid}:{rec.seq}", list(rec.state.vector), rec.action)], [], self.service.params_by[pid].actions
        )
        self.refit(pid)

    def lci_tick(self, rid: str, tick: int, now: float, episode: int, reset: bool, values: dict) -> LciEvent:
        """What the LCI process does at a tick (lci/node.py ``Lci.do_tick``), with the policy asked directly."""
        core, teacher, pid = self.cores[rid], self.teacher, self.pids[rid]
        if self.join_modes[rid] is not None and now + 1e-9 >= self.starts[rid]:
            core.set_mode(self.join_modes[rid])
            self.join_modes[rid] = None
        if reset:
            old = core.new_episode()
            if old is not None:
                teacher.on_request(core.request_message(old, False, "episode"))
        by = {"private": {}, "shared": {}, "calculated": {}}
        for name, v in values.items():
            by[self.kinds[rid][name]][name] = v
        state = StateSnapshot(vector=list(values.values()), **by)
        answer = None
        if needs_query(
            core.mode, core.queued, core.pending is not None, self.shared_policy[rid] or core.changed_while_pending
        ):
            model = self.service.models[pid]
            ((a, c, nn, auto),) = decide(model, self.service.params_by[pid], [state.vector])
            tau = None if model.boundary or a is None else model.tau_conf.get(a)  # as lci/node.py ask_policy
            answer = Answer(a, c, nn, auto, model.version, tau)
        step = core.step(tick, now, episode, state, answer)
        if self.observe is not None:
            self.observe(tick, rid, step, self.service.models[pid])
        if step.withdrawn is not None:
            teacher.on_request(core.request_message(step.withdrawn, False, step.withdraw_reason))
        if step.new_request is not None:
            teacher.on_request(core.request_message(step.new_request, True))
            self.requests += 1
        event = core.event(tick, now, episode, step.kind, step.action, state, step.answer)
        if self.keep:
            self.records.append(EventRecord.of(event))
        return event

    def teach(self, cmd, episode: int) -> None:
        """One of the teacher's commands, as the LCI process handles its query (``Lci.handle``)."""
        core, teacher = self.cores[cmd.robot], self.teacher
        if cmd.kind == "mode":
            old = core.set_mode(cmd.action)
            if old is not None:
                teacher.on_request(core.request_message(old, False, "mode"))
            return
        try:
            if cmd.kind == "demonstration":
                rec = core.plan_demonstration(cmd.action, cmd.request_id, episode, cmd.teacher or "sim")
            else:
                rec = core.plan_correction(cmd.action, cmd.tick, cmd.teacher or "sim")
        except Refused:
            return
        if rec is None:
            return
        answered = core.commit(rec)
        self.add(cmd.robot, rec)
        if answered is not None:
            teacher.on_request(core.request_message(answered, False, "answered"))

    def run(self) -> int:
        """Ticks until learned or the simulated-time cap; returns the number of ticks run."""
        eps, tick_s = self.judge.episodes, self.cfg.clock.tick_s
        max_ticks = int(round(self.cfg.clock.max_training_s / tick_s))
        actions: list[str | None] = [None] * len(self.ids)
        reset, tick = True, 0
        with InProcessFleet(self.cfg) as fleet:
            while tick < max_ticks:
                now, episode = tick * tick_s, eps.episode
                last = tick + 1 >= max_ticks  # as ClockTick.last: the teacher teaches nothing at the cap's last tick
                view = fleet.tick(episode, reset, actions, now)
                events = {rid: self.lci_tick(rid, tick, now, episode, reset, view.features[rid]) for rid in self.ids}
                actions = [events[rid].action for rid in self.ids]
                for cmd in [] if last else self.teacher.on_tick(now, events):
                    self.teach(cmd, episode)
                _done, reset = self.judge.tick(tick, now, events, view.facts)
                tick += 1
                if eps.learned:
                    break
        return tick


def train(cfg: Config, observe=None, keep: bool = False) -> Result:
    """Run training to the end (learned, or the simulated-time cap) and return what it took.
    ``observe(tick, robot, step, model)``, if given, sees every LCI step and the policy model it was
    decided with (for analyses of why robots ask). ``keep``: also return every LCI event as a
    ``fleet.metrics.EventRecord`` (``Result.records``, what OUT/events.jsonl holds for a fleet run)."""
    wall0 = _time.perf_counter()
    s = Session(cfg, observe, keep)
    ticks = s.run()
    eps, ids = s.judge.episodes, s.ids
    return Result(
        robots=len(ids),
        learned=eps.learned,
        ticks=ticks,
        training_time_s=training_time(eps.list, eps.learned, ticks, cfg.clock.tick_s),
        episodes=len(eps.list),
        demonstrations={r: s.cores[r].demonstrations for r in ids},
        corrections={r: s.cores[r].corrections for r in ids},
        requests=s.requests,
        wall_time_s=_time.perf_counter() - wall0,
        fit_s=s.fit_s,
        switches=s.teacher.counts["mode"],
        teacher_s=s.teacher.busy_s,
        records=s.records,
        models=dict(s.service.models),
        params=dict(s.service.params_by),
    )
