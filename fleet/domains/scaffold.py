"""``flexmlfd new-domain NAME --out DIR``: a pip-installable domain package that learns as written.

    flexmlfd new-domain light_seeking --out ./light-seeking
    pip install -e ./light-seeking
    flexmlfd run light_seeking --robots 2 --out runs/light

What it writes (docs/your-own-task.md walks through each file):

    DIR/pyproject.toml             the package, and its entry point in group flexmlfd.domains
    DIR/NAME/__init__.py           the Domain: its platform (each feature's kind, type, range, unit), world,
                                   rules and config
    DIR/NAME/world.py              a PyBullet world: a square floor, one light, a disc robot per process
    DIR/NAME/rules.py              the teacher's rules: turn to the light, drive to it, stop there
    DIR/NAME/NAME.toml             the task config: features, actions, policy, teacher, clock
    DIR/tests/test_conformance.py  flexmlfd's domain checks over this package
"""

from __future__ import annotations

import keyword
import re
from pathlib import Path
from string import Template


class ScaffoldError(ValueError):
    """A name or a folder new-domain cannot use."""


PYPROJECT = """\
[build-system]
requires = ["setuptools>=68"]
build-backend = "setuptools.build_meta"

[project]
name = "${dist}"
version = "0.1.0"
description = "${title}: a flexmlfd domain"
requires-python = ">=3.11"
dependencies = ["flexmlfd"]

# flexmlfd finds its domains by this entry point: every flexmlfd process (robot, LCI, teacher, clock)
# sees it once the package is installed
[project.entry-points."flexmlfd.domains"]
${name} = "${name}:DOMAIN"

[tool.setuptools]
packages = ["${name}"]

[tool.setuptools.package-data]
${name} = ["*.toml"]
"""

INIT = '''\
"""${title}: wheeled robots each drive to a light and stop there. A flexmlfd domain: its platform,
world, rules and config, found by flexmlfd through this package's entry point (pyproject.toml)."""

from fleet.domains.interface import Domain, FeatureSpec, Platform

# what the robot can sense and which primitives it runs; a config picks among these
PLATFORM = Platform(
    name="${name}_bot",
    description="a disc robot with a light sensor: distance and bearing to the light",
    features=(
        FeatureSpec("L_d", "private", "real", 0.0, 4000.0, unit="mm"),
        FeatureSpec("L_a", "private", "real", -3.1416, 3.1416, unit="rad"),  # pi, rounded up
    ),
    actions=("Forward", "Left", "Right", "Stop"),
)

DOMAIN = Domain(
    name="${name}",
    description="each robot drives to the light and stops within reach of it",
    platforms=(PLATFORM,),
    world="${name}.world:LightKind",  # imported only by the processes that need it
    rules="${name}.rules:LightRules",  # leave out (None) for a task only a person teaches
    configs=("${name}:${name}.toml",),
)
'''

