"""Allocation rules: which teacher of a team serves which request or robot (interactive fleet
learning's question, Fleet-DAgger's priority allocation, here for CBA's confidence-based requests).

Several teachers share one fleet (``teacher.count`` or ``teacher.team``). Each runs Algorithm 1 on its
own (``fleet.teacher.simulated.TeacherCore``, or a person at a page); the allocation rule says what it
may take and in what order (``teacher.allocation``; pluggable like f(D): a name of ``ALLOCATIONS`` or
a dotted path to an ``Allocation``):

- ``shared``: one queue for all. A free teacher takes the next request of f(D) that no other teacher
  holds; with none left to it, a wrong autonomous action of a robot nobody holds.
- ``partition``: robots are dealt round-robin among the teachers present (robot i to teacher i mod M, in
  rank order); each answers and corrects only its own. When a teacher leaves (its process killed, a
  person's page closed) the robots are dealt again among those left: it hands its robots back.
- ``priority``: Fleet-DAgger's order (constraint violation, then uncertainty, then risk) adapted to CBA:
  a robot acting wrongly on its own first (the correction it is worth: CBA's constraint), then the
  pending requests by lowest confidence, then by largest d_NN (the most novel state), then the longest
  waiting.

How a team stays consistent with no coordinator (lockstep, deterministic for a seed): teachers have a
rank (the config's order). Each says, with its "done with t" (``TeacherTick``), what it holds after
tick t (``job``) and what it finished at t (``done``): its claim. At tick t teacher k decides knowing the
claims of t of those ranked before it (they decided t first) and the claims of t-1 of those after it.
A teacher whose claim of t-1 says it is busy beyond t decides nothing at t, so its claim of t is known
without waiting for it (``claims_for``). No two teachers take one robot, and an LCI refuses a second
demonstration for one request anyway (lci/cba.py ``answered_by``).

Pure functions and plain data; the teacher process (fleet/teacher/process.py), the in-process
``Team`` and a person's page (fleet/gui/team.py) use the same ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from fleet.dotted import DottedPathError, resolve_dotted
from fleet.teacher.selection import Pending, SelectionState

EPS = 1e-9


# ---------------------------------------------------------------------------------------------- claims
@dataclass(frozen=True)
class Hold:
    """A job a teacher is on, or finished: ``kind`` demonstration | correction | mode."""

    kind: str
    robot: str
    due: float
    request_id: int | None = None


@dataclass(frozen=True)
class Claim:
    """What one teacher said with its done of ``tick``: the job it holds after it, the jobs it finished at
    it; a person's page also whether someone is at it and the robots the person took."""

    teacher: str
    tick: int
    job: Hold | None = None
    done: tuple[Hold, ...] = ()
    present: bool = True
    takes: tuple[tuple[str, int], ...] = ()  # (robot, the tick it was taken)

    @classmethod
    def of(cls, msg) -> Claim:
        """The claim a ``fleet.bus.messages.TeacherTick`` carries."""

        def hold(j):
            return Hold(j.kind, j.robot, j.due, j.request_id)

        return cls(
            msg.teacher,
            msg.tick,
            hold(msg.job) if msg.job is not None else None,
            tuple(hold(j) for j in msg.done),
            msg.present,
            tuple(sorted(msg.takes.items())),
        )


def acts_at(claim: Claim | None, now: float) -> bool:
    """Whether a teacher whose last claim is ``claim`` may decide anything at simulated time ``now``: it
    is free, or its job is due (a teacher with no claim yet counts as free)."""
    return claim is None or claim.job is None or claim.job.due <= now + EPS


def claims_for(
    me: str, ranked: list[str], heard: dict[str, dict[int, Claim]], tick: int, now: float
) -> tuple[dict[str, Claim], list[str]]:
    """The claims teacher ``me`` decides tick ``tick`` (at ``now``) with, and the teachers it still waits
    for. ``ranked``: the teachers taking part, in rank order; ``heard``: teacher -> tick -> claim.

    Those ranked before ``me``: their claim of ``tick`` (or, busy beyond ``now`` by their claim of
    tick-1, that claim carried on: they decide nothing at ``tick``); those after: their claim of tick-1.
    At tick 0 there is no claim of tick-1: everyone is free."""
    out: dict[str, Claim] = {}
    missing: list[str] = []
    before = True
    for t in ranked:
        if t == me:
            before = False
            continue
        mine = heard.get(t, {})
        prev = mine.get(tick - 1)
        if tick > 0 and prev is None:
            missing.append(t)
            continue
        if not before:
            if prev is not None:
                out[t] = prev
            continue
        if acts_at(prev, now):
            cur = mine.get(tick)
            if cur is None:
                missing.append(t)
            else:
                out[t] = cur
        else:
            out[t] = Claim(t, tick, prev.job, (), prev.present, prev.takes)
    return out, missing


