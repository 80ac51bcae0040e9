"""The written interface of a domain, in one place: what a plug-in gives flexmlfd and what flexmlfd
calls on it. ``fleet.domains.check`` holds every plug-in to it when a config is validated, before any
process starts; a missing or wrong member stops ``run``, ``compose`` and ``evaluate`` with one line.

A **domain** (``Domain``) bundles

- its robot **platforms** (``Platform``): what a robot kind can sense (each feature's kind, type,
  range, unit and "not seen" value) and which primitives its onboard controller runs;
- optionally its **world** (``WorldKind`` making a ``World`` per robot process): physics and sensing,
  never the task's rules. Without a world the domain's robots are programs of their own that speak the
  robot contract (docs/robot-contract.md);
- optionally its **task rules** (``TaskRules``): what the simulated teacher demonstrates and when an
  episode is done. Without rules a person teaches it at the page and ends each episode there, or the
  world reports it (``World.facts()["episode_done"]``);
- its **configs**: task configs shipped with it, found by name (``flexmlfd run NAME``).

It is found by entry point (group ``flexmlfd.domains``: ``name = "pkg.module:DOMAIN"``) or named in a
config by dotted path (``fleet.task = "pkg.module:DOMAIN"``). Nothing here imports a world or a rule:
``world`` and ``rules`` may be given as ``"module:attribute"`` strings, imported when first used, so
a process that needs only the platforms (the page, the validation) never imports PyBullet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

Pose3 = tuple[float, float, float]  # x, y (m), yaw (rad)

KINDS = ("private", "shared", "calculated")
TYPES = ("real", "discrete", "bool")
# the units a feature may declare; "" is a plain number (a count, a flag, a colour channel)
UNITS = frozenset(
    {"", "mm", "cm", "m", "km", "rad", "deg", "s", "ms", "m/s", "rad/s", "m/s2", "N", "Nm", "kg", "%", "lux", "K", "V"}
    | {"A", "W", "Pa", "Hz", "count", "id"}
)


@dataclass(frozen=True)
class FeatureSpec:
    """One feature a platform can sense. ``absent`` is the value it takes when the thing it measures is
    not seen (a beacon out of view: 4000 mm); the page shows "not seen" for it. A config names the
    feature with the same kind and type and a range within [min, max] (it may narrow it)."""

    name: str
    kind: str  # private | shared | calculated
    type: str  # real | discrete | bool
    min: float
    max: float
    unit: str = ""
    absent: float | None = None

    @property
    def not_seen(self) -> float:
        """The value when nothing is sensed (a robot not yet in the fleet publishes its passive-shared
        features at it): ``absent``, else the minimum."""
        return self.min if self.absent is None else self.absent

    def problem(self) -> str | None:
        """What is wrong with this declaration, or None."""
        if self.kind not in KINDS:
            return f"feature {self.name!r}: kind = {self.kind!r}; choose from {list(KINDS)}"
        if self.type not in TYPES:
            return f"feature {self.name!r}: type = {self.type!r}; choose from {list(TYPES)}"
        if not (math.isfinite(self.min) and math.isfinite(self.max)) or self.max <= self.min:
            return f"feature {self.name!r}: range [{self.min}, {self.max}] is empty"
        if self.unit not in UNITS:
            return f"feature {self.name!r}: unit = {self.unit!r} is not a known unit; choose from {sorted(UNITS)}"
        if self.absent is not None and not self.min <= self.absent <= self.max:
            return f"feature {self.name!r}: absent = {self.absent} is outside its range [{self.min}, {self.max}]"
        return None


@dataclass(frozen=True)
class Platform:
    """A robot kind: what it senses and which primitives its onboard controller runs."""

    name: str
    description: str
    features: tuple[FeatureSpec, ...]
    actions: tuple[str, ...]

    def feature(self, name: str) -> FeatureSpec | None:
        return next((f for f in self.features if f.name == name), None)


@dataclass
class Peers:
    """What a robot knows of its teammates at tick t: everything they published at t-1.
    Keys are teammates' indices in the config's robot list; a teammate gone (no liveliness) is absent."""

    shared: dict[int, dict[str, float]] = field(default_factory=dict)
    poses: dict[int, Pose3] = field(default_factory=dict)
    platforms: dict[int, str] = field(default_factory=dict)  # of every teammate, present or not


class World(Protocol):
    """One robot's copy of the world, in its own robot process (``WorldKind.make``). It moves its robot
    by the primitive it is given, senses every feature the robot's platform offers (private,
    passive-shared, calculated from what teammates published), hands objects to teammates' worlds and
    reports plain facts about the task's progress. ``facts()["episode_done"] = 1`` ends the episode
    when the domain has no rules (the clock ends it when any robot's world says so).

    Optional: ``resume(episode, pose)`` puts a restarted robot process back into ``episode`` at its last
    published pose; a world without it starts the episode over for that robot."""

    substeps: int  # physics steps per tick
    radius: float  # of the robot's body, for teammates' copies and the map

    def reset(self, episode: int) -> None: ...
    def place_self(self, episode: int) -> None: ...
    def hidden_pose(self) -> Pose3: ...
    def set_teammates(self, poses: dict[int, Pose3]) -> None: ...
    def hide_teammate(self, j: int) -> None: ...
    def pose(self) -> Pose3: ...
    def step(self, action: str | None) -> None: ...
    def sense(self, rng, peers: Peers) -> dict[str, float]: ...
    def take_handovers(self) -> list[tuple[int, dict[str, Any]]]: ...
    def receive(self, sender: int, item: dict[str, Any]) -> None: ...
    def facts(self) -> dict[str, float]: ...
    def close(self) -> None: ...


class WorldKind(Protocol):
    """Makes a robot's world. ``check`` raises ValueError naming the key if ``cfg.world`` (or the robots'
    platforms) cannot build it; ``arena`` is what the page's map draws:
    {"half_size": m, "marks": [{"x", "y", "colour", "label"}]}."""

    def check(self, cfg) -> None: ...
    def make(self, cfg, rid: str) -> World: ...
    def arena(self, cfg) -> dict: ...


class TaskRules(Protocol):
    """The teacher's rules, pure functions on plain data (known only to the simulated teacher, the
    clock's episode manager and ``evaluate``; never to lci/ or policy_service/).

    - ``check_config(cfg)``: raise ValueError naming the key if the config cannot run this task;
    - ``context(cfg)``: the rules' parameters for this config (anything: passed back as ``ctx``);
    - ``oracle(features, ctx) -> (best_action, acceptable_actions)``: what the teacher demonstrates in a
      state, and which actions it lets pass without a correction; ``features`` is a flat {name: value}
      of everything the teacher can see of a robot's published state;
    - ``episode_done(features_by_robot, ctx) -> bool``: the episode's goal is reached; each robot's entry
      holds its published features, the action it chose (``"action"``) and, under ``"world"``, the
      facts its world reports.

    Optional: ``for_robot(ctx, rid) -> ctx`` (the rules as they apply to one robot: its station, its
    class) and ``uses_world_facts = True`` if ``episode_done`` needs the world's facts (the clock then
    waits for every robot's status each tick)."""

    def check_config(self, cfg) -> None: ...
    def context(self, cfg) -> Any: ...
    def oracle(self, features: dict, ctx: Any) -> tuple[str, frozenset[str]]: ...
    def episode_done(self, features_by_robot: dict, ctx: Any) -> bool: ...


