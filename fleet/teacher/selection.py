"""Selection functions f(D): which pending demonstration request the teacher answers next.

Each takes the pending requests (plain tuples) and the selection state, and returns a robot id.
Deterministic for a seed (ties broken by request time, then robot order).

Each robot has at most one pending request, so "the request pending longest" is fifo. ``longest_wait``
is the fairness variant: the robot with the most waiting so far (its answered requests plus the one
pending now). ``settle_most`` is for a shared policy: the request with the most other pending requests
of the same policy within ``settle_radius`` of its state (range-scaled features, Euclidean), since one
demonstration there is likely to make those neighbours confident too. The teacher knows nothing of the
policy's model: it measures plain distances between the states the requests carry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Pending:
    robot: str
    request_id: int
    time: float  # when the request was made (simulated s)
    confidence: float | None
    order: int  # the robot's index in the fleet
    vector: tuple[float, ...] | None = None  # the request's state, scaled by the features' ranges
    policy: str | None = None  # the policy the robot learns (a demonstration only helps its own policy)
    nn_distance: float | None = None  # d_NN of the request's state, as its policy answered (novelty)


@dataclass
class SelectionState:
    rng: object  # numpy Generator
    last: str | None = None
    robots: list[str] = field(default_factory=list)
    now: float = 0.0  # simulated time of the choice
    waited: dict[str, float] = field(default_factory=dict)  # per robot, waiting of its answered requests
    radius: float = 0.1  # settle_most: neighbouring states


def fifo(d: list[Pending], s: SelectionState) -> str:
    return min(d, key=lambda p: (p.time, p.order)).robot


def random_(d: list[Pending], s: SelectionState) -> str:
    d = sorted(d, key=lambda p: p.order)
    return d[int(s.rng.integers(len(d)))].robot


def round_robin(d: list[Pending], s: SelectionState) -> str:
    d = sorted(d, key=lambda p: p.order)
    if s.last is None or s.last not in s.robots:
        return d[0].robot
    last = s.robots.index(s.last)
    return min(d, key=lambda p: ((p.order - last - 1) % len(s.robots), p.order)).robot


def lowest_confidence(d: list[Pending], s: SelectionState) -> str:
    return min(d, key=lambda p: (p.confidence if p.confidence is not None else 0.0, p.time, p.order)).robot


def longest_wait(d: list[Pending], s: SelectionState) -> str:
    return min(d, key=lambda p: (-(s.waited.get(p.robot, 0.0) + s.now - p.time), p.time, p.order)).robot


def scale(vector: list[float], ranges: list[tuple[float, float]]) -> tuple[float, ...] | None:
    """A state vector scaled by the features' ranges (None if they do not fit)."""
    if not ranges or len(ranges) != len(vector):
        return None
    return tuple((x - lo) / (hi - lo) for x, (lo, hi) in zip(vector, ranges))


def distance(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def settles(p: Pending, d: list[Pending], radius: float) -> int:
    """How many other pending requests of p's policy have a state within ``radius`` of p's."""
    if p.vector is None:
        return 0
    return sum(
        1
        for q in d
        if q is not p and q.policy == p.policy and q.vector is not None and distance(p.vector, q.vector) <= radius
    )


def settle_most(d: list[Pending], s: SelectionState) -> str:
    return min(d, key=lambda p: (-settles(p, d, s.radius), p.time, p.order)).robot


SELECTIONS: dict[str, Callable[[list[Pending], SelectionState], str]] = {
    "fifo": fifo,
    "random": random_,
    "round_robin": round_robin,
    "lowest_confidence": lowest_confidence,
    "longest_wait": longest_wait,
    "settle_most": settle_most,
}


def get_selection(name: str):
    try:
        return SELECTIONS[name]
    except KeyError:
        raise ValueError(f"teacher.selection = {name!r}: choose from {sorted(SELECTIONS)}") from None
