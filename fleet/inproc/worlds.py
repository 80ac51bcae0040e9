"""A whole fleet's worlds stepped in this one process, with the robot process's timing: at tick t each
world takes the objects handed to it at t-1, sees its teammates at their poses of t-1, runs the action
chosen at t-1 and senses with its teammates' passive-shared values of t-1, none at an episode's first
tick (``sim/robot_node.py`` does the same over Zenoh). Each robot keeps its own PyBullet world. Given
the simulated time, a staggered robot (``robots.stagger_s``) waits as the robot process does until it
joins: no physics, outside the arena for its teammates, its passive-shared features at their minimum,
objects handed to it kept.

Used where no teacher or Zenoh is wanted: ``flexmlfd evaluate`` (learned policies on fresh episodes)
and the domain conformance test (the task's own rules, acting alone, must finish an episode).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fleet.config import Config
from fleet.domains import domain_of, world_of
from fleet.domains.interface import Peers


@dataclass
class TickView:
    """What one tick gave: per robot its configured features (flat), and its world's facts."""

    features: dict[str, dict[str, float]] = field(default_factory=dict)
    facts: dict[str, dict[str, float]] = field(default_factory=dict)


class InProcessFleet:
    def __init__(self, cfg: Config, seed: int | None = None):
        self.cfg = cfg
        self.seed = cfg.fleet.seed if seed is None else seed
        if self.seed != cfg.fleet.seed:
            cfg = cfg.model_copy(update={"fleet": cfg.fleet.model_copy(update={"seed": self.seed})})
        self.ids = cfg.robot_ids
        kind = world_of(cfg)
        entries = cfg.robot_entries()
        self.platforms = {i: e.platform for i, e in enumerate(entries)}
        shared = [[f for f in domain_of(cfg).platform(e.platform).features if f.kind == "shared"] for e in entries]
        self.shared_names = [[f.name for f in fs] for fs in shared]
        self.absent = [{f.name: f.not_seen for f in fs} for fs in shared]
        self.starts = [cfg.start_time(rid) for rid in self.ids]
        self.joined = [s <= 0 for s in self.starts]
        self.order = {rid: cfg.for_robot(rid).feature_names for rid in self.ids}
        self.worlds = []
        try:
            for rid in self.ids:
                self.worlds.append(kind.make(cfg, rid))
        except Exception:
            self.close()
            raise
        self.rngs = [np.random.default_rng([self.seed, i, 7]) for i in range(len(self.ids))]
        self.poses: dict[int, tuple] = {}  # of the last tick
        self.shared: dict[int, dict[str, float]] = {}  # of the last tick
        self.in_flight: list[tuple[int, int, dict]] = []  # (sender, receiver, item) handed over last tick

    def close(self) -> None:
        for w in self.worlds:
            w.close()
        self.worlds = []

    def __enter__(self) -> InProcessFleet:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def tick(self, episode: int, reset: bool, actions: list[str | None], now: float | None = None) -> TickView:
        """One tick: ``reset`` starts ``episode``; else each world runs ``actions[i]`` (the last tick's).
        ``now``: the tick's simulated time, for staggered robots (None: every robot is in)."""
        was = list(self.joined)
        self.joined = [j or now is None or now + 1e-9 >= s for j, s in zip(self.joined, self.starts)]
        if reset:
            for w in self.worlds:
                w.reset(episode)
            self.in_flight = []
        else:
            arrivals = [a for a in self.in_flight if self.joined[a[1]]]
            self.in_flight = [a for a in self.in_flight if not self.joined[a[1]]]  # to a robot not in yet: kept
            for sender, to, item in sorted(arrivals, key=lambda a: a[0]):  # by sender, each in its order
                self.worlds[to].receive(sender, item)
            for i, w in enumerate(self.worlds):
                if not self.joined[i]:
                    continue  # not in the fleet yet: no physics
                if not was[i]:
                    w.place_self(episode)  # joins now, at its start pose of this episode
                w.set_teammates({j: p for j, p in self.poses.items() if j != i})
                w.step(actions[i])
                for j, item in w.take_handovers():
                    self.in_flight.append((i, j, item))
        out = TickView()
        sensed = []
        for i, w in enumerate(self.worlds):
            # an episode's first tick senses nothing teammates published: that was the episode that ended
            # (sim/robot_state.py, ``RobotState.peers``)
            peers = Peers(
                shared={} if reset else {j: v for j, v in self.shared.items() if j != i},
                poses={} if reset else {j: p for j, p in self.poses.items() if j != i},
                platforms={j: p for j, p in self.platforms.items() if j != i},
            )
            sensed.append(w.sense(self.rngs[i], peers))
        for i, (rid, w, values) in enumerate(zip(self.ids, self.worlds, sensed)):
            missing = [k for k in self.order[rid] if k not in values]
            if missing:
                raise ValueError(f"world {self.cfg.fleet.task!r} senses no {missing} for robot {rid}")
            if not self.joined[i]:  # what the robot process puts for a robot not in yet
                values = {**values, **{k: v for k, v in self.absent[i].items() if k in values}}
            out.features[rid] = {k: float(values[k]) for k in self.order[rid]}
            out.facts[rid] = dict(w.facts())
            self.shared[i] = {k: float(values[k]) for k in self.shared_names[i] if k in values}
            self.poses[i] = w.pose() if self.joined[i] else w.hidden_pose()
        return out


def run_rules(fleet: InProcessFleet, episode: int, max_ticks: int | None = None):
    """One episode with the task's own rules driving every robot (the teacher's best action each tick).
    Returns the number of ticks the episode took (None: not done within ``max_ticks``, by default the
    config's episode cap) and every (robot, features, best action, acceptable actions, world facts) seen."""
    from fleet.lockstep.episodes import Judge, robot_state

    cfg = fleet.cfg
    judge = Judge(cfg)
    task, ctx = judge.task, judge.ctx
    for_robot = getattr(task, "for_robot", None)
    ctxs = {r: (for_robot(ctx, r) if for_robot else ctx) for r in fleet.ids}
    max_ticks = max_ticks or int(round(cfg.clock.max_episode_s / cfg.clock.tick_s))
    seen = []
    actions: list[str | None] = [None] * len(fleet.ids)
    for t in range(max_ticks):
        view = fleet.tick(episode, t == 0, actions)
        by_robot = {}
        for i, rid in enumerate(fleet.ids):
            f = view.features[rid]
            best, ok = task.oracle(f, ctxs[rid])
            seen.append((rid, f, best, ok, view.facts[rid]))
            actions[i] = best
            by_robot[rid] = robot_state(f, best, view.facts[rid])
        if judge.done(None, by_robot):
            return t + 1, seen
    return None, seen
