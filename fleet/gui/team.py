"""One person's page in a team of teachers (``flexmlfd gui --as-teacher --id P``, started by ``run`` for
each person of ``teacher.team`` / ``teacher.count`` with ``--teacher human``): plain data, no Zenoh.

The person is teacher/<P>. Their page shows their own queue: the requests of the robots the allocation
rule gives them among the teachers present (``fleet.teacher.allocation``: partition deals the robots
among them; shared and priority give every robot to anyone, and a robot another teacher works on is
theirs meanwhile), and everyone else's, where any robot can be taken: a take moves that robot to this
person's queue for as long as they are present (the latest take of a robot wins, ties by rank).

Presence is the page: the person is present while at least one page of theirs is open (a page closed, or
the GUI process gone, whose liveliness token goes with it, hands their robots back). What each person
holds and took goes out as their claim (``TeacherTick`` on clock/teacher/<P>, ``present``, ``takes``) a
few times a second; every teacher's page and every simulated teacher of the team hears it and computes
the same owners from the same claims. Two people clicking one robot cannot both demonstrate: the robot's
LCI takes the first demonstration of a request and refuses the second, naming who gave the first
(lci/cba.py ``answered_by``).
"""

from __future__ import annotations

from fleet.bus.messages import TeacherTick
from fleet.teacher.allocation import Allocation, Claim, TeamView, view_of


class PageTeam:
    """What person ``me``'s page knows of the team: the others' latest claims, who of them is up, what
    ``me`` took, and how many of ``me``'s pages are open."""

    def __init__(self, me: str, teachers: list[str], robots: list[str], rule: Allocation, kinds: dict[str, str]):
        self.me, self.ids, self.robots, self.rule, self.kinds = me, list(teachers), list(robots), rule, dict(kinds)
        self.claims: dict[str, Claim] = {}
        self.alive: set[str] = set()
        self.takes: dict[str, int] = {}  # robot -> the tick this person took it
        self.pages = 0
        self.tick = 0  # the latest clock tick heard (the claims' tick)

    @property
    def present(self) -> bool:
        return self.pages > 0

    def on_claim(self, tid: str, msg: TeacherTick) -> bool:
        """Another teacher's claim (True: it changed what the page shows)."""
        if tid == self.me or tid not in self.ids:
            return False
        old = self.claims.get(tid)
        if old is not None and msg.tick < old.tick:
            return False
        new = Claim.of(msg)
        self.claims[tid] = new
        return new != old

    def on_alive(self, tid: str, up: bool) -> None:
        (self.alive.add if up else self.alive.discard)(tid)
        if not up:
            self.claims.pop(tid, None)  # gone: it holds nothing, its takes are void

    def take(self, robot: str) -> None:
        self.takes[robot] = self.tick

    def release(self, robot: str) -> None:
        self.takes.pop(robot, None)

    def claim(self) -> TeacherTick:
        """This person's claim as the page puts it: present or not, and the robots taken."""
        return TeacherTick(tick=self.tick, teacher=self.me, present=self.present, takes=dict(self.takes))

    def view(self) -> TeamView:
        ranked = [t for t in self.ids if t == self.me or t in self.alive]
        claims = {t: c for t, c in self.claims.items() if t in ranked}
        claims[self.me] = Claim(self.me, self.tick, present=True, takes=tuple(sorted(self.takes.items())))
        return view_of(self.me, ranked, self.robots, self.rule, claims, -1)

    def snapshot(self, queue: list[dict]) -> dict:
        """The page's team part; each of ``queue``'s entries (the snapshot's, f(D)'s order) gets its owner,
        who holds it, and whether it is this person's to take (``mine``)."""
        v = self.view()
        owner = {r: v.owner(r) for r in self.robots}
        for q in queue:
            q["owner"], q["held_by"], q["mine"] = owner.get(q["robot"]), v.held.get(q["robot"]), v.may(q["robot"])
        here = set(v.teachers) if self.present else set(v.teachers) - {self.me}
        return {
            "me": self.me,
            "allocation": self.rule.name,
            "present": self.present,
            "teachers": [
                {
                    "id": t,
                    "kind": self.kinds.get(t, "human"),
                    "here": t in here,
                    "robots": [r for r in self.robots if owner[r] == t],
                    "holds": sorted(r for r, h in v.held.items() if h == t),
                }
                for t in self.ids
            ],
            "owner": owner,
            "held": dict(v.held),
            "takes": sorted(self.takes),
        }
