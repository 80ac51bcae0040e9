"""Ball sorting (two humanoids, explicit communication), the teacher's rules as pure functions.

Each robot has a station: a ramp bringing its own queue of balls, a left and a right bin, each for one
colour (by default station 1 sorts red | yellow, station 2 yellow | blue, so yellow is the colour both
can sort). Per robot, in this order:

1. what it told its teammate differs from what it sees (HaveBall != SentHaveBall): SendHaveBall;
2. no ball: Wait;
3. a ball it cannot sort: PassBallRamp (the teammate can; the config guarantees it);
4. a ball both can sort while the teammate's queue is empty (TeammateHaveBall = 0): PassBallRamp,
   but only at the feeder station (station 1 by default). The other station sorts every such ball it
   gets: were both to share, a yellow ball would go back and forth between two idle robots;
5. else sort it into its bin: SortBallLeft or SortBallRight.

The colour is read from the noisy BallColorR/G/B by the nearest prototype (red (1,0,0), yellow
(1,1,0), blue (0,0,1)); the world's sensor noise is small against the prototypes' distance, so a label
never flips with noise. An episode ends when no robot has a ball to come, on its ramp or in flight.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

PROTOTYPES: dict[str, tuple[float, float, float]] = {
    "red": (1.0, 0.0, 0.0),
    "yellow": (1.0, 1.0, 0.0),
    "blue": (0.0, 0.0, 1.0),
}
DEFAULT_BINS: tuple[tuple[str, str], ...] = (("red", "yellow"), ("yellow", "blue"))  # as sim/ball_world.py
FEATURES = ("HaveBall", "TeammateHaveBall", "BallColorR", "BallColorG", "BallColorB", "SentHaveBall")
ACTIONS = ("Wait", "SortBallLeft", "SortBallRight", "PassBallRamp", "SendHaveBall")


@dataclass(frozen=True)
class Ctx:
    stations: tuple[tuple[str, str, str], ...]  # (robot id, left colour, right colour), in robot order
    feeder: str  # the station that shares balls both can sort
    me: str | None = None  # for_robot: the robot these rules apply to

    def bins(self, rid: str) -> tuple[str, str]:
        for r, left, right in self.stations:
            if r == rid:
                return left, right
        raise KeyError(rid)

    def mate(self, rid: str) -> str:
        return next(r for r, _, _ in self.stations if r != rid)


def colour_of(r: float, g: float, b: float) -> str:
    """The nearest prototype colour."""
    return min(PROTOTYPES, key=lambda c: sum((x - y) ** 2 for x, y in zip((r, g, b), PROTOTYPES[c])))


def oracle(f: dict, ctx: Ctx) -> tuple[str, frozenset[str]]:
    have = f.get("HaveBall", 0.0) > 0.5
    if have != (f.get("SentHaveBall", 0.0) > 0.5):
        return "SendHaveBall", frozenset({"SendHaveBall"})
    if not have:
        return "Wait", frozenset({"Wait"})
    me = ctx.me or ctx.stations[0][0]
    left, right = ctx.bins(me)
    mate_left, mate_right = ctx.bins(ctx.mate(me))
    colour = colour_of(f.get("BallColorR", 0.0), f.get("BallColorG", 0.0), f.get("BallColorB", 0.0))
    if colour not in (left, right):
        best = "PassBallRamp"
    elif colour in (mate_left, mate_right) and f.get("TeammateHaveBall", 0.0) < 0.5 and me == ctx.feeder:
        best = "PassBallRamp"
    else:
        best = "SortBallLeft" if colour == left else "SortBallRight"
    return best, frozenset({best})


def episode_done(by_robot: dict[str, dict], ctx: Ctx) -> bool:
    """No robot has a ball still to come (scheduled or handed over), on its ramp, or in flight to its
    teammate: every ball of the episode is in a bin. Needs the worlds' facts (``"world"``)."""
    if not by_robot:
        return False
    for f in by_robot.values():
        w = f.get("world") or {}
        if not {"to_come", "on_ramp", "in_flight"} <= set(w):
            return False
        if w["to_come"] > 0 or w["on_ramp"] > 0 or w["in_flight"] > 0:
            return False
    return True


class BallSorting:
    name = "ball_sorting"
    uses_world_facts = True

    def context(self, cfg) -> Ctx:
        t = dict(cfg.task)
        stations = t.pop("stations", {})
        ids = cfg.robot_ids
        feeder = t.pop("feeder", ids[0] if ids else "")
        if t:
            raise ValueError(f"task: unknown keys {sorted(t)} for ball_sorting; known: ['feeder', 'stations']")
        if not isinstance(stations, dict) or set(stations) - set(ids):
            raise ValueError(f"task.stations: a table by robot id of {{left, right}}; robots are {ids}")
        out = []
        for i, rid in enumerate(ids):
            d = DEFAULT_BINS[i] if i < len(DEFAULT_BINS) else DEFAULT_BINS[-1]
            s = stations.get(rid, {})
            if set(s) - {"left", "right"}:
                raise ValueError(f"task.stations.{rid}: unknown keys {sorted(set(s) - {'left', 'right'})}")
            out.append((rid, s.get("left", d[0]), s.get("right", d[1])))
        return Ctx(stations=tuple(out), feeder=feeder)

    def for_robot(self, ctx: Ctx, rid: str) -> Ctx:
        return replace(ctx, me=rid)

    def check_config(self, cfg) -> None:
        ids = cfg.robot_ids
        if len(ids) != 2:
            raise ValueError(f"robots: ball_sorting is for two robots (two stations); got {len(ids)}")
        ctx = self.context(cfg)
        if ctx.feeder not in ids:
            raise ValueError(f"task.feeder = {ctx.feeder!r}: not one of the robots {ids}")
        for rid, left, right in ctx.stations:
            for c in (left, right):
                if c not in PROTOTYPES:
                    raise ValueError(f"task.stations.{rid}: bin colour {c!r}; choose from {sorted(PROTOTYPES)}")
            if left == right:
                raise ValueError(f"task.stations.{rid}: left and right bins are both {left!r}")
        sortable = {c for _, lb, rb in ctx.stations for c in (lb, rb)}
        if sortable != set(PROTOTYPES):
            raise ValueError(f"task.stations: no station sorts {sorted(set(PROTOTYPES) - sortable)}")
        for rid in ids:
            mine = cfg.for_robot(rid)
            missing = set(FEATURES) - set(mine.feature_names)
            if missing:
                raise ValueError(f"features: ball_sorting needs {sorted(missing)} (robot {rid!r})")
            missing = set(ACTIONS) - set(mine.actions)
            if missing:
                raise ValueError(f"actions: ball_sorting needs {sorted(missing)} (robot {rid!r})")

    oracle = staticmethod(oracle)
    episode_done = staticmethod(episode_done)