WORLD = '''\
"""The ${name} world in PyBullet: a floor, a light, this robot's body (one world per robot process,
one DIRECT client each). It moves the robot by the primitive it is told and senses the light; it knows
nothing of the task's rules (those are in rules.py)."""

from __future__ import annotations

import math
import random

from sim import bullet
from sim.bullet import pybullet  # imported with its banner kept off stdout

FORWARD_MPS = 0.3  # Forward: metres per second
TURN_RPS = 0.3  # Left / Right: radians per second (a tick turns less than twice the alignment band)
PHYSICS_HZ = 40


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class LightWorld:
    """The ``World`` of fleet.domains.interface for one robot."""

    radius = 0.12

    def __init__(self, light: tuple[float, float], half_size: float, index: int, seed: int, tick_s: float):
        self.light, self.half, self.index, self.seed = light, half_size, index, seed
        self.substeps = max(1, round(tick_s * PHYSICS_HZ))
        self.bc = bullet.direct()
        self.bc.setGravity(0, 0, -9.81)
        self.bc.setTimeStep(tick_s / self.substeps)
        floor = self.bc.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[half_size + 1, half_size + 1, 0.05])
        self.bc.createMultiBody(0, floor, basePosition=[0, 0, -0.05])
        body = self.bc.createCollisionShape(pybullet.GEOM_SPHERE, radius=self.radius)
        self.body = self.bc.createMultiBody(1.0, body, basePosition=[0, 0, self.radius])
        bullet.frictionless(self.bc, self.body)

    # ---------------------------------------------------------------- episodes
    def reset(self, episode: int) -> None:
        self.place_self(episode)

    def place_self(self, episode: int) -> None:
        """A start pose of its own for each seed, robot and episode, away from the light."""
        rng = random.Random(f"{self.seed}/{self.index}/{episode}")
        while True:
            x, y = rng.uniform(-self.half, self.half), rng.uniform(-self.half, self.half)
            if math.dist((x, y), self.light) > 1.0:
                break
        self._put(x, y, rng.uniform(-math.pi, math.pi))

    def hidden_pose(self) -> tuple[float, float, float]:
        return (20.0 + self.index, 20.0, 0.0)  # out of the arena, for a robot not yet in the fleet

    def _put(self, x: float, y: float, yaw: float) -> None:
        q = self.bc.getQuaternionFromEuler([0, 0, yaw])
        self.bc.resetBasePositionAndOrientation(self.body, [x, y, self.radius], q)
        self.bc.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])

    # ---------------------------------------------------------------- teammates: not sensed in this task
    def set_teammates(self, poses: dict[int, tuple[float, float, float]]) -> None:
        pass

    def hide_teammate(self, j: int) -> None:
        pass

    # ---------------------------------------------------------------- physics and sensing
    def pose(self) -> tuple[float, float, float]:
        (x, y, _), q = self.bc.getBasePositionAndOrientation(self.body)
        return (x, y, self.bc.getEulerFromQuaternion(q)[2])

    def step(self, action: str | None) -> None:
        v, w = {"Forward": (FORWARD_MPS, 0.0), "Left": (0.0, TURN_RPS), "Right": (0.0, -TURN_RPS)}.get(action, (0, 0))
        for _ in range(self.substeps):
            _, _, yaw = self.pose()
            self.bc.resetBaseVelocity(self.body, [v * math.cos(yaw), v * math.sin(yaw), 0], [0, 0, w])
            self.bc.stepSimulation()

    def sense(self, rng, peers) -> dict[str, float]:
        """Distance (mm) and bearing (rad, left positive) to the light, with a little sensor noise."""
        x, y, yaw = self.pose()
        d = math.dist((x, y), self.light) * 1000.0 + rng.normal(0.0, 5.0)
        a = wrap(math.atan2(self.light[1] - y, self.light[0] - x) - yaw + rng.normal(0.0, 0.01))
        return {"L_d": min(max(d, 0.0), 4000.0), "L_a": a}

    # ---------------------------------------------------------------- nothing to hand over, no facts
    def take_handovers(self) -> list:
        return []

    def receive(self, sender: int, item: dict) -> None:
        pass

    def facts(self) -> dict[str, float]:
        return {}

    def close(self) -> None:
        self.bc.disconnect()


class LightKind:
    """The ``WorldKind``: checks ``[world]`` of a config and makes each robot's world."""

    def _params(self, cfg) -> tuple[tuple[float, float], float]:
        w = dict(cfg.world)
        light = tuple(float(v) for v in w.pop("light", (0.0, 0.0)))
        half = float(w.pop("half_size", 1.8))
        if w:
            raise ValueError(f"world: unknown keys {sorted(w)}; known: ['half_size', 'light']")
        if len(light) != 2 or max(abs(light[0]), abs(light[1])) > half:
            raise ValueError(f"world.light = {list(light)}: an (x, y) inside the arena of half size {half} m")
        return light, half

    def check(self, cfg) -> None:
        self._params(cfg)

    def make(self, cfg, rid: str) -> LightWorld:
        light, half = self._params(cfg)
        return LightWorld(light, half, cfg.index_of(rid), cfg.fleet.seed, cfg.clock.tick_s)

    def arena(self, cfg) -> dict:
        light, half = self._params(cfg)
        return {"half_size": half, "marks": [{"x": light[0], "y": light[1], "colour": "#ffcc00", "label": "light"}]}
'''

RULES = '''\
"""The teacher's rules for ${name}, pure functions on plain data: what the simulated teacher
demonstrates in a state, which actions it lets pass, and when an episode is done."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Ctx:
    reach_mm: float = 300.0  # within this of the light: stop
    align_rad: float = 0.25  # |bearing| above this: turn towards the light
    tolerance_rad: float = 0.1  # near the alignment boundary a turn and Forward are both fine


def oracle(f: dict, ctx: Ctx) -> tuple[str, frozenset[str]]:
    if f["L_d"] < ctx.reach_mm:
        return "Stop", frozenset({"Stop"})
    a = f["L_a"]
    side = "Left" if a > 0 else "Right"
    best = side if abs(a) > ctx.align_rad else "Forward"
    if abs(abs(a) - ctx.align_rad) <= ctx.tolerance_rad:
        return best, frozenset({best, side, "Forward"})
    return best, frozenset({best})


def episode_done(by_robot: dict[str, dict], ctx: Ctx) -> bool:
    """Every robot within reach of the light and stopped there (it chose Stop this tick)."""
    return bool(by_robot) and all(f["L_d"] < ctx.reach_mm and f.get("action") == "Stop" for f in by_robot.values())


class LightRules:
    """The ``TaskRules`` of fleet.domains.interface."""

    def context(self, cfg) -> Ctx:
        t = dict(cfg.task)
        bad = set(t) - set(Ctx.__dataclass_fields__)
        if bad:
            raise ValueError(f"task: unknown keys {sorted(bad)}; known: {sorted(Ctx.__dataclass_fields__)}")
        return Ctx(**t)

    def check_config(self, cfg) -> None:
        missing = {"L_d", "L_a"} - set(cfg.feature_names)
        if missing:
            raise ValueError(f"features: ${name} needs {sorted(missing)}")
        missing = {"Forward", "Left", "Right", "Stop"} - set(cfg.actions)
        if missing:
            raise ValueError(f"actions: ${name} needs {sorted(missing)}")
        self.context(cfg)

    oracle = staticmethod(oracle)
    episode_done = staticmethod(episode_done)
'''

