"""Key expressions of DESIGN.md, each with the message it carries. Nobody formats a Zenoh key by hand
anywhere else, and nobody names a key and its message type apart: every key is a ``Topic``, a string
that knows its ``schema`` (what is put on it, or what a query to it sends) and, for a queryable, its
``reply``; ``fleet.bus.node.Node`` takes topics.

Every key lives under ``flexmlfd/<fleet>/``. Each kind of feature has its own key space, so a
subscriber to one kind never sees another.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from fleet.bus import messages as m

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


class Topic(str):
    """A key expression (a plain ``str`` wherever one is expected) with the message it carries."""

    schema: type[m.Msg] | None
    reply: type[m.Msg] | None

    def __new__(cls, key: str, schema: type[m.Msg] | None = None, reply: type[m.Msg] | None = None) -> Topic:
        t = super().__new__(cls, key)
        t.schema, t.reply = schema, reply
        return t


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
        return Topic(f"{self.prefix}/robot/{check_chunk(rid, 'robot id')}/state/{kind}", m.FeatureValues)

    def shared(self, rid: str, feature: str) -> str:
        return Topic(
            f"{self.prefix}/robot/{check_chunk(rid, 'robot id')}/state/shared/{check_chunk(feature, 'feature')}",
            m.SharedFeature,
        )

    def private_any(self, rid: str = "*") -> str:
        """robot/<rid>/state/private with a wildcard allowed (the router's read fence names it)."""
        return f"{self.prefix}/robot/{rid}/state/private"

    def public(self) -> list[str]:
        """Every key expression except the robots' private state: what every member of a fleet may read
        (DESIGN.md: private features never leave the robot-LCI pair, and the session recorder)."""
        p = self.prefix
        return [
            self.shared_any("*"),
            f"{p}/robot/*/state/calculated",
            self.pose("*"),
            f"{p}/robot/*/action",
            self.status("*"),
            self.handover("*", "*"),
            f"{p}/lci/**",
            f"{p}/policy/**",
            self.clock(),
            f"{p}/clock/**",
            f"{p}/alive/**",
        ]

    def shared_any(self, rid: str = "*") -> str:
        return Topic(f"{self.prefix}/robot/{rid}/state/shared/*", m.SharedFeature, m.SharedFeature)  # get: a plain read

    def pose(self, rid: str = "*") -> str:
        return Topic(f"{self.prefix}/robot/{rid}/pose", m.Pose)

    def handover(self, sender: str = "*", to: str = "*") -> str:
        """robot -> teammate: an object passed from one robot's world into another's."""
        return Topic(f"{self.prefix}/robot/{sender}/handover/{to}", m.Handover)

    def action(self, rid: str) -> str:
        return Topic(f"{self.prefix}/robot/{check_chunk(rid, 'robot id')}/action", m.ActionCommand)

    def status(self, rid: str = "*") -> str:
        return Topic(f"{self.prefix}/robot/{rid}/status", m.RobotStatus)

    # LCI <-> teachers
    def request(self, rid: str = "*") -> str:
        return Topic(f"{self.prefix}/lci/{rid}/request", m.DemoRequest)

    def demonstration(self, rid: str) -> str:
        return Topic(f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/demonstration", m.Demonstration, m.Ack)

    def correction(self, rid: str) -> str:
        return Topic(f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/correction", m.Correction, m.Ack)

    def undo(self, rid: str) -> str:
        return Topic(f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/undo", m.Undo, m.Ack)

    def mode(self, rid: str) -> str:
        return Topic(f"{self.prefix}/lci/{check_chunk(rid, 'robot id')}/mode", m.ModeChange, m.Ack)

    def commands(self, rid: str = "*") -> list[str]:
        """The teacher's command keys of robot ``rid`` (a wildcard allowed: the router's ACL names them)."""
        return [f"{self.prefix}/lci/{rid}/{kind}" for kind in ("demonstration", "correction", "undo", "mode")]

    def robot_tree(self, rid: str) -> str:
        """Everything a robot process may put: robot/<rid>/** (the router's ACL)."""
        return f"{self.prefix}/robot/{check_chunk(rid, 'robot id')}/**"

    def event(self, rid: str = "*") -> str:
        return Topic(f"{self.prefix}/lci/{rid}/event", m.LciEvent)

    # LCI <-> policy service
    def policy_query(self, pid: str = "*") -> str:
        return Topic(f"{self.prefix}/policy/{pid}/query", m.PolicyQuery, m.PolicyReply)

    def policy_train(self, pid: str = "*") -> str:
        return Topic(f"{self.prefix}/policy/{pid}/train", m.TrainRequest, m.TrainReply)

    def policy_model(self, pid: str = "*") -> str:
        """policy service -> the LCIs of a shared policy: its model after each fit (``policy.shared_replica``)."""
        return Topic(f"{self.prefix}/policy/{pid}/model", m.PolicyModel)

    # time
    def clock(self) -> str:
        return Topic(f"{self.prefix}/clock", m.ClockTick)

    def teacher_tick(self, tid: str = "*") -> str:
        """A simulated teacher's 'done with tick t' (lockstep barrier input of the clock)."""
        return Topic(f"{self.prefix}/clock/teacher/{tid}", m.TeacherTick)

    # liveliness
    def episode_end(self, tid: str = "*") -> str:
        """A teacher's "this episode is done" (a person's, at the page): the clock ends the episode."""
        return Topic(f"{self.prefix}/clock/teacher/{tid}/episode_end", m.EpisodeEnd)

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
        return key[len(head) :].split("/")

    def robot_of(self, key: str) -> str:
        """The robot id in robot/<rid>/..., lci/<rid>/... or policy/<pid>/..."""
        cache = self._robot_of
        rid = cache.get(key)
        if rid is None:
            rid = self.parse(key)[1]
            if len(cache) < 4096:  # a fleet has few keys; a stream of odd ones must not grow it forever
                cache[key] = rid
        return rid

    def rebase(self, key: str, to: Keys) -> str:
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
