"""The arena as Foxglove's 3D panel shows it: ``foxglove.SceneUpdate`` messages built from the robots'
poses and the world's marks (beacons, bins, spots), as pure functions.

The session recorder writes them on the channel ``SCENE_TOPIC`` (JSON, with Foxglove's published JSON
schema, ``fleet/logs/schemas/foxglove.SceneUpdate.json``, copied verbatim from github.com/foxglove/schemas).
Each message holds the whole scene (the arena's walls and marks and every robot's latest pose), so a
viewer that seeks shows everything from the one message before the cursor. Frame: ``arena`` (x, y in
metres as the world has them, z up).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

SCENE_SCHEMA = "foxglove.SceneUpdate"
SCENE_TOPIC = "/foxglove/arena"
FRAME = "arena"
SCHEMA_FILE = Path(__file__).parent / "schemas" / "foxglove.SceneUpdate.json"
BAR_COLOURS = {"executing": "#16a34a", "waiting": "#dc2626", "idle": "#2563eb"}  # as the page draws them


@lru_cache(maxsize=1)
def scene_schema() -> bytes:
    """Foxglove's published JSON schema of ``foxglove.SceneUpdate``, byte for byte."""
    return SCHEMA_FILE.read_bytes()


def stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def colour(hexa: str, a: float = 1.0) -> dict:
    """``#rrggbb`` (or ``#rgb``) -> Foxglove's Color (0..1)."""
    h = hexa.lstrip("#")
    if len(h) == 3:
        h = "".join(c * 2 for c in h)
    try:
        r, g, b = (int(h[i : i + 2], 16) / 255 for i in (0, 2, 4))
    except (ValueError, IndexError):
        r, g, b = 0.5, 0.5, 0.5
    return {"r": r, "g": g, "b": b, "a": a}


def pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> dict:
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
    }


def _text(x: float, y: float, z: float, text: str, size: float = 12.0) -> dict:
    return {
        "pose": pose(x, y, z),
        "billboard": True,
        "font_size": size,
        "scale_invariant": True,
        "color": colour("#111111"),
        "text": text,
    }


def arena_entity(arena: dict, t_ns: int) -> dict:
    """The walls (a square of side 2 x half_size) and the marks."""
    h = float(arena.get("half_size", 1.0))
    corners = [{"x": sx * h, "y": sy * h, "z": 0.0} for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    marks = arena.get("marks", [])
    return {
        "timestamp": stamp(t_ns),
        "frame_id": FRAME,
        "id": "arena",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
        "lines": [
            {
                "type": 1,
                "pose": pose(0.0, 0.0),
                "thickness": 0.03,
                "scale_invariant": False,
                "points": corners,
                "color": colour("#333333"),
                "colors": [],
                "indices": [],
            }
        ],
        "spheres": [
            {
                "pose": pose(m["x"], m["y"], 0.07),
                "size": {"x": 0.14, "y": 0.14, "z": 0.14},
                "color": colour(m.get("colour", "#888888")),
            }
            for m in marks
        ],
        "texts": [_text(m["x"], m["y"], 0.25, str(m.get("label", "")), 11.0) for m in marks],
    }


def robot_entity(rid: str, p: dict, t_ns: int, state: str = "executing") -> dict:
    """One robot: a disc of its radius, an arrow along its heading, its name. ``p``: {x, y, yaw, r}."""
    r = float(p.get("r", 0.1))
    x, y, yaw = float(p["x"]), float(p["y"]), float(p.get("yaw", 0.0))
    c = colour(BAR_COLOURS.get(state, "#6b7280"))
    return {
        "timestamp": stamp(t_ns),
        "frame_id": FRAME,
        "id": f"robot/{rid}",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "robot", "value": rid}, {"key": "tick", "value": str(p.get("tick", ""))}],
        "cylinders": [
            {
                "pose": pose(x, y, 0.05),
                "size": {"x": 2 * r, "y": 2 * r, "z": 0.1},
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": c,
            }
        ],
        "arrows": [
            {
                "pose": pose(x, y, 0.11, yaw),
                "shaft_length": 1.2 * r,
                "shaft_diameter": 0.03,
                "head_length": 0.6 * r,
                "head_diameter": 0.08,
                "color": colour("#000000"),
            }
        ],
        "texts": [_text(x, y, 0.3, rid)],
    }


def scene_update(poses: dict[str, dict], arena: dict, t_ns: int, states: dict[str, str] | None = None) -> dict:
    """The whole scene at ``t_ns`` (wall-clock ns, as the message's log time): arena + every robot."""
    states = states or {}
    return {
        "deletions": [],
        "entities": [arena_entity(arena, t_ns)]
        + [robot_entity(rid, p, t_ns, states.get(rid, "executing")) for rid, p in sorted(poses.items())],
    }


def encode(update: dict) -> bytes:
    return json.dumps(update, separators=(",", ":")).encode()
