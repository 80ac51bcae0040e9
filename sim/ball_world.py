"""The ball sorting world in PyBullet: one station per robot process. A sloped static ramp (with side
rails and a stop at its foot), coloured sphere balls that appear at the top of the ramp and roll down
by real physics, and two bins beside the station. The robot's primitives are scripted: a sort moves the
front ball (the one resting against the stop, at the pick-up spot) above the bin and lets it drop; a
pass removes the front ball from this world and hands it to the teammate's world (a Zenoh ``Handover``),
where it appears at the top of that station's ramp. ``SendHaveBall`` sets the passive-shared
``SentHaveBall`` to what the robot sees (``HaveBall``); the teammate's ``TeammateHaveBall`` is computed
from it. One ``BulletClient`` in DIRECT mode per world.

Pure parts (the arrival schedule, the bin labels, the colour reading) are plain functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleet.domains.interface import Peers
from sim.bullet import pybullet  # imported with its banner kept off stdout

from . import bullet

COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (1.0, 0.0, 0.0),
    "yellow": (1.0, 1.0, 0.0),
    "blue": (0.0, 0.0, 1.0),
}
# the bins of each station, by the station's index in the robot list; overridden by [task].stations
# (the same table the teacher's rules read, fleet/tasks/ball_sorting.py)
DEFAULT_BINS: tuple[tuple[str, str], ...] = (("red", "yellow"), ("yellow", "blue"))
DEFAULT_BALLS: tuple[tuple[int, int], ...] = ((4, 6), (1, 3))


@dataclass(frozen=True)
class BallParams:
    ball_radius: float = 0.03  # m
    ball_mass: float = 0.05  # kg
    ramp_length: float = 0.8  # m, along the slope
    ramp_slope_deg: float = 12.0
    ramp_width: float = 0.08  # between the rails
    table_height: float = 0.4  # of the pick-up spot's surface
    physics_hz: float = 120.0
    colour_sigma: float = 0.05  # noise of BallColorR/G/B
    arrive_window_s: float = 20.0  # scheduled balls arrive in [0, this) of an episode
    balls: tuple[tuple[int, int], ...] = DEFAULT_BALLS  # per station: [min, max] balls in an episode
    pick_tol: float = 0.012  # m: a ball this close to the pick-up spot (and slow) is held
    pick_speed: float = 0.1  # m/s

    @classmethod
    def from_dict(cls, d: dict) -> BallParams:
        d = dict(d)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"world: unknown keys {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}")
        if "balls" in d:
            d["balls"] = tuple((int(a), int(b)) for a, b in d["balls"])
        p = cls(**d)
        for i, (a, b) in enumerate(p.balls):
            if not 0 <= a <= b:
                raise ValueError(f"world.balls[{i}] = {[a, b]}: need 0 <= min <= max")
        if not 0 < p.ramp_slope_deg < 60:
            raise ValueError(f"world.ramp_slope_deg = {p.ramp_slope_deg}: need 0 < slope < 60")
        return p


# ------------------------------------------------------------------ pure functions
def bins_of(task: dict, ids: list[str]) -> dict[str, tuple[str, str]]:
    """(left, right) bin colours per robot id, from ``[task].stations`` = {rid = {left, right}} or the
    defaults by station index (station 1: red | yellow, station 2: yellow | blue)."""
    st = (task or {}).get("stations", {})
    out = {}
    for i, rid in enumerate(ids):
        d = DEFAULT_BINS[i] if i < len(DEFAULT_BINS) else DEFAULT_BINS[-1]
        s = st.get(rid, {})
        out[rid] = (s.get("left", d[0]), s.get("right", d[1]))
    return out


def schedule(
    seed: int, episode: int, station: int, n_range: tuple[int, int], window_s: float
) -> list[tuple[float, str]]:
    """The balls arriving at ``station`` in ``episode``: [(time s from the episode's start, colour)], by time."""
    rng = np.random.default_rng([seed, episode, station, 31])
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    times = np.sort(rng.uniform(0.0, window_s, n))
    names = sorted(COLOURS)
    cols = rng.integers(0, len(names), n)
    return [(round(float(t), 3), names[int(c)]) for t, c in zip(times, cols)]


def read_colour(colour: str | None, sigma: float, rng) -> tuple[float, float, float]:
    """Noisy RGB of the front ball (black when there is none), clipped to [0, 1]."""
    base = np.array(COLOURS[colour] if colour else (0.0, 0.0, 0.0))
    noisy = np.clip(base + rng.normal(0.0, sigma, 3), 0.0, 1.0)
    return float(noisy[0]), float(noisy[1]), float(noisy[2])


# ------------------------------------------------------------------ the world
@dataclass
class Ball:
    body: int
    colour: str


class BallWorld:
    def __init__(
        self,
        params: BallParams,
        n_robots: int,
        me: int,
        seed: int,
        tick_s: float,
        bins: tuple[str, str],
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ):
        self.p = params
        self.n, self.me, self.seed, self.tick_s = n_robots, me, seed, tick_s
        self.bins = bins  # (left colour, right colour)
        self.station_pose = pose
        self.substeps = max(1, round(tick_s * params.physics_hz))
        self.bc = bc = bullet.direct()
        bc.setGravity(0, 0, -9.81)
        bc.setTimeStep(tick_s / self.substeps)
        bc.setPhysicsEngineParameter(numSolverIterations=10)
        self._build_ramp()
        self._build_bins()
        r = params.ball_radius
        self.ball_shape = bc.createCollisionShape(pybullet.GEOM_SPHERE, radius=r)
        self.visuals = {
            c: bc.createVisualShape(pybullet.GEOM_SPHERE, radius=r, rgbaColor=[*rgb, 1]) for c, rgb in COLOURS.items()
        }
        self.balls: list[Ball] = []  # on the ramp
        self.binned: list[Ball] = []  # sorted this episode (bodies lying in the bins)
        self.to_come: list[tuple[float, str]] = []  # scheduled, not yet on the ramp
        self.received: list[str] = []  # handed over by the teammate, not yet on the ramp
        self.outbox: list[tuple[int, dict]] = []
        self.in_flight = 0
        self.sent = 0.0  # SentHaveBall
        self.time = 0.0  # since the episode's start
        self.sorted_right = self.sorted_wrong = self.passed = self.got = self.lost = 0
        self.steps = 0

    def _build_ramp(self) -> None:
        """The ground, the ramp with its side rails and the stop at its foot; where a ball is picked up
        and where a new one enters."""
        bc, params = self.bc, self.p
        r = params.ball_radius
        th = math.radians(params.ramp_slope_deg)
        self.u = np.array([math.cos(th), 0.0, -math.sin(th)])  # down the slope
        self.nrm = np.array([math.sin(th), 0.0, math.cos(th)])  # the surface's normal
        s0 = np.array([0.0, 0.0, params.table_height])  # on the surface, below the pick-up spot
        orn = bc.getQuaternionFromEuler([0, th, 0])
        L, w, t = params.ramp_length, params.ramp_width, 0.02
        ground = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[3, 3, 0.05])
        self.ground = bc.createMultiBody(0, ground, basePosition=[0, 0, -0.05])
        ramp = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[L / 2, w / 2 + 0.02, t / 2])
        self.ramp = bc.createMultiBody(
            0, ramp, basePosition=list(s0 + self.u * (-L / 2 + 0.01) - self.nrm * t / 2), baseOrientation=orn
        )
        rail = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[L / 2, 0.005, 0.02])
        self.rails = [
            bc.createMultiBody(
                0,
                rail,
                basePosition=list(
                    s0 + self.u * (-L / 2 + 0.01) + self.nrm * 0.02 + np.array([0, side * (w / 2 + 0.005), 0])
                ),
                baseOrientation=orn,
            )
            for side in (-1, 1)
        ]
        stop = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.01, w / 2 + 0.02, 0.03])
        self.stop = bc.createMultiBody(
            0, stop, basePosition=list(s0 + self.u * (r + 0.01) + self.nrm * 0.03), baseOrientation=orn
        )
        self.pick = s0 + self.nrm * r  # a ball resting against the stop has its centre here
        self.top = s0 + self.u * (-L + r + 0.02) + self.nrm * (r + 0.002)

    def _build_bins(self) -> None:
        bc = self.bc
        # bins: a floor plate with four low walls each, left (+y) and right (-y) of the ramp's foot
        self.bin_xy = {"left": (0.25, 0.3), "right": (0.25, -0.3)}
        plate = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.1, 0.1, 0.005])
        wall_x = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.1, 0.005, 0.04])
        wall_y = bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.005, 0.1, 0.04])
        self.bin_bodies = []
        for bx, by in self.bin_xy.values():
            self.bin_bodies.append(bc.createMultiBody(0, plate, basePosition=[bx, by, 0.005]))
            for dx, dy, shp in ((0, 0.1, wall_x), (0, -0.1, wall_x), (0.1, 0, wall_y), (-0.1, 0, wall_y)):
                self.bin_bodies.append(bc.createMultiBody(0, shp, basePosition=[bx + dx, by + dy, 0.04]))

    def close(self) -> None:
        self.bc.disconnect()

    @property
    def radius(self) -> float:
        return 0.15

    # ---------------------------------------------------------------- episodes and poses
    def reset(self, episode: int) -> None:
        for b in self.balls + self.binned:
            self.bc.removeBody(b.body)
        self.balls, self.binned, self.received, self.outbox = [], [], [], []
        n_range = self.p.balls[self.me] if self.me < len(self.p.balls) else self.p.balls[-1]
        self.to_come = schedule(self.seed, episode, self.me, n_range, self.p.arrive_window_s)
        self.in_flight = 0
        self.sent = 0.0
        self.time = 0.0
        self.sorted_right = self.sorted_wrong = self.passed = self.got = self.lost = 0
        self._spawn()

    def place_self(self, episode: int) -> None:
        pass  # a station does not move

    def hidden_pose(self) -> tuple[float, float, float]:
        return float(10 + self.me), 10.0, 0.0

    def set_teammates(self, poses) -> None:
        pass  # the teammate stands at its own station, in its own world

    def hide_teammate(self, j: int) -> None:
        pass

    def pose(self) -> tuple[float, float, float]:
        return self.station_pose

    # ---------------------------------------------------------------- balls
    def front(self) -> Ball | None:
        """The ball at the pick-up spot, resting against the stop (None if there is none)."""
        for b in self.balls:
            pos, _ = self.bc.getBasePositionAndOrientation(b.body)
            if np.linalg.norm(np.array(pos) - self.pick) <= self.p.pick_tol:
                lin, _ = self.bc.getBaseVelocity(b.body)
                if np.linalg.norm(lin) <= self.p.pick_speed:
                    return b
        return None

    def _top_clear(self) -> bool:
        for b in self.balls:
            pos, _ = self.bc.getBasePositionAndOrientation(b.body)
            if np.linalg.norm(np.array(pos) - self.top) < 2.2 * self.p.ball_radius:
                return False
        return True

    def _spawn(self) -> None:
        """Put what is due on the top of the ramp: received balls first, then scheduled ones, one at a
        time while the top is clear (a full ramp delays arrivals, it never stacks balls)."""
        while self._top_clear():
            if self.received:
                colour = self.received.pop(0)
            elif self.to_come and self.to_come[0][0] <= self.time + 1e-9:
                colour = self.to_come.pop(0)[1]
            else:
                return
            body = self.bc.createMultiBody(
                self.p.ball_mass, self.ball_shape, self.visuals[colour], basePosition=list(self.top)
            )
            self.bc.changeDynamics(
                body,
                -1,
                lateralFriction=0.6,
                rollingFriction=0.0005,
                restitution=0.0,
                linearDamping=0.05,
                angularDamping=0.05,
            )
            self.balls.append(Ball(body, colour))

    def _sort(self, ball: Ball, side: str) -> None:
        self.balls.remove(ball)
        bx, by = self.bin_xy[side]
        k = len(self.binned)
        # teleport above the bin (spread a little so the balls do not land on one another) and let it drop
        self.bc.resetBasePositionAndOrientation(
            ball.body,
            [bx - 0.05 + 0.05 * (k % 3), by - 0.05 + 0.05 * (k // 3 % 3), 0.12 + 0.07 * (k // 9)],
            [0, 0, 0, 1],
        )
        self.bc.resetBaseVelocity(ball.body, [0, 0, 0], [0, 0, 0])
        self.binned.append(ball)
        bin_colour = self.bins[0] if side == "left" else self.bins[1]
        if ball.colour == bin_colour:
            self.sorted_right += 1
        else:
            self.sorted_wrong += 1

    # ---------------------------------------------------------------- the World interface
    def step(self, action: str | None) -> None:
        self.outbox = []
        front = self.front()
        if action == "SendHaveBall":
            self.sent = 1.0 if front is not None else 0.0
        elif action in ("SortBallLeft", "SortBallRight") and front is not None:
            self._sort(front, "left" if action == "SortBallLeft" else "right")
        elif action == "PassBallRamp" and front is not None and self.n > 1:
            self.balls.remove(front)
            self.bc.removeBody(front.body)
            self.passed += 1
            self.outbox.append(((self.me + 1) % self.n, {"colour": front.colour}))
        self._spawn()
        for _ in range(self.substeps):
            self.bc.stepSimulation()
        self.steps += self.substeps
        self.time += self.tick_s
        for b in list(self.balls):  # a ball off the ramp (it should never happen) is lost, not waited for
            pos, _ = self.bc.getBasePositionAndOrientation(b.body)
            if pos[2] < self.p.table_height - 0.1:
                self.balls.remove(b)
                self.bc.removeBody(b.body)
                self.lost += 1

    def take_handovers(self) -> list[tuple[int, dict]]:
        out, self.outbox = self.outbox, []
        self.in_flight = len(out)
        return out

    def receive(self, sender: int, item: dict) -> None:
        colour = item.get("colour") if isinstance(item, dict) else None
        if colour not in COLOURS:
            raise ValueError(
                f"ball sorting: robot {sender} handed over {item!r}; expected {{'colour': one of {sorted(COLOURS)}}}"
            )
        self.received.append(colour)
        self.got += 1

    def sense(self, rng, peers: Peers) -> dict[str, float]:
        """HaveBall, BallColorR/G/B (noisy), SentHaveBall (passive-shared), TeammateHaveBall (calculated:
        the teammate's published SentHaveBall; 0 before it said anything)."""
        front = self.front()
        r, g, b = read_colour(front.colour if front else None, self.p.colour_sigma, rng)
        mates = [
            float(sh.get("SentHaveBall", 0.0))
            for j, sh in sorted(peers.shared.items())
            if peers.platforms.get(j, "humanoid") == "humanoid"
        ]
        return {
            "HaveBall": 1.0 if front is not None else 0.0,
            "BallColorR": r,
            "BallColorG": g,
            "BallColorB": b,
            "SentHaveBall": self.sent,
            "TeammateHaveBall": 1.0 if any(m > 0.5 for m in mates) else 0.0,
        }

    def facts(self) -> dict[str, float]:
        return {
            "to_come": float(len(self.to_come) + len(self.received)),
            "on_ramp": float(len(self.balls)),
            "in_flight": float(self.in_flight),
            "sorted_right": float(self.sorted_right),
            "sorted_wrong": float(self.sorted_wrong),
            "passed": float(self.passed),
            "received": float(self.got),
            "lost": float(self.lost),
        }


def station_pose(i: int) -> tuple[float, float, float]:
    """Where station i stands on the GUI's map (the worlds are separate; this is only for the picture)."""
    return (-0.8 + 1.6 * (i % 2), 0.6 * (i // 2), 0.0)


class BallSortingKind:
    """The ball sorting world (``fleet.domains.interface.WorldKind``)."""

    name = "ball_sorting"

    def check(self, cfg) -> None:
        BallParams.from_dict(cfg.world)
        ids = cfg.robot_ids
        for rid, (left, right) in bins_of(cfg.task, ids).items():
            for c in (left, right):
                if c not in COLOURS:
                    raise ValueError(f"task.stations.{rid}: bin colour {c!r}; choose from {sorted(COLOURS)}")

    def make(self, cfg, rid: str) -> BallWorld:
        i = cfg.index_of(rid)
        return BallWorld(
            BallParams.from_dict(cfg.world),
            len(cfg.robot_ids),
            i,
            cfg.fleet.seed,
            cfg.clock.tick_s,
            bins_of(cfg.task, cfg.robot_ids)[rid],
            station_pose(i),
        )

    def arena(self, cfg) -> dict:
        marks = []
        hexes = {"red": "#ff0000", "yellow": "#e0c000", "blue": "#0050ff"}
        for i, (rid, (left, right)) in enumerate(bins_of(cfg.task, cfg.robot_ids).items()):
            x, y, _ = station_pose(i)
            marks.append({"x": x - 0.3, "y": y + 0.3, "colour": hexes[left], "label": f"{rid} L"})
            marks.append({"x": x + 0.3, "y": y + 0.3, "colour": hexes[right], "label": f"{rid} R"})
        return {"half_size": 1.5, "marks": marks}