# ------------------------------------------------------------------------------------------ the rules
class Allocation:
    """A rule: which robots a teacher may take (``owner``) and in what order (``pick``, ``corrections_first``).
    The base is the shared queue."""

    name = "shared"
    corrections_first = False  # a wrong autonomous action before any request (priority)

    def owner(self, robot: str, robots: list[str], teachers: list[str]) -> str | None:
        """The teacher ``robot`` belongs to among ``teachers`` (present, rank order); None: anyone's."""
        return None

    def pick(self, d: list[Pending], s: SelectionState, select: Callable) -> str:
        """Which of the requests ``d`` (all this teacher may take) it answers next."""
        return select(d, s)

    def wrong_order(self, wrong: list[tuple[str, float | None, int]]) -> list[str]:
        """The robots acting wrongly (robot, confidence of its action, its place in the fleet) in the
        order a free teacher looks at them: the fleet's order (Algorithm 1)."""
        return [r for r, _c, _o in sorted(wrong, key=lambda w: w[2])]


class Shared(Allocation):
    """One queue for all: f(D) over the requests nobody else holds."""


class Partition(Allocation):
    """Robots dealt round-robin among the teachers present; each serves only its own."""

    name = "partition"

    def owner(self, robot: str, robots: list[str], teachers: list[str]) -> str | None:
        if not teachers or robot not in robots:
            return None
        return teachers[robots.index(robot) % len(teachers)]


def priority_key(p: Pending, now: float) -> tuple:
    """Fleet-DAgger's uncertainty, then risk, for a CBA request: lowest confidence, largest d_NN, longest
    waiting, then the fleet's order."""
    c = p.confidence if p.confidence is not None else 0.0
    nn = p.nn_distance if p.nn_distance is not None else float("inf")
    return (c, -nn, p.time - now, p.order)


class Priority(Allocation):
    """Constraint violation (a wrong autonomous action) first, then uncertainty (lowest confidence, then
    largest d_NN), then risk (longest wait)."""

    name = "priority"
    corrections_first = True

    def pick(self, d: list[Pending], s: SelectionState, select: Callable) -> str:
        return min(d, key=lambda p: priority_key(p, s.now)).robot

    def wrong_order(self, wrong: list[tuple[str, float | None, int]]) -> list[str]:
        return [r for r, _c, _o in sorted(wrong, key=lambda w: (w[1] if w[1] is not None else 0.0, w[2]))]


ALLOCATIONS: dict[str, type[Allocation]] = {"shared": Shared, "partition": Partition, "priority": Priority}


def get_allocation(name: str) -> Allocation:
    """The rule named ``name`` (``ALLOCATIONS``), or an ``Allocation`` subclass by dotted path."""
    if name in ALLOCATIONS:
        return ALLOCATIONS[name]()
    if "." in name or ":" in name:
        try:
            obj = resolve_dotted(name)
        except DottedPathError as exc:
            raise ValueError(f"teacher.allocation = {name!r}: {exc}") from None
        rule = obj() if isinstance(obj, type) and issubclass(obj, Allocation) else obj
        if not isinstance(rule, Allocation):
            raise ValueError(f"teacher.allocation = {name!r} is not a fleet.teacher.allocation.Allocation")
        return rule
    raise ValueError(f"teacher.allocation = {name!r}: choose from {sorted(ALLOCATIONS)} or give a dotted path")


