"""Worlds as plug-ins. A task runs in a world (the physical set-up: arena, beacons, ramps, bins);
each robot process builds its own copy with ``world_kind(task).make(cfg, rid)`` and drives it through
the ``World`` interface below, so ``sim/robot_node.py`` knows no task.

What a world knows is physics and sensing, never the task's rules (those are the teacher's, in
``fleet/tasks/``): it moves its robot by the primitive it is given, senses every feature the robot's
platform offers (private, passive-shared, calculated from what teammates published), hands objects to
teammates' worlds (``take_handovers`` / ``receive``, carried by Zenoh ``Handover`` messages) and
reports plain facts about the task's progress (``facts``: balls still to come, a class led out) that
the episode manager reads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

Pose3 = tuple[float, float, float]  # x, y (m), yaw (rad)


@dataclass
class Peers:
    """What a robot knows of its teammates at tick t: everything they published at t-1.
    Keys are teammates' indices in the config's robot list; a teammate gone (no liveliness) is absent."""

    shared: dict[int, dict[str, float]] = field(default_factory=dict)
    poses: dict[int, Pose3] = field(default_factory=dict)
    platforms: dict[int, str] = field(default_factory=dict)  # of every teammate, present or not


class World(Protocol):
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

    # optional: ``resume(episode, pose)`` puts a restarted robot process back into ``episode`` at its
    # last published pose; a world without it starts the episode over for that robot (sim/robot_node.py)


class WorldKind(Protocol):
    name: str

    def check(self, cfg) -> None:
        """Raise ValueError naming the key if ``cfg.world`` (or the robots' platforms) cannot build it."""

    def make(self, cfg, rid: str) -> World: ...

    def arena(self, cfg) -> dict:
        """What the GUI's map draws: {"half_size": m, "marks": [{"x", "y", "colour", "label"}]}."""


def world_kind(task: str) -> WorldKind:
    from .worlds import WORLDS

    try:
        return WORLDS[task]
    except KeyError:
        raise ValueError(f"fleet.task = {task!r}: no world for it in sim/; worlds exist for {sorted(WORLDS)}") from None
