"""A whole lockstep training session in this one process: the robots' worlds (``InProcessFleet``), one
``LciCore`` per robot, the policies (``policy_service.policy``), the simulated teacher's
``TeacherCore`` and the clock's ``Episodes``: the same pure logic the processes run, wired together with
plain calls instead of Zenoh messages, in the order a lockstep tick has (see ``lci/node.py``,
``fleet/teacher/simulated.py``, ``fleet/lockstep/clock.py``).

It is for studies that need many runs (a classifier's parameters, a task's thresholds): it gives the
same demonstrations, episodes and simulated times as ``flexmlfd run`` for the same config and seed
(``tests/test_fleet_integration.py``, the same-seed test, checks that on a short run), at a fraction of the wall time, because no
message is serialised, sent and validated. It is not the product's run: that one is the fleet of
processes, and every figure quoted as a result comes from it.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

from fleet.bus.messages import DemoRequest, LciEvent, StateSnapshot
from fleet.lockstep.episodes import Judge, robot_state
from fleet.config import Config
from fleet.inproc.worlds import InProcessFleet
from fleet.metrics import compact, training_time
from fleet.bus.messages import flat
from fleet.teacher.simulated import TeacherCore
from lci.cba import Answer, LciCore, Refused, needs_query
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
    records: list = field(default_factory=list)  # every LCI event as fleet.metrics.compact records (keep=True)
    models: dict = field(default_factory=dict)  # pid -> the final policy_service.policy.Model
    params: dict = field(default_factory=dict)  # pid -> its Params

    @property
    def demonstrations_total(self) -> int:
        return sum(self.demonstrations.values())


def train(cfg: Config, observe=None, keep: bool = False) -> Result:
    """Run training to the end (learned, or the simulated-time cap) and return what it took.
    ``observe(tick, robot, step, model)``, if given, sees every LCI step and the policy model it was
    decided with (for analyses of why robots ask). ``keep``: also return every LCI event as a compact
    record (``Result.records``, what OUT/events.jsonl holds for a fleet run)."""
    wall0 = _time.perf_counter()
    if cfg.clock.mode != "lockstep" or cfg.teacher.kind != "simulated":
        raise ValueError("in-process training needs clock.mode = lockstep and a simulated teacher")
    if any(cfg.start_time(r) > 0 for r in cfg.robot_ids):
        raise ValueError("in-process training does not stagger robots")
    judge = Judge(cfg)
    eps = judge.episodes
    ids = cfg.robot_ids
    service = PolicyService(cfg)
    cfgs = {r: cfg.for_robot(r) for r in ids}
    kinds = {r: {f.name: f.kind for f in cfgs[r].features} for r in ids}
    pids = {r: cfg.policy_id(r) for r in ids}
    shared_policy = {r: sum(p == pids[r] for p in pids.values()) > 1 for r in ids}
    cores = {r: LciCore(r, pids[r], tuple(cfgs[r].actions), mode=cfg.lci.initial_mode) for r in ids}
    teacher = TeacherCore.from_config(cfg)
    tick_s = cfg.clock.tick_s
    max_ticks = int(round(cfg.clock.max_training_s / tick_s))
    fit_s = 0.0
    requests = 0
    records: list[dict] = []

    def refit(pid: str) -> None:
        nonlocal fit_s
        t0 = _time.perf_counter()
        ds = service.datasets[pid]
        service.models[pid] = fit(dict(ds.points), ds.version, service.params_by[pid], service.estimator)
        fit_s += _time.perf_counter() - t0

    def add(rid: str, rec) -> None:
        ds = service.datasets[pids[rid]]
        ds.apply([(f"{rid}:{rec.seq}", list(rec.state.vector), rec.action)], [], service.params_by[pids[rid]].actions)
        refit(pids[rid])

    actions: list[str | None] = [None] * len(ids)
    reset, tick = True, 0
    with InProcessFleet(cfg) as fleet:
        while tick < max_ticks:
            now = tick * tick_s
            episode = eps.episode
            last = tick + 1 >= max_ticks  # as ClockTick.last: the teacher teaches nothing at the cap's last tick
            view = fleet.tick(episode, reset, actions)
            events: dict[str, LciEvent] = {}
            states: dict[str, dict] = {}
            for i, rid in enumerate(ids):
                core = cores[rid]
                if reset:
                    old = core.new_episode()
                    if old is not None:
                        teacher.on_request(cores[rid].request_message(old, False, "episode"))
                values = view.features[rid]
                by = {"private": {}, "shared": {}, "calculated": {}}
                for name, v in values.items():
                    by[kinds[rid][name]][name] = v
                state = StateSnapshot(vector=list(values.values()), **by)
                ask = needs_query(core.mode, core.queued, core.pending is not None,
                                  shared_policy[rid] or core.changed_while_pending)
                answer = None
                if ask:
                    model = service.models[pids[rid]]
                    a, c, nn, auto = model.query(service.params_by[pids[rid]].normalise([state.vector]))[0]
                    answer = Answer(a, c, nn, auto, model.version)
                step = core.step(tick, now, episode, state, answer)
                if observe is not None:
                    observe(tick, rid, step, service.models[pids[rid]])
                actions[i] = step.action
                if step.withdrawn is not None:
                    teacher.on_request(cores[rid].request_message(step.withdrawn, False, step.withdraw_reason))
                if step.new_request is not None:
                    teacher.on_request(cores[rid].request_message(step.new_request, True))
                    requests += 1
                events[rid] = core.event(tick, now, episode, step.kind, step.action, state, step.answer)
                states[rid] = robot_state(flat(state), step.action, view.facts.get(rid))
                if keep:
                    records.append(compact(events[rid]))
            for cmd in ([] if last else teacher.on_tick(now, events)):
                core = cores[cmd.robot]
                if cmd.kind == "mode":
                    old = core.set_mode(cmd.action)
                    if old is not None:
                        teacher.on_request(cores[cmd.robot].request_message(old, False, "mode"))
                    continue
                try:
                    if cmd.kind == "demonstration":
                        rec = core.plan_demonstration(cmd.action, cmd.request_id, episode, "sim")
                    else:
                        rec = core.plan_correction(cmd.action, cmd.tick, "sim")
                except Refused:
                    continue
                if rec is None:
                    continue
                answered = core.commit(rec)
                add(cmd.robot, rec)
                if answered is not None:
                    teacher.on_request(cores[cmd.robot].request_message(answered, False, "answered"))
            done = judge.done(now, states, {r: e.mode for r, e in events.items()})
            reset = eps.on_tick(tick, now, events, done)
            tick += 1
            if eps.learned:
                break
    return Result(robots=len(ids), learned=eps.learned, ticks=tick,
                  training_time_s=training_time(eps.list, eps.learned, tick, tick_s),
                  episodes=len(eps.list), demonstrations={r: cores[r].demonstrations for r in ids},
                  corrections={r: cores[r].corrections for r in ids}, requests=requests,
                  wall_time_s=_time.perf_counter() - wall0, fit_s=fit_s, switches=teacher.counts["mode"],
                  records=records, models=dict(service.models), params=dict(service.params_by))
