"""Selection functions f(D): which pending demonstration request the teacher answers next.

Each takes the pending requests (plain tuples) and the selection state, and returns a robot id.
Deterministic for a seed (ties broken by robot order).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional


@dataclass(frozen=True)
class Pending:
    robot: str
    request_id: int
    time: float  # when the request was made (simulated s)
    confidence: Optional[float]
    order: int  # the robot's index in the fleet


@dataclass
class SelectionState:
    rng: object  # numpy Generator
    last: Optional[str] = None
    robots: list[str] = field(default_factory=list)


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


SELECTIONS: dict[str, Callable[[list[Pending], SelectionState], str]] = {
    "fifo": fifo,
    "random": random_,
    "round_robin": round_robin,
    "lowest_confidence": lowest_confidence,
}


def get_selection(name: str):
    try:
        return SELECTIONS[name]
    except KeyError:
        raise ValueError(f"teacher.selection = {name!r}: choose from {sorted(SELECTIONS)}") from None
