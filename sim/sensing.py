"""Pure sensing and calculated-feature functions (no PyBullet): unit-tested on plain numbers."""

from __future__ import annotations

import math
from dataclasses import dataclass

FAR_MM = 4000.0  # the papers' defaults for a beacon out of view
FAR_RAD = 1.8


@dataclass(frozen=True)
class SensorSpec:
    half_fov: float = 0.8  # rad
    max_range_mm: float = 3800.0
    sigma_d_frac: float = 0.02  # distance noise, fraction of the distance
    sigma_d_mm: float = 10.0
    sigma_a: float = 0.02  # rad


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def relative(pose: tuple[float, float, float], target: tuple[float, float]) -> tuple[float, float]:
    """Distance (mm) and bearing (rad, + to the left) of ``target`` from ``pose`` = (x, y, yaw) in m."""
    x, y, yaw = pose
    dx, dy = target[0] - x, target[1] - y
    return 1000.0 * math.hypot(dx, dy), wrap(math.atan2(dy, dx) - yaw)


def in_view(d_mm: float, a: float, spec: SensorSpec) -> bool:
    return abs(a) <= spec.half_fov and d_mm <= spec.max_range_mm


def observe(d_mm: float, a: float, visible: bool, spec: SensorSpec, rng) -> tuple[float, float]:
    """Noisy (distance, angle), or the far defaults when not visible (occluded or out of view)."""
    if not visible:
        return FAR_MM, FAR_RAD
    d = d_mm + rng.normal(0.0, spec.sigma_d_mm + spec.sigma_d_frac * d_mm)
    a = a + rng.normal(0.0, spec.sigma_a)
    return float(min(max(d, 0.0), FAR_MM - 1.0)), float(min(max(a, -spec.half_fov), spec.half_fov))


def my_beacon(pose: tuple[float, float, float], beacons: list[tuple[float, float]], radius_m: float) -> int:
    """myBeaconID: 1-based id of the beacon within ``radius_m``, else -1."""
    best, best_d = -1, math.inf
    for i, b in enumerate(beacons):
        d = math.hypot(b[0] - pose[0], b[1] - pose[1])
        if d <= radius_m and d < best_d:
            best, best_d = i + 1, d
    return best


def joined_beacon(
    pose: tuple[float, float, float],
    beacons: list[tuple[float, float]],
    radius_m: float,
    mates: list[tuple[float, float, int]],
    touch_m: float,
    capacity: int,
) -> int:
    """myBeaconID with crowds: the beacon within ``radius_m``; else the beacon of a teammate (x, y, its
    myBeaconID) this robot touches (centres within ``touch_m``), if this robot is within a crowd's reach
    of that beacon (``radius_m`` + (capacity - 1) x ``touch_m``). A robot that comes up behind the robots
    already at its beacon, which stop on the rim of ``radius_m`` and are in its way, joins them there;
    the capacity rule then decides who stays. -1 if neither."""
    own = my_beacon(pose, beacons, radius_m)
    if own != -1:
        return own
    reach = radius_m + max(0, capacity - 1) * touch_m
    best, best_d = -1, math.inf
    for mx, my, mb in mates:
        if not 1 <= mb <= len(beacons) or math.hypot(mx - pose[0], my - pose[1]) > touch_m:
            continue
        bx, by = beacons[mb - 1]
        d = math.hypot(bx - pose[0], by - pose[1])
        if d <= reach and d < best_d:
            best, best_d = mb, d
    return best


def beacon_counts(teammate_beacons: list[int], n_beacons: int) -> list[int]:
    """b_nr: robots (teammates) at each beacon, from their published myBeaconID."""
    counts = [0] * n_beacons
    for b in teammate_beacons:
        if 1 <= b <= n_beacons:
            counts[b - 1] += 1
    return counts


def beacon_full(counts: list[int], capacity: int) -> list[int]:
    """The boolean 'beacon full' alternative to b_nr proposed in the paper."""
    return [1 if c >= capacity else 0 for c in counts]


def default_capacity(task: dict, n_robots: int) -> int:
    """Robots per beacon: the task's ``capacity``, else ceil(N / 3)."""
    return int(task.get("capacity", -(-n_robots // 3)))


def calculated(teammate_beacons: list[int], n_beacons: int, capacity: int) -> dict[str, float]:
    """Every calculated feature a robot offers, from its teammates' myBeaconID: B<b>_nr and B<b>_full."""
    counts = beacon_counts(teammate_beacons, n_beacons)
    full = beacon_full(counts, capacity)
    out: dict[str, float] = {}
    for b in range(n_beacons):
        out[f"B{b + 1}_nr"], out[f"B{b + 1}_full"] = float(counts[b]), float(full[b])
    return out


def start_poses(n: int, episode: int, seed: int, radius_m: float = 0.35) -> list[tuple[float, float, float]]:
    """Start poses near the centre, the same in every robot's process for a (seed, episode)."""
    import numpy as np

    rng = np.random.default_rng([seed, episode, n])
    out = []
    offset = rng.uniform(0, 2 * math.pi)
    ring = radius_m if n > 1 else 0.0
    per_ring = max(1, int(2 * math.pi * ring / 0.32)) if ring else 1
    for i in range(n):
        k, r = i % per_ring, ring * (1 + i // per_ring)
        th = offset + 2 * math.pi * k / min(n, per_ring)
        out.append((r * math.cos(th), r * math.sin(th), float(rng.uniform(-math.pi, math.pi))))
    return out
