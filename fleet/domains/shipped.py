"""The three shipped domains, declared as any user's plug-in declares its own and registered the same
way: by entry point (group ``flexmlfd.domains``, in pyproject.toml). Worlds and rules are named by
``"module:attribute"``, so loading a declaration imports neither PyBullet nor the rules."""

from __future__ import annotations

from fleet.domains.interface import Domain
from sim.platforms import HUMANOID, QUADRUPED, WHEELED

BEACON_HOMING = Domain(
    name="beacon_homing",
    description="N wheeled robots find coloured beacons and share them out, at most m robots a beacon",
    platforms=(WHEELED,),
    world="sim.beacon_world:BeaconKind",
    rules="fleet.tasks.beacon_homing:BeaconHoming",
    configs=("fleet.configs:beacon_homing.toml", "fleet.configs:beacon_homing_papers.toml"),
)

BALL_SORTING = Domain(
    name="ball_sorting",
    description="two humanoids sort coloured balls into bins, pass balls and tell each other of their queues",
    platforms=(HUMANOID,),
    world="sim.ball_world:BallSortingKind",
    rules="fleet.tasks.ball_sorting:BallSorting",
    configs=("fleet.configs:ball_sorting.toml",),
)

PLAYGROUND = Domain(
    name="playground",
    description="humanoid teachers call their quadruped students in from recess and lead them away",
    platforms=(HUMANOID, QUADRUPED),
    world="sim.playground_world:PlaygroundKind",
    rules="fleet.tasks.playground:Playground",
    configs=("fleet.configs:playground.toml", "fleet.configs:playground_individual.toml"),
)
