"""Task rules, known only to the simulated teacher and the episode manager (never to lci/ or
policy_service/). Each task is a plug-in: ``TASKS[name]`` is an object with

- ``check_config(cfg)``: raise ValueError naming the key if the config cannot run this task;
- ``oracle(features, ctx) -> (best_action, acceptable_actions)``: what the teacher demonstrates in a
  state, and which actions it lets pass without a correction;
- ``episode_done(features_by_robot, ctx) -> bool``: the episode's goal is reached; each robot's entry
  holds its published features, the action it chose (``"action"``) and, under ``"world"``, the facts its
  world reports (``RobotStatus.world``: what the robot itself cannot sense, e.g. balls still to come);
- optionally ``for_robot(ctx, rid) -> ctx``: the rules as they apply to one robot (its station, its
  class), and ``uses_world_facts = True`` if ``episode_done`` needs the world's facts (the clock then
  waits for every robot's status each tick).

``features`` is a flat {name: value} of everything the teacher can see of a robot's published state.
"""

from __future__ import annotations

from fleet.tasks.ball_sorting import BallSorting
from fleet.tasks.beacon_homing import BeaconHoming
from fleet.tasks.playground import Playground

TASKS = {t.name: t for t in (BeaconHoming(), BallSorting(), Playground())}


def get_task(name: str):
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"fleet.task = {name!r}: unknown task; choose from {sorted(TASKS)}") from None