# ---------------------------------------------------------------------------------- one teacher's view
@dataclass
class TeamView:
    """What teacher ``me`` knows of its team when it decides a tick: who is present (rank order), which
    robots others hold, which requests they answered, which mode switches they took."""

    me: str
    teachers: list[str]
    robots: list[str]
    rule: Allocation
    held: dict[str, str] = field(default_factory=dict)  # robot -> the other teacher holding it
    answered: dict[str, int] = field(default_factory=dict)  # robot -> request id another teacher answered
    modes: set[str] = field(default_factory=set)  # robots whose mode switch another teacher took
    takes: dict[str, str] = field(default_factory=dict)  # robot -> the person who took it (pages)

    def owner(self, robot: str) -> str | None:
        """Whose robot ``robot`` is: the person who took it, else the rule's (None: anyone's)."""
        if robot in self.takes and self.takes[robot] in self.teachers:
            return self.takes[robot]
        return self.rule.owner(robot, self.robots, self.teachers)

    def may(self, robot: str) -> bool:
        """Whether ``me`` may take ``robot`` now: nobody else holds it and it is not another's."""
        if robot in self.held:
            return False
        own = self.owner(robot)
        return own is None or own == self.me


def view_of(
    me: str, ranked: list[str], robots: list[str], rule: Allocation, claims: dict[str, Claim], tick: int
) -> TeamView:
    """Teacher ``me``'s view at ``tick`` from the others' ``claims`` (``claims_for``): a robot is held by
    the job a teacher is on and, at this very tick, by those it finished at it. A teacher that is not
    present (a person with no page open) holds nothing and is dealt no robot."""
    present = [t for t in ranked if t == me or claims.get(t) is None or claims[t].present]
    v = TeamView(me, present, list(robots), rule)
    takes: list[tuple[int, int, str, str]] = []  # (tick, rank, robot, person): the latest take wins
    for t in ranked:
        c = claims.get(t)
        if c is None or not c.present:
            continue
        for r, at in c.takes:  # (``me``'s own claim counts for its takes only)
            takes.append((at, ranked.index(t), r, t))
        if t == me:
            continue
        if c.job is not None:
            v.held[c.job.robot] = t
            if c.job.kind == "mode":
                v.modes.add(c.job.robot)
        for d in c.done:
            if c.tick == tick:
                v.held[d.robot] = t
            if d.kind == "demonstration" and d.request_id is not None:
                v.answered[d.robot] = d.request_id
            if d.kind == "mode":
                v.modes.add(d.robot)
    for _tick, _rank, r, t in sorted(takes):
        v.takes[r] = t
    return v


# ---------------------------------------------------------------------------------- the team in one process
class Team:
    """M ``TeacherCore``s deciding in rank order, each with the claims it would have heard: the in-process
    twin of M teacher processes (the same decisions for the same events). Quacks like one core for the
    in-process trainer: ``on_request``, ``on_tick`` (every command, in rank order, each tagged with its
    teacher), ``busy_s``, ``counts``."""

    def __init__(self, cores: dict[str, object], robots: list[str], rule: Allocation):
        self.cores, self.robots, self.rule = cores, list(robots), rule
        self.ranked = list(cores)
        self.heard: dict[str, dict[int, Claim]] = {t: {} for t in self.ranked}
        self.tick = 0

    def on_request(self, req) -> None:
        for core in self.cores.values():
            core.on_request(req)

    def on_tick(self, now: float, events: dict, tick: int | None = None, apply=None) -> list:
        """Every teacher's commands of this tick, in rank order, each command's ``teacher`` set. ``apply(cmd)``,
        if given, carries a command out before the next teacher decides (as an LCI answers at once)."""
        t = self.tick if tick is None else tick
        out = []
        for me in self.ranked:
            claims, missing = claims_for(me, self.ranked, self.heard, t, now)
            assert not missing, missing  # in one process every claim is there
            view = view_of(me, self.ranked, self.robots, self.rule, claims, t)
            cmds = self.cores[me].on_tick(now, events, view)
            for c in cmds:
                c.teacher = me
                if apply is not None:
                    apply(c)
            out += cmds
            self.heard[me][t] = self.cores[me].claim(me, t)
            for old in [k for k in self.heard[me] if k < t - 1]:
                del self.heard[me][old]
        self.tick = t + 1
        return out

    @property
    def busy_s(self) -> float:
        return sum(c.busy_s for c in self.cores.values())

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for c in self.cores.values():
            for k, v in c.counts.items():
                out[k] = out.get(k, 0) + v
        return out
