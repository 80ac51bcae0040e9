"""Beacon homing (the scalability domain), the teacher's rules as pure functions.

Given a capacity m robots per beacon: search until a beacon with fewer than m robots (b_nr < m, or not
'full') is in view, go to it (the most centred one, if several), stop within r of it; if the count at the
beacon reached exceeds m, search for another. An episode ends when every robot occupies a beacon, capacity respected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FAR_MM = 4000.0


@dataclass(frozen=True)
class Ctx:
    n_robots: int
    capacity: int
    n_beacons: int = 3
    align_rad: float = 0.2  # |angle| above this: turn towards the beacon
    tolerance_rad: float = 0.1  # near the alignment boundary both answers are fine: a turn from align - this
    forward_tolerance_rad: float | None = None  # ... and Forward up to align + this (None: tolerance_rad)
    tie_rad: float = 0.15  # beacons this much less centred than the target are fine targets too
    # when asked, demonstrate the robot's own recommendation if the rules accept it (off by default:
    # measured in docs/results/issue2_teacher_labels.md; it makes a label depend on the policy's answer)
    follow_recommendation: bool = False


def _room(f: dict, b: int, ctx: Ctx) -> bool:
    if f"B{b}_nr" in f:
        return f[f"B{b}_nr"] < ctx.capacity
    if f"B{b}_full" in f:
        return f[f"B{b}_full"] < 0.5
    return True


def _visible(f: dict, b: int) -> bool:
    return f.get(f"B{b}_d", FAR_MM) < FAR_MM - 0.5


def _steer(angle: float, ctx: Ctx) -> tuple[str, set[str]]:
    side = "Left" if angle > 0 else "Right"
    best = side if abs(angle) > ctx.align_rad else "Forward"
    ok = {best}
    fwd = ctx.tolerance_rad if ctx.forward_tolerance_rad is None else ctx.forward_tolerance_rad
    if ctx.align_rad - ctx.tolerance_rad <= abs(angle) <= ctx.align_rad + fwd:
        ok |= {side, "Forward"}
    return best, ok


def oracle(f: dict, ctx: Ctx) -> tuple[str, frozenset[str]]:
    mine = int(round(f.get("myBeaconID", -1)))
    if mine >= 1 and _room(f, mine, ctx):
        return "Stop", frozenset({"Stop"})
    cands = [b for b in range(1, ctx.n_beacons + 1) if b != mine and _visible(f, b) and _room(f, b, ctx)]
    if not cands:
        return "Search", frozenset({"Search"})
    # the target: the most centred beacon in view (stable under noise, unlike the nearest one)
    target = min(cands, key=lambda b: (abs(f[f"B{b}_a"]), b))
    best, ok = _steer(f[f"B{target}_a"], ctx)
    for b in cands:
        if b != target and abs(f[f"B{b}_a"]) <= abs(f[f"B{target}_a"]) + ctx.tie_rad:
            ok |= _steer(f[f"B{b}_a"], ctx)[1]
    return best, frozenset(ok)


def demonstration(f: dict, ctx: Ctx, recommendation: str | None = None) -> str:
    """The action the teacher demonstrates when the robot asks: the robot's own recommendation if the rules
    accept it (near the alignment boundary, or with a second beacon about as centred as the target), else
    the best action. A person goes along with a fine suggestion rather than flipping between two fine
    answers, and labels that follow the policy where either answer is right give the classifier fewer
    conflicting points there (measured in docs/results/issue2_teacher_labels.md)."""
    best, ok = oracle(f, ctx)
    return recommendation if ctx.follow_recommendation and recommendation in ok else best


def episode_done(by_robot: dict[str, dict], ctx: Ctx) -> bool:
    """Every robot within r of a beacon and stopped there (it chose Stop this tick), capacity respected.
    ``by_robot[rid]`` holds the robot's features and, under "action", the action it chose."""
    counts: dict[int, int] = {}
    for f in by_robot.values():
        b = int(round(f.get("myBeaconID", -1)))
        if b < 1 or f.get("action") != "Stop":
            return False
        counts[b] = counts.get(b, 0) + 1
    return bool(by_robot) and all(c <= ctx.capacity for c in counts.values())


class BeaconHoming:
    name = "beacon_homing"
    needs = ("myBeaconID",)

    def context(self, cfg) -> Ctx:
        n = len(cfg.robot_ids)
        t = dict(cfg.task)
        cap = int(t.pop("capacity", math.ceil(n / 3)))
        known = set(Ctx.__dataclass_fields__) - {"n_robots", "capacity"}
        bad = set(t) - known
        if bad:
            raise ValueError(
                f"task: unknown keys {sorted(bad)} for beacon_homing; known: {sorted(known | {'capacity'})}"
            )
        return Ctx(n_robots=n, capacity=cap, **t)

    def check_config(self, cfg) -> None:
        names = set(cfg.feature_names)
        for need in self.needs:
            if need not in names:
                raise ValueError(f"features: beacon_homing needs the passive-shared feature {need!r}")
        ctx = self.context(cfg)
        for b in range(1, ctx.n_beacons + 1):
            for x in ("d", "a"):
                if f"B{b}_{x}" not in names:
                    raise ValueError(f"features: beacon_homing needs B{b}_{x}")
        if not any(f"B{b}_nr" in names or f"B{b}_full" in names for b in range(1, ctx.n_beacons + 1)):
            raise ValueError("features: beacon_homing needs B<b>_nr or B<b>_full (calculated)")
        missing = {"Forward", "Left", "Right", "Search", "Stop"} - set(cfg.actions)
        if missing:
            raise ValueError(f"actions: beacon_homing needs {sorted(missing)}")
        if ctx.capacity * ctx.n_beacons < ctx.n_robots:
            raise ValueError(
                f"task.capacity = {ctx.capacity}: {ctx.n_beacons} beacons cannot hold {ctx.n_robots} robots"
            )

    oracle = staticmethod(oracle)
    demonstration = staticmethod(demonstration)
    episode_done = staticmethod(episode_done)
