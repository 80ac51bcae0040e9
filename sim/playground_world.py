"""The playground world (Chernova & Veloso's third flexMLfD domain) in PyBullet.

Two humanoid "teachers" (QRIO) each with a "class" of quadruped "students" (AIBO). During recess the
humanoids talk and the quadrupeds play in the play area; the bell rings at a time drawn per (seed,
episode); each humanoid walks to its open-space spot (the first humanoid west, the second east), calls
its class (explicit communication: its passive-shared CalledAIBOs), waits until its students are
around it and leads them to its side's exit.

One world class serves both platforms, branching on the robot's platform. Every body is simple: the
robot's own body is dynamic (a tall cylinder for a humanoid, a sphere for a quadruped) moved by a
velocity servo (forces and torques, contacts with walls and teammates: real physics); teammates are
kinematic copies at their poses of the previous tick, so bodies bump into each other. The high-level
primitives are scripted motions on that servo. The pure parts (parameters, bell time, classes, student
count, start poses, the wander, steering) are plain functions in ``sim.playground_parts``, unit-tested.
"""

from __future__ import annotations

import math

from fleet.domains.interface import Peers
from sim.bullet import pybullet  # imported with its banner kept off stdout

from . import bullet
from .playground_parts import (
    HUMANOID,
    QUADRUPED,
    PlaygroundParams,
    bell_time,
    face,
    go_to,
    in_disc,
    make_classes,
    num_students,
    quadruped_starts,
    wander_points,
)
from .sensing import in_view, observe, relative
from .servo import push