CONFIG = """\
# ${title}: flexmlfd run ${name} --robots 2 --out runs/${name}
features = [
  { name = "L_d", kind = "private", min = 0.0, max = 4000.0, unit = "mm" },
  { name = "L_a", kind = "private", min = -3.1416, max = 3.1416, unit = "rad" },
]
actions = ["Forward", "Left", "Right", "Stop"]

[fleet]
name = "${fleet}"
task = "${name}"                 # this package's domain (its entry point's name)
seed = 1

[robots]
count = 2
platform = "${name}_bot"

[policy]
mode = "individual"              # or "common": one policy for every robot
classifier = "policy_service.classifiers.CoupledSVC"  # libsvm's -b 1, as the papers
params = { C = 1000.0, gamma = "scale" }
# the task looks the same mirrored left to right: each demonstration teaches its mirror image too
symmetries = [{ kind = "mirror", negate = ["L_a"], swap = [["Left", "Right"]] }]

[teacher]
kind = "simulated"               # or "human": teach it at the page (--teacher human)
autonomy_after = 2               # quiet episodes before the teacher lets a robot act alone
autonomy_requests = 1
cba_after = 1

[clock]
mode = "lockstep"
tick_s = 1.0
max_training_s = 3600.0
max_episode_s = 120.0
clean_episodes = 3               # learned: 3 whole episodes in a row with no request and no correction

[world]
light = [0.0, 0.0]
half_size = 1.8
"""

TEST = '''\
"""flexmlfd's checks of a domain, over this package: the config validates against the domain's
interface, the world senses every configured feature in range, and the rules alone finish episodes."""

import math

from fleet.config import load_config
from fleet.domains import load_domain
from fleet.inproc.worlds import InProcessFleet, run_rules
from fleet.validate import validate


def config():
    path = load_domain("${name}").config_files()["${name}"]
    cfg = load_config(path)
    validate(cfg, str(path))
    return cfg


def test_the_config_validates_against_the_domain():
    assert config().fleet.task == "${name}"


def test_the_world_senses_every_feature_in_range():
    cfg = config()
    with InProcessFleet(cfg) as fleet:
        view = fleet.tick(0, True, [None] * len(cfg.robot_ids))
        for _ in range(20):
            for rid in cfg.robot_ids:
                for f in cfg.for_robot(rid).features:
                    v = view.features[rid][f.name]
                    assert math.isfinite(v) and f.min <= v <= f.max, (rid, f.name, v)
            view = fleet.tick(0, False, ["Left"] * len(cfg.robot_ids))


def test_the_rules_alone_finish_an_episode():
    cfg = config()
    for episode in (0, 1):
        with InProcessFleet(cfg) as fleet:
            done, _ = run_rules(fleet, episode)
        assert done is not None, f"the rules did not finish episode {episode}"
'''

README = """\
# ${title}

A flexmlfd domain, made by `flexmlfd new-domain ${name}`.

```
pip install -e .
flexmlfd domains                         # lists ${name}, from this package
flexmlfd run ${name} --robots 2 --out runs/${name}
flexmlfd run ${name} --robots 2 --teacher human   # teach it yourself at the page
python -m pytest tests
```
"""

FILES = {
    "pyproject.toml": PYPROJECT,
    "README.md": README,
    "${name}/__init__.py": INIT,
    "${name}/world.py": WORLD,
    "${name}/rules.py": RULES,
    "${name}/${name}.toml": CONFIG,
    "tests/test_conformance.py": TEST,
}

NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def write(name: str, out: Path, force: bool = False) -> list[Path]:
    """Write the package for domain ``name`` into ``out``; returns the files written."""
    if not NAME.match(name) or keyword.iskeyword(name):
        raise ScaffoldError(
            f"new-domain {name!r}: a domain's name is its package's name: lower case letters, digits and _, "
            "starting with a letter (e.g. light_seeking)"
        )
    if out.exists() and any(out.iterdir()) and not force:
        raise ScaffoldError(f"--out {out}: the folder exists and is not empty (use --force to write into it)")
    words = {
        "name": name,
        "dist": name.replace("_", "-"),
        "fleet": name.replace("_", "-"),
        "title": name.replace("_", " ").capitalize(),
    }
    written = []
    for rel, text in FILES.items():
        path = out / Template(rel).substitute(words)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(Template(text).substitute(words))
        written.append(path)
    return written
