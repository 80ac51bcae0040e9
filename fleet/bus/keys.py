"""Key expressions of DESIGN.md. Nobody formats a Zenoh key by hand anywhere else.

Every key lives under ``flexmlfd/<fleet>/``. Each kind of feature has its own key space, so a
subscriber to one kind never sees another.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "flexmlfd"
_CHUNK = re.compile(r"^[A-Za-z0-9_\-.]+$")
FEATURE_KINDS = ("private", "shared", "calculated")
ROLES = ("robot", "lci", "policy", "teacher", "recorder", "clock", "launcher", "gui")


class KeyError_(ValueError):
    """A name that cannot be a key chunk (empty, or with '/', '*', '$', '?', '#', spaces)."""


def check_chunk(value: str, what: str) -> str:
    if not isinstance(value, str) or not _CHUNK.match(value):
        raise KeyError_(f"{what} {value!r} cannot be used in a Zenoh key: use letters, digits, '_', '-', '.'")
    return value


@dataclass(frozen=True)
class Keys:
    """All key expressions of one fleet."""

    fleet: str

    def __post_init__(self) -> None:
        check_chunk(self.fleet, "fleet name")
        object.__setattr__(self, "_robot_of", {})  # key -> robot id: asked for every message received

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.fleet}"

    def all(self) -> str:
        return f"{self.prefix}/**"

    # robot -> LCI / teammates
    def state(self, rid: str, kind: str) -> str:
        if kind not in ("private", "calculated"):
            raise ValueError(f"state kind {kind!r}: per-tick state messages are 'private' or 'calculated'")
        return f"{self.prefix}/robot/{check_chunk(rid, 'robot id')}/state/{kind}"

    def shared(self, rid: str, feature: str) -> str:
        return f"{self.prefix}/robot/{check_chunk(rid, 'robot id')}/state/shared/{check_chunk(feature, 'feature')}"

    def private_any(self, rid: str = "*") -> str:
        """robot/<rid>/state/private with a wildcard allowed (the router's read fence names it)."""
        return f"{self.prefix}/robot/{rid}/state/private"

    def public(self) -> list[str]:
        """Every key expression except the robots' private state: what every member of a fleet may read
        (DESIGN.md: private features never leave the robot-LCI pair, and the session recorder)."""
        p = self.prefix
        return [self.shared_any("*"), f"{p}/robot/*/state/calculated", self.pose("*"), f"{p}/robot/*/action",
                self.status("*"), self.handover("*", "*"), f"{p}/lci/**", f"{p}/policy/**", self.clock(),
                f"{p}/clock/**", f"{p}/alive/**"]

    def shared_any(self, rid: str = "*") -> str:
        return f"{self.prefix}/robot/{rid}/state/shared/*"

    def pose(self, rid: str = "*") -> str:
        return f"{self.prefix}/robot/{rid}/pose"

    def handover(self, sender: str = "*", to: str = "*") -> str:
        """robot -> teammate: an object passed from one robot's world into another's."""
        return f"{self.prefix}/robot/{sender}/handover/{to}"

    def action(self, rid: str) -> str:
        return f"{self.prefix}/robot/{check_chunk(rid, 'robot id')}/action"

    def status(self, rid: str = "*") -> str:
        return f"{self.prefix}/robot/{rid}/status"

    # LCI <-> teachers
    def request(self, rid: str = "*") -> str:
        return f"{self.prefix}/lci/{rid}/request"

    def demonstration(self, rid: str) -> str:
        return f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/demonstration"

    def correction(self, rid: str) -> str:
        return f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/correction"

    def undo(self, rid: str) -> str:
        return f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/undo"

    def mode(self, rid: str) -> str:
        return f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/mode"

    def event(self, rid: str = "*") -> str:
        return f"{self.prefix}/lci/{rid}/event"

    # LCI <-> policy service
    def policy_query(self, pid: str = "*") -> str:
        return f"{self.prefix}/policy/{pid}/query"

    def policy_train(self, pid: str = "*") -> str:
        return f"{self.prefix}/policy/{pid}/train"

    # time
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    def teacher_tick(self, tid: str = "*") -> str:
        """A simulated teacher's 'done with tick t' (lockstep barrier input of the clock)."""
        return f"{self.prefix}/clock/teacher/{tid}"

    # liveliness
    def alive(self, role: str = "*", ident: str = "*") -> str:
        if role != "*" and role not in ROLES:
            raise ValueError(f"liveliness role {role!r}: choose from {ROLES}")
        return f"{self.prefix}/alive/{role}/{ident}"

    # parsing
    def parse(self, key: str) -> list[str]:
        """Chunks of ``key`` after the fleet prefix; raises ValueError if the key is not this fleet's."""
        key = str(key)
        head = self.prefix + "/"
        if not key.startswith(head):
            raise ValueError(f"key {key!r} is not under {head!r}")
        return key[len(head):].split("/")

    def robot_of(self, key: str) -> str:
        """The robot id in robot/<rid>/..., lci/<rid>/... or policy/<pid>/..."""
        cache = self._robot_of
        rid = cache.get(key)
        if rid is None:
            rid = self.parse(key)[1]
            if len(cache) < 4096:  # a fleet has few keys; a stream of odd ones must not grow it forever
                cache[key] = rid
        return rid

    def rebase(self, key: str, to: "Keys") -> str:
        """The same key under another fleet's prefix (a replay that must not collide with a live fleet)."""
        return f"{to.prefix}/" + "/".join(self.parse(key))

    def kind_of(self, key: str) -> str:
        """private | shared | calculated | control, for the session log's per-kind counts."""
        parts = self.parse(key)
        if len(parts) >= 4 and parts[0] == "robot" and parts[2] == "state":
            return parts[3]
        return "control"


def fleet_of(key: str) -> str:
    """The fleet name of a key under ``flexmlfd/<fleet>/``; ValueError if the key is not a fleet's."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT or not _CHUNK.match(parts[1]):
        raise ValueError(f"key {key!r} is not under {ROOT}/<fleet>/")
    return parts[1]