# ---------------------------------------------------------------------------- the world
class PlaygroundWorld:
    def __init__(
        self, params: PlaygroundParams, ids: list[str], platforms: list[str], me: int, seed: int, tick_s: float
    ):
        self.p = p = params
        self.ids, self.platforms, self.me, self.seed, self.tick_s = list(ids), list(platforms), me, seed, tick_s
        self.platform = platforms[me]
        if self.platform not in (HUMANOID, QUADRUPED):
            raise ValueError(f"playground: robot {ids[me]!r} platform {self.platform!r}: only humanoid and quadruped")
        self.classes = make_classes(self.ids, self.platforms, p.classes)
        self.humanoids = [i for i, pl in enumerate(platforms) if pl == HUMANOID]
        self.quadrupeds = [i for i, pl in enumerate(platforms) if pl == QUADRUPED]
        if self.platform == HUMANOID:
            self.rank = self.humanoids.index(me)  # 0: west, 1: east
            self.students = [self.ids.index(q) for q in self.classes[ids[me]]]
            self.other = next((h for h in self.humanoids if h != me), None)
        else:
            self.rank = self.quadrupeds.index(me)
            own = next(h for h, qs in self.classes.items() if ids[me] in qs)
            self.q1 = self.ids.index(own)
            self.q2 = next((h for h in self.humanoids if h != self.q1), None)
        self.substeps = max(1, round(tick_s * p.physics_hz))
        bc = self.bc = bullet.direct()
        bc.setGravity(0, 0, -9.81)
        bc.setTimeStep(tick_s / self.substeps)
        bc.setPhysicsEngineParameter(numSolverIterations=5)
        self._build_arena()
        self._build_robots()
        self.episode = 0
        self.t = 0.0  # simulated s since the episode's start
        self.bell_at = math.inf
        self.called = False
        self.led_out = False
        self.wp: list[tuple[float, float]] = []
        self.wp_i = 0

    def _build_arena(self) -> None:
        """The ground and the four walls around it."""
        bc, p = self.bc, self.p
        h = p.half_size
        ground = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[h + 1, h + 1, 0.05])
        self.ground = bc.createMultiBody(0, ground, basePosition=[0, 0, -0.05])
        wall = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[h + 0.1, 0.05, 0.3])
        for x, y, yaw in ((0, h + 0.05, 0), (0, -h - 0.05, 0), (h + 0.05, 0, math.pi / 2), (-h - 0.05, 0, math.pi / 2)):
            bc.createMultiBody(
                0, wall, basePosition=[x, y, 0.3], baseOrientation=bc.getQuaternionFromEuler([0, 0, yaw])
            )

    def _build_robots(self) -> None:
        """This robot's own body (dynamic) and its teammates' kinematic copies, parked out of the arena."""
        bc, p, me, platforms = self.bc, self.p, self.me, self.platforms
        self.hum_shape = bc.createCollisionShape(
            pybullet.GEOM_CYLINDER, radius=p.humanoid_radius, height=p.humanoid_height
        )
        self.quad_shape = bc.createCollisionShape(pybullet.GEOM_SPHERE, radius=p.quadruped_radius)
        if self.platform == HUMANOID:
            self.z, mass = p.humanoid_height / 2, p.humanoid_mass
            self.body = bc.createMultiBody(mass, self.hum_shape, basePosition=[0, 0, self.z])
            self.inertia_z = 0.5 * mass * p.humanoid_radius**2
        else:
            self.z, mass = p.quadruped_radius, p.quadruped_mass
            self.body = bc.createMultiBody(mass, self.quad_shape, basePosition=[0, 0, self.z])
            self.inertia_z = 0.4 * mass * p.quadruped_radius**2
        self.mass = mass
        bullet.frictionless(bc, self.body)
        self.mates: dict[int, int] = {}
        self.mate_z: dict[int, float] = {}
        self.mate_pose: dict[int, tuple[float, float, float]] = {}
        for j, pl in enumerate(platforms):
            if j != me:
                shape = self.hum_shape if pl == HUMANOID else self.quad_shape
                self.mate_z[j] = p.humanoid_height / 2 if pl == HUMANOID else p.quadruped_radius
                self.mates[j] = bc.createMultiBody(0, shape, basePosition=[10 + j, 10, -2])

    # ---------------------------------------------------------------- starts
    def start_poses(self, episode: int) -> dict[int, tuple[float, float, float]]:
        """Every robot's start pose of ``episode`` (index -> pose), the same in every world."""
        p = self.p
        out: dict[int, tuple[float, float, float]] = {}
        for k, j in enumerate(self.humanoids):
            x, y = p.talk_spots[k]
            other = p.talk_spots[1 - k] if len(self.humanoids) == 2 else (0.0, y)
            out[j] = (x, y, math.atan2(other[1] - y, other[0] - x))
        qs = quadruped_starts(len(self.quadrupeds), self.seed, episode, p.play_centre, p.play_radius)
        for j, pose in zip(self.quadrupeds, qs):
            out[j] = pose
        return out

    def _put(self, body: int, pose, z: float) -> None:
        x, y, yaw = pose
        self.bc.resetBasePositionAndOrientation(body, [x, y, z], self.bc.getQuaternionFromEuler([0, 0, yaw]))

    def reset(self, episode: int) -> None:
        self.episode = episode
        self.t = 0.0
        self.bell_at = bell_time(self.seed, episode, self.p.bell_window)
        self.called = False
        self.led_out = False
        self.wp_i = 0
        if self.platform == QUADRUPED:
            self.wp = wander_points(self.seed, episode, self.rank, self.p.play_centre, self.p.play_radius * 0.85)
        starts = self.start_poses(episode)
        self.place_self(episode)
        self.set_teammates({j: starts[j] for j in self.mates})

    def place_self(self, episode: int) -> None:
        self._put(self.body, self.start_poses(episode)[self.me], self.z)
        self.bc.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])

    def hidden_pose(self) -> tuple[float, float, float]:
        return float(10 + self.me), 10.0, 0.0

    def set_teammates(self, poses: dict[int, tuple[float, float, float]]) -> None:
        for j, pose in poses.items():
            if j in self.mates:
                self.mate_pose[j] = tuple(map(float, pose))
                self._put(self.mates[j], pose, self.mate_z[j])

    def hide_teammate(self, j: int) -> None:
        if j in self.mates:
            self.mate_pose.pop(j, None)
            self.bc.resetBasePositionAndOrientation(self.mates[j], [10 + j, 10, -2], [0, 0, 0, 1])

    def pose(self) -> tuple[float, float, float]:
        pos, orn = self.bc.getBasePositionAndOrientation(self.body)
        return float(pos[0]), float(pos[1]), float(self.bc.getEulerFromQuaternion(orn)[2])

    @property
    def radius(self) -> float:
        return self.p.humanoid_radius if self.platform == HUMANOID else self.p.quadruped_radius

    def close(self) -> None:
        self.bc.disconnect()

    # ---------------------------------------------------------------- primitives
    def command(self, action: str | None) -> tuple[float, float]:
        """(forward m/s, yaw rad/s) of the primitive now; executing CallAIBOs sets CalledAIBOs."""
        p, pose = self.p, self.pose()
        if self.platform == HUMANOID:
            if action == "Talk":
                if self.other is not None and self.other in self.mate_pose:
                    return face(pose, self.mate_pose[self.other][:2], p.humanoid_turn_rps)
                return 0.0, 0.0
            if action == "WalkToOpenSpace":
                return go_to(pose, p.open_spaces[self.rank], p.walk_mps, p.humanoid_turn_rps)
            if action == "LeadAIBOs":
                return go_to(pose, p.exits[self.rank], p.lead_mps, p.humanoid_turn_rps)
            if action == "CallAIBOs":
                self.called = True
            return 0.0, 0.0  # Wait, CallAIBOs, nothing (and the ball-sorting primitives: no balls here)
        if action == "Play":
            while self.wp and math.hypot(self.wp[self.wp_i][0] - pose[0], self.wp[self.wp_i][1] - pose[1]) < 0.15:
                self.wp_i = (self.wp_i + 1) % len(self.wp)
            return go_to(pose, self.wp[self.wp_i], p.play_mps, p.turn_rps)
        return {
            "Forward": (p.forward_mps, 0.0),
            "Left": (0.0, p.turn_rps),
            "Right": (0.0, -p.turn_rps),
            "Search": (0.0, p.search_rps),
        }.get(action, (0.0, 0.0))

    def step(self, action: str | None) -> None:
        v, w = self.command(action)
        bc, body, k, m = self.bc, self.body, self.p.servo_gain, self.mass
        upright = self.platform == HUMANOID
        for _ in range(self.substeps):
            pos, orn = bc.getBasePositionAndOrientation(body)
            lin, ang = bc.getBaseVelocity(body)
            roll, pitch, yaw = bc.getEulerFromQuaternion(orn)
            if upright and (abs(roll) > 1e-3 or abs(pitch) > 1e-3):
                # a humanoid keeps its balance: bumps push it but never topple it
                bc.resetBasePositionAndOrientation(
                    body, [pos[0], pos[1], self.z], bc.getQuaternionFromEuler([0, 0, yaw])
                )
                bc.resetBaseVelocity(body, [lin[0], lin[1], 0.0], [0.0, 0.0, ang[2]])
            push(bc, body, pos, yaw, lin, ang, v, w, m, self.inertia_z, k)
            bc.stepSimulation()
        self.t += self.tick_s

    # ---------------------------------------------------------------- sensing
    def visible(self, pose, targets: list[int]) -> list[bool]:
        """Quadruped: in the field of view and in line of sight (a ray from its camera to the humanoid's
        head hits that humanoid first)."""
        out = []
        froms, tos, want = [], [], []
        for j in targets:
            if j is None or j not in self.mate_pose:
                out.append(False)
                continue
            hx, hy, _ = self.mate_pose[j]
            d, a = relative(pose, (hx, hy))
            if not in_view(d, a, self.p.sensor):
                out.append(False)
                continue
            dm = d / 1000.0 or 1e-9
            ux, uy = (hx - pose[0]) / dm, (hy - pose[1]) / dm
            rim = self.p.quadruped_radius + 0.01
            froms.append([pose[0] + ux * rim, pose[1] + uy * rim, self.p.camera_height])
            tos.append([hx, hy, self.p.head_height])
            want.append((len(out), self.mates[j]))
            out.append(True)
        if froms:
            hits = self.bc.rayTestBatch(froms, tos)
            for (i, bid), hit in zip(want, hits):
                out[i] = hit[0] == bid
        return out

    def sense(self, rng, peers: Peers) -> dict[str, float]:
        p, pose = self.p, self.pose()
        if self.platform == HUMANOID:
            n = num_students(pose, self.students, peers.poses, p.follow_radius)
            in_open = in_disc(pose[:2], p.open_spaces[self.rank], p.open_space_radius)
            at_exit = in_disc(pose[:2], p.exits[self.rank], p.exit_radius)
            if at_exit and n >= len(self.students):
                self.led_out = True
            return {
                "Bell": float(self.t + 1e-9 >= self.bell_at),
                "InOpenSpace": float(in_open),
                "CalledAIBOs": float(self.called),
                "NumStudents": float(n),
            }
        out = {"RecvdQRIOCall": float(peers.shared.get(self.q1, {}).get("CalledAIBOs", 0.0) >= 0.5)}
        vis = self.visible(pose, [self.q1, self.q2])
        for name, j, v in (("Q1", self.q1, vis[0]), ("Q2", self.q2, vis[1])):
            d, a = relative(pose, self.mate_pose[j][:2]) if (j is not None and j in self.mate_pose) else (0.0, 0.0)
            out[f"{name}d"], out[f"{name}a"] = observe(d, a, v, p.sensor, rng)
        return out

    def take_handovers(self) -> list:
        return []  # nothing changes hands on the playground

    def receive(self, sender: int, item: dict) -> None:
        raise ValueError(f"playground: robot {sender} handed over {item!r}, but nothing changes hands here")

    def facts(self) -> dict[str, float]:
        return {"led_out": float(self.led_out)} if self.platform == HUMANOID else {}


