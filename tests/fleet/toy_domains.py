"""Small domains for the plug-in tests, named by dotted path (``fleet.task =
"tests.fleet.toy_domains:LINE"``): a robot on a line, pure Python, no PyBullet. ``LINE`` meets the
interface; the others each break it in one way, as a user's first try might."""

from __future__ import annotations

from dataclasses import replace

from fleet.domains.interface import Domain, FeatureSpec, Platform

CART = Platform(
    name="cart",
    description="a cart on a rail: it senses where it is",
    features=(FeatureSpec("x", "private", "real", -5.0, 5.0, unit="m"),),
    actions=("Left", "Right", "Stop"),
)


class LineWorld:
    """A cart at x, moved 0.5 m a tick by Left / Right (a ``World``)."""

    substeps = 1
    radius = 0.1

    def __init__(self, start: float):
        self.start, self.x = start, start

    def reset(self, episode):
        self.x = self.start

    def place_self(self, episode):
        self.x = self.start

    def hidden_pose(self):
        return (20.0, 20.0, 0.0)

    def set_teammates(self, poses):
        pass

    def hide_teammate(self, j):
        pass

    def pose(self):
        return (self.x, 0.0, 0.0)

    def step(self, action):
        self.x += {"Left": -0.5, "Right": 0.5}.get(action, 0.0)

    def sense(self, rng, peers):
        return {"x": self.x}

    def take_handovers(self):
        return []

    def receive(self, sender, item):
        pass

    def facts(self):
        return {}

    def close(self):
        pass


class LineKind:
    def check(self, cfg):
        pass

    def make(self, cfg, rid):
        return LineWorld(float(cfg.world.get("start", 0.0)))

    def arena(self, cfg):
        return {"half_size": 5.0, "marks": []}


class GoRight:
    """Rules: always drive right (so a config that narrows x's range is left by the robot in a few ticks)."""

    def check_config(self, cfg):
        pass

    def context(self, cfg):
        return None

    def oracle(self, features, ctx):
        return "Right", frozenset({"Right"})

    def episode_done(self, by_robot, ctx):
        return False


class NoContext:
    """Rules without ``context``: the interface fault of issue 24's first try."""

    def check_config(self, cfg):
        pass

    def oracle(self, features, ctx):
        return "Stop", frozenset({"Stop"})

    def episode_done(self, by_robot, ctx):
        return False


class OracleOneArg(GoRight):
    def oracle(self, features):  # the interface passes (features, ctx)
        return "Stop", frozenset({"Stop"})


class WorldWithoutSense(LineWorld):
    sense = None  # not a method


class BadWorldKind(LineKind):
    def make(self, cfg, rid):
        return WorldWithoutSense(0.0)


LINE = Domain(name="line", platforms=(CART,), world=LineKind, rules=GoRight)
NO_CONTEXT = replace(LINE, name="no_context", rules=NoContext)
ORACLE_ONE_ARG = replace(LINE, name="oracle_one_arg", rules=OracleOneArg)
BAD_UNIT = replace(
    LINE,
    name="bad_unit",
    platforms=(replace(CART, features=(FeatureSpec("x", "private", "real", -5.0, 5.0, unit="furlong"),)),),
)
NO_RULES = replace(LINE, name="no_rules", rules=None)
NO_WORLD = replace(LINE, name="no_world", world=None)
WORLD_NO_SENSE = replace(LINE, name="world_no_sense", world=BadWorldKind)
MISSING_WORLD = replace(LINE, name="missing_world", world="tests.fleet.no_such_module:Kind")
NOT_A_DOMAIN = {"name": "dict"}
