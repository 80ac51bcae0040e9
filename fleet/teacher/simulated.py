"""The simulated teacher: Algorithm 1 of the paper with the task's rules as the oracle.

    loop: if requests are pending: pick one with f(D) and demonstrate
          else: watch the robots acting autonomously and correct a wrong action

What it demonstrates is the task's ``demonstration(features, ctx, recommendation)`` if the task has one
(beacon homing: the robot's own recommendation when the rules accept it), else the oracle's best action.

It sees only what a teacher could see: the requests and events the LCIs publish. Each
demonstration takes ``demo_response_s`` and each correction ``correction_response_s`` of simulated
time, during which the teacher attends to nothing else.

A teacher closer to a person (``TeacherModel``, all off by default): response times drawn from a
lognormal whose median is the configured time, a cost for turning to another robot than the last one
attended, and a chance of not noticing a wrong autonomous action each time it is looked at. Its draws
come from their own random stream, so the default teacher is unchanged.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from fleet.bus.messages import DemoRequest, LciEvent, flat
from fleet.domains import rules_of
from fleet.teacher.allocation import Allocation, Claim, Hold, Shared, TeamView, get_allocation
from fleet.teacher.selection import Pending, SelectionState, get_selection, scale

log = logging.getLogger(__name__)


@dataclass
class Job:
    kind: str  # demonstration | correction | mode
    robot: str
    due: float
    action: str
    request_id: int | None = None
    tick: int | None = None
    dur: float = 0.0
    unsure: bool = False  # a correction of an action the policy was unsure of (the event said so)


@dataclass
class Command:
    kind: str
    robot: str
    action: str
    request_id: int | None = None
    tick: int | None = None
    dur: float = 0.0  # teacher time this command took (simulated s)
    teacher: str = ""  # in a team: the teacher who gave it (fleet.teacher.allocation.Team)


@dataclass(frozen=True)
class TeacherModel:
    response: str = "constant"  # constant | lognormal (median = the configured response time)
    sigma: float = 0.5
    switch_cost_s: float = 0.0
    miss_probability: float = 0.0

    @classmethod
    def from_config(cls, t) -> TeacherModel:
        return cls(t.response, t.response_sigma, t.switch_cost_s, t.miss_probability)


@dataclass
class Watch:
    """What the teacher has seen of one robot in the current episode (for its mode switches)."""

    episode: int = -1
    start: int = 0  # its corrections at the episode's first event
    asked: int = 0  # requests it made in this episode
    last_ok: bool = False  # its last step's action was acceptable to the rules
    corrected: int = 0  # corrections the teacher gave it in this episode
    streak: int = 0  # quiet episodes in a row
    mode: str = "cba"


class TeacherCore:
    """Algorithm 1 on plain data.

    With ``autonomy_after`` = k > 0 the teacher also uses the LCI's modes as the papers' person does: a
    robot in CBA mode that has gone k whole episodes in a row with at most ``autonomy_requests``
    requests and no correction, its last step of each acceptable to the rules, has shown it knows the
    task; the teacher
    switches it to autonomous (it asks no more, and the teacher corrects its wrong actions as it sees
    them). With ``cba_after`` = j > 0 an autonomous robot that needed j corrections in one episode goes
    back to CBA; with ``cba_on`` = "unsure" only corrections of actions the policy was unsure of
    (the event's ``confident`` False: below tau_conf or beyond tau_dist) count, so a robot that is
    confidently wrong is corrected but keeps its mode. Each switch is a command of kind "mode" that
    takes ``mode_s`` of the teacher's time."""

    def __init__(
        self,
        task,
        ctx,
        robots: list[str],
        selection: str,
        demo_s: float,
        corr_s: float,
        seed: int,
        correct: bool = True,
        model: TeacherModel | None = None,
        policy_of: dict[str, str] | None = None,
        ranges: list[tuple[float, float]] | dict[str, list[tuple[float, float]]] | None = None,
        settle_radius: float = 0.1,
        autonomy_after: int = 0,
        cba_after: int = 0,
        mode_s: float = 2.0,
        autonomy_requests: int = 0,
        cba_on: str = "any",
        allocation: Allocation | None = None,
        stream: int = 0,
    ):
        """``allocation``: a team's rule (fleet/teacher/allocation.py; alone: the shared queue, which is
        Algorithm 1); ``stream``: this teacher's place in its team, for random streams of its own (0:
        a teacher alone)."""
        self.task, self.ctx, self.robots = task, ctx, robots
        # a task may give each robot its own view of the rules (its station, its class)
        for_robot = getattr(task, "for_robot", None)
        self.ctxs = {r: (for_robot(ctx, r) if for_robot else ctx) for r in robots}
        self.select = get_selection(selection)
        own = [stream] if stream else []  # a team's teachers draw from streams of their own
        self.sel = SelectionState(
            rng=np.random.default_rng([seed, 11, *own]), robots=list(robots), radius=settle_radius
        )
        self.demo_s, self.corr_s, self.correct = demo_s, corr_s, correct
        self.model = model or TeacherModel()
        self.mrng = np.random.default_rng([seed, 13, *own])  # the person model's own stream
        self.allocation = allocation or Shared()
        self.team: TeamView | None = None  # what it knows of its team at the tick it decides (None: alone)
        self.finished: list[Job] = []  # the jobs it finished at the tick it decided last
        self.policy_of = policy_of or {}
        self.ranges = ranges
        self.attending: str | None = None  # the robot the teacher last turned to
        self.switches = 0
        self.missed = 0
        self.counts = {"demonstration": 0, "correction": 0}
        self.pending: dict[str, DemoRequest] = {}
        self.seen: dict[str, int] = {}  # highest request id heard of, per robot
        self.withdrawn: dict[str, int] = {}
        self.busy: Job | None = None
        self.busy_s = 0.0  # teacher time spent
        self.autonomy_after, self.cba_after, self.mode_s = autonomy_after, cba_after, mode_s
        self.autonomy_requests = autonomy_requests
        if cba_on not in ("any", "unsure"):
            raise ValueError(f"cba_on {cba_on!r}: choose any or unsure")
        self.cba_on = cba_on
        self.watch = {r: Watch() for r in robots}
        self.switch_to: dict[str, str] = {}  # robot -> the mode the teacher has decided to switch it to
        self.counts["mode"] = 0

    @classmethod
    def from_config(cls, cfg, tid: str | None = None) -> TeacherCore:
        """The simulated teacher ``tid`` of ``cfg`` (fleet.config.Config; None: the one teacher), as the
        teacher process and the in-process trainer build it."""
        task = rules_of(cfg)  # validated: a simulated teacher is only made for a domain with rules
        t = cfg.teacher if tid is None else cfg.teacher_for(tid)
        stream = cfg.teacher_ids.index(tid) + 1 if tid is not None and cfg.team else 0
        ids = cfg.robot_ids
        return cls(
            task,
            task.context(cfg),
            ids,
            t.selection,
            t.demo_response_s,
            t.correction_response_s,
            cfg.fleet.seed,
            t.correct,
            model=TeacherModel.from_config(t),
            policy_of={r: cfg.policy_id(r) for r in ids},
            ranges={r: [(f.min, f.max) for f in cfg.for_robot(r).features] for r in ids},
            settle_radius=t.settle_radius,
            autonomy_after=t.autonomy_after,
            cba_after=t.cba_after,
            mode_s=t.mode_response_s,
            autonomy_requests=t.autonomy_requests,
            cba_on=t.cba_on,
            allocation=get_allocation(t.allocation),
            stream=stream,
        )

    def observe_modes(self, events: dict[str, LciEvent]) -> None:
        """Follow each robot through its episodes and decide its mode switches (``autonomy_after``)."""
        if not self.autonomy_after:
            return
        for rid in self.robots:  # in the fleet's order, not the events' arrival order: decisions are deterministic
            ev, w = events.get(rid), self.watch.get(rid)
            if ev is None or w is None:
                continue
            w.mode = ev.mode
            if ev.episode != w.episode:
                if w.episode >= 0:  # the robot's last episode is over: was it quiet?
                    quiet = w.asked <= self.autonomy_requests and ev.corrections == w.start and w.last_ok
                    w.streak = w.streak + 1 if quiet else 0
                    if ev.mode == "cba" and w.streak >= self.autonomy_after and rid not in self.switch_to:
                        self.switch_to[rid] = "autonomous"
                w.episode, w.start, w.asked, w.corrected = ev.episode, ev.corrections, 0, 0
            if ev.kind == "request":
                w.asked += 1
            if ev.state is not None and ev.action is not None:
                w.last_ok = ev.action in self.task.oracle(flat(ev.state), self.ctxs.get(rid, self.ctx))[1]
            elif ev.kind != "idle":
                w.last_ok = False

    def on_request(self, req: DemoRequest) -> None:
        self.seen[req.robot] = max(self.seen.get(req.robot, 0), req.request_id)
        if req.pending:
            if req.request_id > self.withdrawn.get(req.robot, 0):  # not already withdrawn
                self.pending[req.robot] = req
        else:
            self.withdrawn[req.robot] = max(self.withdrawn.get(req.robot, 0), req.request_id)
            if req.robot in self.pending and self.pending[req.robot].request_id == req.request_id:
                del self.pending[req.robot]

    def unheard(self, events: dict[str, LciEvent]) -> dict[str, int]:
        """Robot -> the request its event says is pending but which has not been heard yet (request
        messages travel apart from events)."""
        return {
            rid: ev.request_id
            for rid, ev in events.items()
            if ev.pending and ev.request_id is not None and self.seen.get(rid, 0) < ev.request_id
        }

    def consistent(self, events: dict[str, LciEvent]) -> bool:
        """Whether D agrees with the tick's events."""
        return not self.unheard(events)

    def reconcile(self, events: dict[str, LciEvent]) -> None:
        for rid, ev in events.items():
            p = self.pending.get(rid)
            if p is not None and (not ev.pending or ev.request_id != p.request_id):
                del self.pending[rid]

    def scaled(self, vector: list[float], robot: str) -> tuple[float, ...] | None:
        ranges = self.ranges.get(robot) if isinstance(self.ranges, dict) else self.ranges
        return scale(vector, ranges)

    def duration(self, kind: str, robot: str) -> float:
        """Teacher time for one demonstration or correction of ``robot``, under the person model."""
        base = self.demo_s if kind == "demonstration" else self.corr_s
        m = self.model
        if m.response == "lognormal" and m.sigma > 0 and base > 0:
            base = float(base * np.exp(m.sigma * self.mrng.standard_normal()))
        if self.attending is not None and robot != self.attending:
            self.switches += 1
            base += m.switch_cost_s
        self.attending = robot
        return base

    def _job(self, kind: str, rid: str, now: float, action: str, **kw) -> Job:
        dur = self.duration(kind, rid)
        return Job(kind, rid, now + dur, action, dur=dur, **kw)

    def demonstrate(self, req: DemoRequest) -> str:
        """The action to demonstrate for a request: the task's choice given the robot's recommendation
        (``task.demonstration``), else the oracle's best action."""
        f = flat(req.state)
        ctx = self.ctxs.get(req.robot, self.ctx)
        choose = getattr(self.task, "demonstration", None)
        if choose is not None:
            return choose(f, ctx, req.recommendation)
        return self.task.oracle(f, ctx)[0]

    def may(self, rid: str) -> bool:
        """Whether this teacher may take robot ``rid`` now (alone: always; in a team: nobody else holds
        it and the allocation does not give it to another)."""
        return self.team is None or self.team.may(rid)

    def _start(self, now: float, events: dict[str, LciEvent]) -> None:
        for rid in list(self.switch_to):  # a decided mode switch first: it stops requests or mistakes at once
            if self.may(rid):
                mode = self.switch_to.pop(rid)
                self.busy = Job("mode", rid, now + self.mode_s, mode, dur=self.mode_s)
                return
        first = self.allocation.corrections_first  # priority: a robot acting wrongly before any request
        if first and self._correct(now, events):
            return
        if self.pending:
            d = [
                Pending(
                    r.robot,
                    r.request_id,
                    r.time,
                    r.confidence,
                    self.robots.index(r.robot),
                    self.scaled(r.state.vector, r.robot),
                    self.policy_of.get(r.robot, r.robot),
                    r.nn_distance,
                )
                for r in self.pending.values()
                if r.robot in self.robots and self.may(r.robot)
            ]
            if d:
                self.sel.now = now
                rid = self.allocation.pick(d, self.sel, self.select)
                req = self.pending[rid]
                self.busy = self._job("demonstration", rid, now, self.demonstrate(req), request_id=req.request_id)
                return
        if not first:
            self._correct(now, events)

    def _correct(self, now: float, events: dict[str, LciEvent]) -> bool:
        """Watch the robots acting autonomously and start correcting a wrong action (True: started)."""
        if not self.correct:
            return False
        wrong, best = [], {}
        for i, rid in enumerate(self.robots):
            ev = events.get(rid)
            if ev is None or ev.kind != "autonomous" or ev.state is None or not self.may(rid):
                continue
            b, ok = self.task.oracle(flat(ev.state), self.ctxs.get(rid, self.ctx))
            if ev.action not in ok:
                wrong.append((rid, ev.confidence, i))
                best[rid] = b
        for rid in self.allocation.wrong_order(wrong):
            ev = events[rid]
            if self.model.miss_probability > 0 and self.mrng.random() < self.model.miss_probability:
                self.missed += 1  # not noticed this time
                continue
            self.busy = self._job("correction", rid, now, best[rid], tick=ev.tick, unsure=ev.confident is False)
            return True
        return False

    def on_tick(self, now: float, events: dict[str, LciEvent], team: TeamView | None = None) -> list[Command]:
        """Commands to carry out now (the shell sends them and waits for each acknowledgement). ``team``:
        in a team, what the others hold, answered and took (fleet.teacher.allocation.view_of)."""
        out: list[Command] = []
        self.team, self.finished = team, []
        if team is not None:
            for rid, request_id in team.answered.items():  # another teacher answered it
                p = self.pending.get(rid)
                if p is not None and p.request_id == request_id:
                    del self.pending[rid]
                self.withdrawn[rid] = max(self.withdrawn.get(rid, 0), request_id)
            for rid in team.modes:  # another teacher took this switch
                self.switch_to.pop(rid, None)
        self.reconcile(events)
        self.observe_modes(events)
        for _ in range(len(self.robots) + 1):
            if self.busy is None:
                self._start(now, events)
                if self.busy is None:
                    break
            if now + 1e-9 < self.busy.due:
                break
            job, self.busy = self.busy, None
            self.busy_s += job.dur
            if job.kind == "demonstration":
                req = self.pending.get(job.robot)
                if req is None or req.request_id != job.request_id:
                    continue  # withdrawn meanwhile: nothing to do
                del self.pending[job.robot]
                self.sel.last = job.robot
                self.sel.waited[job.robot] = self.sel.waited.get(job.robot, 0.0) + max(0.0, now - req.time)
            if job.kind == "correction" and self.cba_after and (self.cba_on == "any" or job.unsure):
                w = self.watch[job.robot]
                w.corrected += 1
                if w.mode == "autonomous" and w.corrected >= self.cba_after and job.robot not in self.switch_to:
                    self.switch_to[job.robot] = "cba"  # it errs too often on its own: let it ask again
                    w.streak = 0
            if job.kind == "mode":
                self.watch[job.robot].mode = job.action
                if job.action != "autonomous":
                    self.watch[job.robot].streak = 0
            self.counts[job.kind] += 1
            self.finished.append(job)
            out.append(Command(job.kind, job.robot, job.action, job.request_id, job.tick, job.dur))
        return out

    def claim(self, me: str, tick: int) -> Claim:
        """What this teacher holds after ``tick`` and what it finished at it (a team's claims)."""

        def hold(j: Job) -> Hold:
            return Hold(j.kind, j.robot, j.due, j.request_id)

        return Claim(
            me, tick, hold(self.busy) if self.busy is not None else None, tuple(hold(j) for j in self.finished)
        )

    def report(self) -> dict:
        """What the teacher spent: written to OUT/teacher-<id>.json at the end of a run."""
        return {
            "busy_s": round(self.busy_s, 6),
            "switches": self.switches,
            "missed_wrong_actions": self.missed,
            "demonstrations": self.counts["demonstration"],
            "corrections": self.counts["correction"],
            "mode_changes": self.counts["mode"],
            "model": {
                "response": self.model.response,
                "sigma": self.model.sigma,
                "switch_cost_s": self.model.switch_cost_s,
                "miss_probability": self.model.miss_probability,
            },
        }