# the members each interface requires, with the arguments flexmlfd passes (self not counted); an
# attribute is None. fleet.domains.check holds a plug-in to these.
Members = dict[str, tuple[str, ...] | None]
REQUIRED: dict[str, Members] = {
    "rules": {
        "check_config": ("cfg",),
        "context": ("cfg",),
        "oracle": ("features", "ctx"),
        "episode_done": ("features_by_robot", "ctx"),
    },
    "world kind": {"check": ("cfg",), "make": ("cfg", "rid"), "arena": ("cfg",)},
    "world": {
        "substeps": None,
        "radius": None,
        "reset": ("episode",),
        "place_self": ("episode",),
        "hidden_pose": (),
        "set_teammates": ("poses",),
        "hide_teammate": ("j",),
        "pose": (),
        "step": ("action",),
        "sense": ("rng", "peers"),
        "take_handovers": (),
        "receive": ("sender", "item"),
        "facts": (),
        "close": (),
    },
}
OPTIONAL: dict[str, Members] = {"rules": {"for_robot": ("ctx", "rid")}, "world": {"resume": ("episode", "pose")}}

EPISODE_DONE_FACT = "episode_done"  # a world's fact that ends the episode when the domain has no rules


@dataclass(frozen=True)
class Domain:
    """A domain as a plug-in declares it. ``world`` and ``rules``: the object, a ``"module:attribute"``
    string naming it (imported on first use), or None. ``configs``: the task configs it ships, each
    ``"package:file.toml"`` (read with importlib.resources) or a path."""

    name: str
    platforms: tuple[Platform, ...]
    world: Any = None
    rules: Any = None
    configs: tuple[str, ...] = ()
    description: str = ""

    def platform(self, name: str) -> Platform | None:
        return next((p for p in self.platforms if p.name == name), None)
