"""The playground's pure parts: its parameters (``PlaygroundParams``: spots, exits, bodies, speeds), the
bell's time, the classes, NumStudents, start poses, the quadrupeds' wander and the steering the
scripted primitives use. Plain functions of plain data, the same in every robot's world (seeded by
seed and episode), unit-tested without PyBullet; the world itself is ``sim.playground_world``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .sensing import SensorSpec, wrap

HUMANOID, QUADRUPED = "humanoid", "quadruped"


@dataclass(frozen=True)
class PlaygroundParams:
    half_size: float = 3.0  # the playground is a walled square of side 2 * half_size (m)
    # humanoids, in config order: where they talk, their open-space spot and their side's exit
    # (the talk spots are beyond the quadrupeds' camera range from the play area: playing students
    # do not see their teachers chatting across the playground, but do see them at the open spaces)
    talk_spots: tuple[tuple[float, float], ...] = ((-0.35, 2.5), (0.35, 2.5))
    open_spaces: tuple[tuple[float, float], ...] = ((-1.7, -0.3), (1.7, -0.3))
    exits: tuple[tuple[float, float], ...] = ((-2.5, -0.3), (2.5, -0.3))
    open_space_radius: float = 0.25  # InOpenSpace: within this of its spot (m)
    exit_radius: float = 0.15  # at its exit: within this (m)
    follow_radius: float = 0.9  # NumStudents: its class's quadrupeds within this (m, centre to centre)
    play_centre: tuple[float, float] = (0.0, -1.2)
    play_radius: float = 0.7  # the quadrupeds start and wander inside this disc
    bell_window: tuple[float, float] = (4.0, 8.0)  # simulated s after the episode's start
    classes: dict[str, list[str]] | None = None  # humanoid id -> its quadrupeds; default: in config order
    # bodies
    humanoid_radius: float = 0.2
    humanoid_height: float = 0.9
    humanoid_mass: float = 10.0
    head_height: float = 0.75  # what a quadruped's camera looks at
    quadruped_radius: float = 0.12
    quadruped_mass: float = 2.0
    camera_height: float = 0.2  # the quadruped's head camera
    # primitives' speeds
    walk_mps: float = 0.4  # WalkToOpenSpace
    lead_mps: float = 0.12  # LeadAIBOs: slower than a quadruped, so the class keeps up
    humanoid_turn_rps: float = 1.0
    forward_mps: float = 0.3  # quadruped Forward
    turn_rps: float = 0.6
    search_rps: float = 1.2
    play_mps: float = 0.2
    physics_hz: float = 40.0
    servo_gain: float = 12.0  # 1/s
    sensor: SensorSpec = field(default_factory=lambda: SensorSpec(max_range_mm=2800.0))  # the quadruped's camera

    @classmethod
    def from_dict(cls, d: dict) -> PlaygroundParams:
        d = dict(d)
        sens_keys = {f"sensor.{k}" for k in SensorSpec.__dataclass_fields__}
        unknown = set(d) - set(cls.__dataclass_fields__) - sens_keys - {"sensor"}
        if unknown:
            raise ValueError(f"world: unknown keys {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}")
        sens = {k.split(".", 1)[1]: d.pop(k) for k in list(d) if k.startswith("sensor.")}
        sens.update(d.pop("sensor", {}) or {})
        for k in ("talk_spots", "open_spaces", "exits"):
            if k in d:
                d[k] = tuple(tuple(map(float, p)) for p in d[k])
        for k in ("play_centre", "bell_window"):
            if k in d:
                d[k] = tuple(map(float, d[k]))
        if d.get("classes") is not None:
            d["classes"] = {str(h): [str(q) for q in qs] for h, qs in dict(d["classes"]).items()}
        return cls(**d, sensor=SensorSpec(**{"max_range_mm": 2800.0, **sens}))


def bell_time(seed: int, episode: int, window: tuple[float, float]) -> float:
    """When the bell rings in ``episode`` (simulated s from its start): the same in every world."""
    lo, hi = window
    return float(np.random.default_rng([seed, episode, 1701]).uniform(lo, hi))


def make_classes(
    ids: list[str], platforms: list[str], given: dict[str, list[str]] | None = None
) -> dict[str, list[str]]:
    """Humanoid id -> its class (quadruped ids). Default: the humanoids in config order take the
    quadrupeds in order, as evenly as they go. Raises ValueError for a class that is not a partition."""
    hums = [r for r, p in zip(ids, platforms) if p == HUMANOID]
    quads = [r for r, p in zip(ids, platforms) if p == QUADRUPED]
    if given is None:
        if not hums:
            return {}
        out: dict[str, list[str]] = {h: [] for h in hums}
        per = -(-len(quads) // len(hums))
        for i, q in enumerate(quads):
            out[hums[min(i // per, len(hums) - 1)]].append(q)
        return out
    if set(given) != set(hums):
        raise ValueError(f"world.classes: keys {sorted(given)} must be the humanoids {hums}")
    taken = [q for qs in given.values() for q in qs]
    if sorted(taken) != sorted(quads):
        raise ValueError(f"world.classes: every quadruped {quads} must be in exactly one class; got {taken}")
    return {h: list(given[h]) for h in hums}


def num_students(
    me: tuple[float, float, float], students: list[int], poses: dict[int, tuple[float, float, float]], radius_m: float
) -> int:
    """NumStudents: how many of the class (teammate indices) are within ``radius_m`` (by their poses)."""
    return sum(1 for j in students if j in poses and math.hypot(poses[j][0] - me[0], poses[j][1] - me[1]) <= radius_m)


def in_disc(p: tuple[float, float], centre: tuple[float, float], radius: float) -> bool:
    return math.hypot(p[0] - centre[0], p[1] - centre[1]) <= radius


def quadruped_starts(
    n: int, seed: int, episode: int, centre: tuple[float, float], radius: float, min_sep: float = 0.4
) -> list[tuple[float, float, float]]:
    """Start poses of ``n`` quadrupeds inside the play area, apart, the same in every world."""
    rng = np.random.default_rng([seed, episode, 4242])
    out: list[tuple[float, float, float]] = []
    for _ in range(n):
        for attempt in range(200):
            r, th = (radius * 0.8) * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
            x, y = centre[0] + r * math.cos(th), centre[1] + r * math.sin(th)
            if all(math.hypot(x - a, y - b) >= min_sep for a, b, _ in out) or attempt == 199:
                break
        out.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return out


def wander_points(
    seed: int, episode: int, me: int, centre: tuple[float, float], radius: float, n: int = 64
) -> list[tuple[float, float]]:
    """Play: the waypoints a quadruped wanders through (inside the play disc, so every leg stays in it)."""
    rng = np.random.default_rng([seed, episode, me, 5])
    out = []
    for _ in range(n):
        r, th = radius * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        out.append((centre[0] + r * math.cos(th), centre[1] + r * math.sin(th)))
    return out


def go_to(
    pose: tuple[float, float, float],
    target: tuple[float, float],
    speed: float,
    turn: float,
    arrive_m: float = 0.03,
    gain: float = 2.0,
) -> tuple[float, float]:
    """(forward m/s, yaw rad/s) that walks towards ``target``: turn to it, move when facing it, stop there."""
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    d = math.hypot(dx, dy)
    if d <= arrive_m:
        return 0.0, 0.0
    e = wrap(math.atan2(dy, dx) - pose[2])
    w = max(-turn, min(turn, gain * e))
    v = min(speed, 2.0 * d) * max(0.0, math.cos(e)) ** 2
    return v, w


def face(
    pose: tuple[float, float, float], target: tuple[float, float], turn: float, gain: float = 2.0
) -> tuple[float, float]:
    """Turn in place towards ``target``."""
    e = wrap(math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])
    return 0.0, max(-turn, min(turn, gain * e))
