"""What the clock has heard of each tick (``ClockInputs``, plain data; no Zenoh), and how often a tick
still waited for is announced again. Used by the clock process, fleet/lockstep/clock.py.
"""

from __future__ import annotations

from fleet.bus.keys import Keys
from fleet.bus.messages import PER_TICK, LciEvent, Pose
from fleet.bus.node import id_of

REANNOUNCE_S = 1.0  # a stalled tick is announced again this often (a peer that (re)joined after it went out)
REJOIN_REANNOUNCE_S = 0.2  # ... and this often while a peer whose token came back has not put its part of it
STALL_FACTOR = 3.0  # ... and never sooner than this many times the time a tick takes now (the median of the last)
REJOIN_S = 10.0  # how long after its token came back a peer counts as rejoining


class ClockInputs:
    """What the clock has heard, by tick (plain data; no Zenoh): the LCIs' events, the robots' poses and
    status facts, each teacher's done ticks, and who is gone."""

    def __init__(self, ids: list[str], keys: Keys, facts_needed: bool):
        self.ids, self.keys, self.facts_needed = ids, keys, facts_needed
        self.events: dict[int, dict[str, LciEvent]] = {}
        self.facts: dict[int, dict[str, dict]] = {}
        self.heard: dict[int, dict[str, Pose]] = {}  # tick -> robot -> pose (lockstep)
        self.latest: dict[str, Pose] = {}  # robot -> its latest pose (wall clock; a robot gone)
        self.teacher_done: dict[int, set[str]] = {}  # tick -> the teachers done with it
        self.gone: set[str] = set()  # LCIs whose liveliness token went
        self.robots_gone: set[str] = set()
        self.teachers_gone: set[str] = set()  # teachers whose liveliness token went
        self.back: dict[str, float] = {}  # "lci/<r>" | "robot/<r>" whose token came back -> when (monotonic s)

    def take(self, item, tick: int, now: float = 0.0) -> LciEvent | None:
        """Record one checked input while the clock is at ``tick`` (``now``: monotonic seconds, for the
        tokens that come back); returns an LCI event that came after its tick was decided (wall clock:
        still a record, no longer a verdict)."""
        msg = item.msg
        if item.tag in ("alive_lci", "alive_robot"):
            r, gone = id_of(item.key), (self.gone if item.tag == "alive_lci" else self.robots_gone)
            if msg and r in gone:
                self.back[f"{item.tag[6:]}/{r}"] = now
        if item.tag == "event" and msg.kind in PER_TICK:
            if msg.tick < tick:
                return msg
            self.events.setdefault(msg.tick, {})[msg.robot] = msg
        elif item.tag == "status":
            if msg.tick >= tick:
                self.facts.setdefault(msg.tick, {})[self.keys.robot_of(item.key)] = msg.world
        elif item.tag == "pose":
            r = self.keys.robot_of(item.key)
            if r in self.ids:
                if msg.tick >= tick:
                    self.heard.setdefault(msg.tick, {})[r] = msg
                if r not in self.latest or msg.tick >= self.latest[r].tick:
                    self.latest[r] = msg
        elif item.tag == "teacher":
            self.teacher_done.setdefault(msg.tick, set()).add(id_of(item.key))
        elif item.tag == "alive_lci":
            (self.gone.discard if msg else self.gone.add)(id_of(item.key))
        elif item.tag == "alive_robot":
            (self.robots_gone.discard if msg else self.robots_gone.add)(id_of(item.key))
        elif item.tag == "alive_teacher":
            (self.teachers_gone.discard if msg else self.teachers_gone.add)(id_of(item.key))
        return None

    def teachers_done(self, tick: int, teachers: list[str]) -> bool:
        """Every one of ``teachers`` (the simulated teachers) is done with ``tick``, or gone."""
        done = self.teacher_done.get(tick, set())
        return all(t in done or t in self.teachers_gone for t in teachers)

    def ready(self, tick: int) -> bool:
        """Lockstep: every live LCI's event of ``tick`` (and its robot's facts, if the task needs them)
        and every live robot's pose of ``tick`` are in."""
        got, live = self.events.get(tick, {}), set(self.ids) - self.gone
        return (
            live <= got.keys()
            and (not self.facts_needed or live <= self.facts.get(tick, {}).keys())
            and set(self.ids) - self.robots_gone <= self.heard.get(tick, {}).keys()
        )

    def reannounce_s(self, tick: int, now: float, typical_s: float = 0.0) -> float:
        """How often a tick still waited for is announced again: every ``REJOIN_REANNOUNCE_S`` while a
        peer whose token came back (a restarted LCI or robot, which may have subscribed after the tick
        went out) has not put its part of it, else every ``REANNOUNCE_S`` or ``STALL_FACTOR`` times
        ``typical_s`` (how long a tick takes now), whichever is longer. Every peer done with the tick
        puts its part again when it hears it, so in a big fleet whose ticks take seconds a fixed
        second would make each slow tick cost several: the slower the fleet, the more it re-sent."""
        waiting = set(self.missing(tick))
        for who, at in list(self.back.items()):
            if now - at > REJOIN_S:
                del self.back[who]
            elif who in waiting:
                return REJOIN_REANNOUNCE_S
        return max(REANNOUNCE_S, STALL_FACTOR * typical_s)

    def missing(self, tick: int) -> list[str]:
        got, posed = self.events.get(tick, {}), self.heard.get(tick, {})
        out = [f"lci/{r}" for r in self.ids if r not in self.gone and r not in got]
        out += [f"robot/{r}" for r in self.ids if r not in self.robots_gone and r not in posed]
        if self.facts_needed:
            out += [f"robot/{r} status" for r in self.ids if r not in self.gone and r not in self.facts.get(tick, {})]
        return out

    def poses_for(self, tick: int, lockstep: bool) -> dict[str, Pose]:
        """The poses tick ``tick`` relays: of tick-1 (lockstep) or the latest (wall). A robot the clock has
        no such pose from (gone, or restarting) is relayed at the last pose heard: a restarted robot
        comes back there, teammates keep its copy there and do not wait."""
        src = self.heard.get(tick - 1, {}) if lockstep else self.latest
        poses = {r: p for r, p in src.items() if r not in self.robots_gone}
        for r in self.ids:
            if r not in poses and r in self.latest:
                poses[r] = self.latest[r]
        for t in [t for t in self.heard if t < tick]:
            del self.heard[t]
        return poses

    def pop(self, tick: int) -> tuple[dict[str, LciEvent], dict[str, dict]]:
        """The events and facts of ``tick``, to judge it; older facts are dropped."""
        got, seen = self.events.pop(tick, {}), self.facts.pop(tick, {})
        for t in [t for t in self.facts if t < tick]:
            del self.facts[t]
        return got, seen
