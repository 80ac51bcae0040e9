"""The registry of worlds, by task name (``fleet.task``). A new domain adds its world here."""

from __future__ import annotations

from .ball_world import BallSortingKind
from .beacon_world import BeaconKind
from .playground_world import PlaygroundKind

WORLDS = {w.name: w for w in (BeaconKind(), BallSortingKind(), PlaygroundKind())}