class PlaygroundKind:
    """The playground world (``fleet.domains.interface.WorldKind``)."""

    name = "playground"

    def _params(self, cfg) -> PlaygroundParams:
        return PlaygroundParams.from_dict(cfg.world)

    def check(self, cfg) -> None:
        p = self._params(cfg)
        ents = cfg.robot_entries()
        ids, plats = [e.id for e in ents], [e.platform for e in ents]
        bad = [f"{r} ({pl})" for r, pl in zip(ids, plats) if pl not in (HUMANOID, QUADRUPED)]
        if bad:
            raise ValueError(f"robots: the playground has humanoids and quadrupeds only, not {bad}")
        hums = plats.count(HUMANOID)
        if hums < 1:
            raise ValueError("robots: the playground needs at least one humanoid")
        for k in ("talk_spots", "open_spaces", "exits"):
            if len(getattr(p, k)) < hums:
                raise ValueError(f"world.{k}: {hums} humanoids need {hums} entries")
        classes = make_classes(ids, plats, p.classes)
        empty = [h for h, qs in classes.items() if not qs]
        if empty and plats.count(QUADRUPED):
            raise ValueError(f"world.classes: humanoids {empty} have no students")
        lo, hi = p.bell_window
        if not 0 <= lo <= hi:
            raise ValueError(f"world.bell_window = {list(p.bell_window)}: need 0 <= lo <= hi")

    def make(self, cfg, rid: str) -> PlaygroundWorld:
        ents = cfg.robot_entries()
        return PlaygroundWorld(
            self._params(cfg),
            [e.id for e in ents],
            [e.platform for e in ents],
            cfg.index_of(rid),
            cfg.fleet.seed,
            cfg.clock.tick_s,
        )

    def arena(self, cfg) -> dict:
        p = self._params(cfg)
        hums = [e.id for e in cfg.robot_entries() if e.platform == HUMANOID]
        marks = [{"x": p.play_centre[0], "y": p.play_centre[1], "colour": "#3cb043", "label": "play area"}]
        for k, h in enumerate(hums):
            marks.append(
                {"x": p.open_spaces[k][0], "y": p.open_spaces[k][1], "colour": "#1f77b4", "label": f"{h} spot"}
            )
            marks.append({"x": p.exits[k][0], "y": p.exits[k][1], "colour": "#d62728", "label": f"{h} exit"})
        return {"half_size": p.half_size, "marks": marks}
