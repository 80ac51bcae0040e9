"""The beacon homing world in PyBullet: walls, 3 coloured beacons, one dynamic robot body moved by a
velocity servo (forces, contacts, friction: real physics), teammates as kinematic bodies at their
last published poses. One ``BulletClient`` in DIRECT mode per world, never the global module."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from fleet.domains.interface import Peers
from sim.bullet import pybullet  # imported with its banner kept off stdout

from . import bullet
from .sensing import (
    SensorSpec,
    calculated,
    default_capacity,
    in_view,
    joined_beacon,
    my_beacon,
    observe,
    relative,
    start_poses,
)
from .servo import push

COLOURS = [(1, 0, 0, 1), (0, 0.8, 0, 1), (0, 0.3, 1, 1)]


@dataclass(frozen=True)
class WorldParams:
    half_size: float = 1.9  # arena is a square of side 2*half_size (m)
    beacons: tuple[tuple[float, float], ...] = ((0.0, 1.7), (-1.6, -0.9), (1.6, -0.9))
    beacon_height: float = 0.5  # the coloured marker is at the top, above the robots
    camera_height: float = 0.2
    beacon_radius: float = 0.1
    robot_radius: float = 0.12
    robot_mass: float = 2.0
    at_beacon_m: float | None = None  # r: within this of a beacon, myBeaconID is that beacon;
    # default 0.35 + 0.25 m for capacity m, so m robots fit around a beacon
    forward_mps: float = 0.35
    turn_rps: float = 0.6
    search_rps: float = 1.2
    physics_hz: float = 40.0
    servo_gain: float = 12.0  # 1/s
    join_crowd: bool = True  # a robot touching a teammate at a beacon, close enough to it, is at it too
    lateral_gain: float = 1.0  # 1/s, across the heading: soft, so a robot slides around a teammate it runs into
    # rather than pushing against it head-on for the rest of the episode (servo_gain here: the old behaviour)
    sensor: SensorSpec = field(default_factory=SensorSpec)

    @classmethod
    def from_dict(cls, d: dict) -> WorldParams:
        d = dict(d)
        unknown = set(d) - set(cls.__dataclass_fields__) - {f"sensor.{k}" for k in SensorSpec.__dataclass_fields__}
        sens = {k.split(".", 1)[1]: d.pop(k) for k in list(d) if k.startswith("sensor.")}
        if unknown:
            raise ValueError(f"world: unknown keys {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}")
        if "beacons" in d:
            d["beacons"] = tuple(tuple(map(float, b)) for b in d["beacons"])
        return cls(**d, sensor=SensorSpec(**sens))


# velocity commands (forward m/s, yaw rad/s) of each primitive
def command(action: str | None, p: WorldParams) -> tuple[float, float]:
    return {
        "Forward": (p.forward_mps, 0.0),
        "Left": (0.0, p.turn_rps),
        "Right": (0.0, -p.turn_rps),
        "Search": (0.0, p.search_rps),
        "Stop": (0.0, 0.0),
        None: (0.0, 0.0),
    }[action]


class BeaconWorld:
    def __init__(self, params: WorldParams, n_robots: int, me: int, seed: int, tick_s: float, capacity: int = 1):
        if params.at_beacon_m is None:
            params = replace(params, at_beacon_m=0.35 + 0.25 * capacity)
        self.p = params
        self.capacity = capacity
        self.n = n_robots
        self.me = me
        self.seed = seed
        self.substeps = max(1, round(tick_s * params.physics_hz))
        self.bc = bullet.direct()
        bc = self.bc
        bc.setGravity(0, 0, -9.81)
        bc.setTimeStep(tick_s / self.substeps)
        bc.setPhysicsEngineParameter(numSolverIterations=5)
        ground = bc.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=[params.half_size + 1, params.half_size + 1, 0.05]
        )
        self.ground = bc.createMultiBody(0, ground, basePosition=[0, 0, -0.05])
        h = params.half_size
        wall_box = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[h + 0.1, 0.05, 0.15])
        self.walls = []
        for x, y, yaw in ((0, h + 0.05, 0), (0, -h - 0.05, 0), (h + 0.05, 0, math.pi / 2), (-h - 0.05, 0, math.pi / 2)):
            self.walls.append(
                bc.createMultiBody(
                    0, wall_box, basePosition=[x, y, 0.15], baseOrientation=bc.getQuaternionFromEuler([0, 0, yaw])
                )
            )
        self.beacon_ids = []
        for i, (x, y) in enumerate(params.beacons):
            hb = params.beacon_height
            col = bc.createCollisionShape(pybullet.GEOM_CYLINDER, radius=params.beacon_radius, height=hb)
            vis = bc.createVisualShape(
                pybullet.GEOM_CYLINDER, radius=params.beacon_radius, length=hb, rgbaColor=COLOURS[i % len(COLOURS)]
            )
            self.beacon_ids.append(bc.createMultiBody(0, col, vis, basePosition=[x, y, hb / 2]))
        # a sphere: the cheapest and steadiest contact; friction 0 and the yaw servo keep it from rolling
        body = bc.createCollisionShape(pybullet.GEOM_SPHERE, radius=params.robot_radius)
        self.z = params.robot_radius
        self.body = bc.createMultiBody(params.robot_mass, body, basePosition=[0, 0, self.z])
        bullet.frictionless(bc, self.body)
        self.inertia_z = 0.4 * params.robot_mass * params.robot_radius**2
        self.mates: dict[int, int] = {}
        for j in range(n_robots):
            if j != me:
                self.mates[j] = bc.createMultiBody(0, body, basePosition=[10 + j, 10, -1])
        self.steps = 0

    def close(self) -> None:
        self.bc.disconnect()

    # ---------------------------------------------------------------- the World interface
    @property
    def radius(self) -> float:
        return self.p.robot_radius

    def sense(self, rng, peers: Peers) -> dict[str, float]:
        """Every feature the wheeled platform offers: B<b>_d/_a, myBeaconID, B<b>_nr, B<b>_full."""
        values, beacon = self.sense_private(rng)
        if beacon == -1 and self.p.join_crowd:
            pose = self.pose()
            crowd = [
                (p[0], p[1], int(peers.shared[j].get("myBeaconID", -1)))
                for j, p in peers.poses.items()
                if j in peers.shared
            ]
            beacon = joined_beacon(
                pose, list(self.p.beacons), self.p.at_beacon_m, crowd, 2 * self.p.robot_radius + 0.04, self.capacity
            )
        mates = [int(sh.get("myBeaconID", -1)) for sh in peers.shared.values()]
        return {**values, "myBeaconID": float(beacon), **calculated(mates, len(self.p.beacons), self.capacity)}

    def take_handovers(self) -> list:
        return []  # nothing changes hands in beacon homing

    def receive(self, sender: int, item: dict) -> None:
        raise ValueError(f"beacon homing: robot {sender} handed over {item!r}, but nothing changes hands here")

    def facts(self) -> dict[str, float]:
        return {}

    # ---------------------------------------------------------------- poses
    def reset(self, episode: int) -> None:
        starts = start_poses(self.n, episode, self.seed)
        x, y, yaw = starts[self.me]
        self.bc.resetBasePositionAndOrientation(self.body, [x, y, self.z], self.bc.getQuaternionFromEuler([0, 0, yaw]))
        self.bc.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        self.set_teammates({j: starts[j] for j in self.mates})

    def place_self(self, episode: int) -> None:
        """Put this robot at its start pose of ``episode`` (a staggered robot joining mid-episode)."""
        x, y, yaw = start_poses(self.n, episode, self.seed)[self.me]
        self.bc.resetBasePositionAndOrientation(self.body, [x, y, self.z], self.bc.getQuaternionFromEuler([0, 0, yaw]))
        self.bc.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])

    def resume(self, episode: int, pose: tuple[float, float, float]) -> None:
        """A restarted robot process: ``episode`` as it was, this robot at ``pose`` (its last published
        one), at rest. The pose is the whole of a beacon-homing robot's state."""
        self.reset(episode)
        x, y, yaw = pose
        self.bc.resetBasePositionAndOrientation(self.body, [x, y, self.z], self.bc.getQuaternionFromEuler([0, 0, yaw]))

    def hidden_pose(self) -> tuple[float, float, float]:
        """Where teammates keep this robot before it joins: outside the arena, as hide_teammate does."""
        return float(10 + self.me), 10.0, 0.0

    def set_teammates(self, poses: dict[int, tuple[float, float, float]]) -> None:
        for j, (x, y, yaw) in poses.items():
            body = self.mates.get(j)
            if body is not None:
                self.bc.resetBasePositionAndOrientation(
                    body, [x, y, self.z], self.bc.getQuaternionFromEuler([0, 0, yaw])
                )

    def hide_teammate(self, j: int) -> None:
        if j in self.mates:
            self.bc.resetBasePositionAndOrientation(self.mates[j], [10 + j, 10, -1], [0, 0, 0, 1])

    def pose(self) -> tuple[float, float, float]:
        pos, orn = self.bc.getBasePositionAndOrientation(self.body)
        return float(pos[0]), float(pos[1]), float(self.bc.getEulerFromQuaternion(orn)[2])

    # ---------------------------------------------------------------- physics
    def step(self, action: str | None) -> None:
        v, w = command(action, self.p)
        bc, body, k, m = self.bc, self.body, self.p.servo_gain, self.p.robot_mass
        for _ in range(self.substeps):
            pos, orn = bc.getBasePositionAndOrientation(body)
            lin, ang = bc.getBaseVelocity(body)
            yaw = bc.getEulerFromQuaternion(orn)[2]
            push(bc, body, pos, yaw, lin, ang, v, w, m, self.inertia_z, k, self.p.lateral_gain)
            bc.stepSimulation()
        self.steps += self.substeps

    # ---------------------------------------------------------------- sensing
    def line_of_sight(self, pose, targets: list[tuple[float, float]]) -> list[bool]:
        """Ray from the camera (on the robot's rim) to each beacon's marker near its top: visible if the
        beacon is the first thing hit. Teammates close in front hide a beacon; walls always do."""
        x, y, _ = pose
        froms, tos = [], []
        for bx, by in targets:
            d = math.hypot(bx - x, by - y) or 1e-9
            ux, uy = (bx - x) / d, (by - y) / d
            rim = self.p.robot_radius + 0.01
            froms.append([x + ux * rim, y + uy * rim, self.p.camera_height])
            tos.append([bx, by, self.p.beacon_height - 0.05])
        hits = self.bc.rayTestBatch(froms, tos)
        return [h[0] == bid for h, bid in zip(hits, self.beacon_ids)]

    def sense_private(self, rng) -> tuple[dict[str, float], int]:
        """Private features (noisy) and myBeaconID."""
        pose = self.pose()
        rel = [relative(pose, b) for b in self.p.beacons]
        cand = [in_view(d, a, self.p.sensor) for d, a in rel]
        los = self.line_of_sight(pose, list(self.p.beacons)) if any(cand) else [False] * len(rel)
        out: dict[str, float] = {}
        for i, ((d, a), c, seen) in enumerate(zip(rel, cand, los)):
            od, oa = observe(d, a, c and seen, self.p.sensor, rng)
            out[f"B{i + 1}_d"], out[f"B{i + 1}_a"] = od, oa
        return out, my_beacon(pose, list(self.p.beacons), self.p.at_beacon_m)


class BeaconKind:
    """The beacon homing world (``fleet.domains.interface.WorldKind``)."""

    name = "beacon_homing"

    def check(self, cfg) -> None:
        p = WorldParams.from_dict(cfg.world)
        if not p.beacons:
            raise ValueError("world.beacons: at least one beacon is needed")

    def make(self, cfg, rid: str) -> BeaconWorld:
        n = len(cfg.robot_ids)
        return BeaconWorld(
            WorldParams.from_dict(cfg.world),
            n,
            cfg.index_of(rid),
            cfg.fleet.seed,
            cfg.clock.tick_s,
            default_capacity(cfg.task, n),
        )

    def arena(self, cfg) -> dict:
        p = WorldParams.from_dict(cfg.world)
        return {
            "half_size": p.half_size,
            "marks": [
                {
                    "x": x,
                    "y": y,
                    "label": f"B{i + 1}",
                    "colour": "#" + "".join(f"{int(255 * c):02x}" for c in COLOURS[i % 3][:3]),
                }
                for i, (x, y) in enumerate(p.beacons)
            ],
        }
