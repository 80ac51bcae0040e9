"""Task configuration: one TOML file per task, in the spirit of the paper's XML file.

``load_config(path, overrides)`` parses and checks every section; a bad file raises ``ConfigError``
whose message names the file, the key and the value. This module knows no robot platform and no task
rules (so `lci/` and `policy_service/` may use it); ``fleet.validate`` holds a config to its domain
and to the learning side before any process starts.

Each section's model is in ``fleet.config_sections``; here is ``Config`` (the sections together, the
checks that span them, and what is derived: robot ids, policy ids, each robot's space), the shipped
configs found by name, loading with overrides, and ``--set`` parsing.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError, model_validator

from fleet.config_sections import (
    ClockSection,
    Feature,
    FleetSection,
    GuiSection,
    LciSection,
    LogSection,
    PolicySection,
    RobotEntry,
    RobotsSection,
    Space,
    Strict,
    SupervisionSection,
    TeacherEntry,
    TeacherSection,
    ZenohSection,
)
from fleet.domains import DomainError, find_config, shipped_config_names


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names where it came from."""


class Config(Strict):
    fleet: FleetSection
    robots: RobotsSection
    policy: PolicySection = PolicySection()
    features: list[Feature] = []  # the default space: robots without a space of their own
    actions: list[str] = []
    spaces: dict[str, Space] = {}  # heterogeneous fleets: named state and action sets
    teacher: TeacherSection = TeacherSection()
    clock: ClockSection = ClockSection()
    log: LogSection = LogSection()
    lci: LciSection = LciSection()
    gui: GuiSection = GuiSection()
    zenoh: ZenohSection = ZenohSection()
    supervision: SupervisionSection = SupervisionSection()
    world: dict[str, Any] = {}  # platform / world parameters, checked by sim/
    task: dict[str, Any] = {}  # task parameters, checked by the task

    @model_validator(mode="after")
    def _unique(self) -> Config:
        for where, feats, acts in [("", self.features, self.actions)] + [
            (f"spaces.{n}.", s.features, s.actions) for n, s in self.spaces.items()
        ]:
            names = [f.name for f in feats]
            dup = {n for n in names if names.count(n) > 1}
            if dup:
                raise ValueError(f"{where}features: {sorted(dup)} listed twice")
            if len(set(acts)) != len(acts):
                raise ValueError(f"{where}actions: {acts} has duplicates")
        ids = [r.id for r in self.robot_entries()]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robots: duplicate ids in {ids}")
        for r in self.robot_entries():
            if r.space is not None and r.space not in self.spaces:
                raise ValueError(
                    f"robots: robot {r.id!r} space = {r.space!r}: no such space; spaces are {sorted(self.spaces)}"
                )
            name = self.space_of(r.id)
            if name == "default" and (not self.features or len(self.actions) < 2):
                raise ValueError(
                    f"robot {r.id!r} has no space of its own, so the top-level features (at least "
                    f"one) and actions (at least two) are needed; got {len(self.features)} features, "
                    f"actions {self.actions}"
                )
        spaces_of: dict[str, set[str]] = {}
        for rid in ids:
            spaces_of.setdefault(self.policy_id(rid), set()).add(self.space_of(rid))
        for pid, names in spaces_of.items():
            if len(names) > 1:
                raise ValueError(
                    f"robots: policy {pid!r} is learned by robots of different spaces {sorted(names)}; "
                    f"one policy needs one state and action set"
                )
        return self

    # ---------------------------------------------------------- derived
    def robot_entries(self) -> list[RobotEntry]:
        if self.robots.entries:
            return list(self.robots.entries)
        return [
            RobotEntry(id=f"{self.robots.id_prefix}{i + 1}", platform=self.robots.platform)
            for i in range(self.robots.count)
        ]

    @property
    def robot_ids(self) -> list[str]:
        return [r.id for r in self.robot_entries()]

    def policy_id(self, rid: str) -> str:
        for r in self.robot_entries():
            if r.id == rid:
                if r.policy:
                    return r.policy
                return "common" if self.policy.mode == "common" else rid
        raise ConfigError(f"robot id {rid!r} is not in this config's robots {self.robot_ids}")

    @property
    def policy_ids(self) -> list[str]:
        return sorted({self.policy_id(r) for r in self.robot_ids})

    @property
    def policy_kind(self) -> str:
        """ "individual" (a policy per robot), "common" (one for all) or "groups" (robots' entries name
        policy groups that are neither): what a summary reports as its ``policy``."""
        pids = [self.policy_id(r) for r in self.robot_ids]
        if len(set(pids)) == len(pids) and all(p == r for p, r in zip(pids, self.robot_ids)):
            return "individual"
        if len(set(pids)) == 1 and len(pids) > 1:
            return "common"
        return "groups" if any(e.policy for e in self.robot_entries()) else self.policy.mode

    def space_of(self, rid: str) -> str:
        """The name of robot ``rid``'s state and action set ("default": the top-level ones)."""
        for r in self.robot_entries():
            if r.id == rid:
                if r.space:
                    return r.space
                return r.platform if r.platform in self.spaces else "default"
        raise ConfigError(f"robot id {rid!r} is not in this config's robots {self.robot_ids}")

    def for_robot(self, rid: str) -> Config:
        """This config as robot ``rid`` sees it: its own space as the top-level features and actions."""
        name = self.space_of(rid)
        if name == "default":
            return self
        sp = self.spaces[name]
        return self.model_copy(update={"features": list(sp.features), "actions": list(sp.actions)})

    def for_policy(self, pid: str) -> Config:
        """The config of any robot that learns into policy ``pid`` (they share one space)."""
        for rid in self.robot_ids:
            if self.policy_id(rid) == pid:
                return self.for_robot(rid)
        raise ConfigError(f"policy {pid!r} is not learned by any robot of {self.robot_ids}")

    @property
    def heterogeneous(self) -> bool:
        return len({self.space_of(r) for r in self.robot_ids}) > 1

    def features_of(self, kind: str) -> list[Feature]:
        return [f for f in self.features if f.kind == kind]

    @property
    def feature_names(self) -> list[str]:
        return [f.name for f in self.features]

    def index_of(self, rid: str) -> int:
        return self.robot_ids.index(rid)

    def start_time(self, rid: str) -> float:
        """Simulated time at which robot ``rid`` joins the fleet (robots.stagger_s; 0 for all by default)."""
        return self.index_of(rid) * self.robots.stagger_s

    @property
    def all_started_s(self) -> float:
        return max((self.start_time(r) for r in self.robot_ids), default=0.0)

    # ---------------------------------------------------------- the teachers
    def teacher_entries(self) -> list[TeacherEntry]:
        """Every teacher of the session in rank order (the allocation's order), each with its kind: the
        ``teacher.team`` list, or ``teacher.count`` of ``teacher.kind`` (one: "sim", the simulated
        teacher, or "main", the one person at the page; more: sim1..simN or person1..personN)."""
        t = self.teacher
        if t.team:
            return [e if e.kind else e.model_copy(update={"kind": t.kind}) for e in t.team]
        if t.count == 1:
            return [TeacherEntry(id="sim" if t.kind == "simulated" else "main", kind=t.kind)]
        prefix = "sim" if t.kind == "simulated" else "person"
        return [TeacherEntry(id=f"{prefix}{i + 1}", kind=t.kind) for i in range(t.count)]

    @property
    def teacher_ids(self) -> list[str]:
        return [e.id for e in self.teacher_entries()]

    @property
    def simulated_teachers(self) -> list[str]:
        """The simulated teachers' ids: each a ``flexmlfd teacher`` process, waited for in lockstep."""
        return [e.id for e in self.teacher_entries() if e.kind == "simulated"]

    @property
    def team(self) -> bool:
        """More than one teacher, or a team listed entry by entry: people are role teacher/<id> pages."""
        return bool(self.teacher.team) or self.teacher.count > 1

    @property
    def people(self) -> list[str]:
        """The ids of the people who teach (each at a page of their own)."""
        return [e.id for e in self.teacher_entries() if e.kind == "human"]

    def teacher_for(self, tid: str) -> TeacherSection:
        """``[teacher]`` as teacher ``tid`` has it: the section with its entry's own settings."""
        for e in self.teacher_entries():
            if e.id == tid:
                own = {k: v for k, v in e.model_dump().items() if v is not None and k not in ("id", "port")}
                return self.teacher.model_copy(update=own)
        raise ConfigError(f"teacher id {tid!r} is not one of this session's teachers {self.teacher_ids}")


def _format(exc: ValidationError, source: str, raw: dict) -> str:
    lines = []
    for err in exc.errors():
        loc = err.get("loc", ())
        key = ".".join(str(p) for p in loc) or "(top level)"
        value = err.get("input")
        shown = repr(value) if not isinstance(value, dict) or len(repr(value)) < 120 else "{...}"
        lines.append(f"{source}: {key} = {shown}: {err.get('msg')}")
    return "\n".join(lines)


def parse_config(raw: dict, source: str = "<config>") -> Config:
    try:
        cfg = Config.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(_format(exc, source, raw)) from None
    return cfg


SHIPPED = Path(__file__).parent / "configs"  # the configs of the shipped domains (package data)


def shipped_configs() -> list[str]:
    """The names of the configs every installed domain ships (``flexmlfd run NAME``)."""
    return shipped_config_names()


def config_path(path: str | Path) -> Path:
    """A config file by path, or one an installed domain ships by name (``beacon_homing`` or
    ``beacon_homing.toml``; fleet.domains.find_config)."""
    p = Path(path)
    if p.exists() or len(p.parts) != 1:
        return p
    try:
        found = find_config(p.name)
    except DomainError as exc:
        raise ConfigError(str(exc)) from None
    if found is not None:
        return found
    raise ConfigError(
        f"config {str(p)!r}: no such file, and no installed domain ships a config of that name "
        f"(shipped: {', '.join(shipped_configs())})"
    )


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> Config:
    """Read and validate ``path`` (a file, or a shipped config's name); ``overrides`` maps dotted keys
    ("robots.count") to values."""
    p = config_path(path)
    try:
        text = p.read_text()
        raw = json.loads(text) if p.suffix == ".json" else tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(p)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{p}: not valid {'JSON' if p.suffix == '.json' else 'TOML'}: {exc}") from None
    for dotted, value in (overrides or {}).items():
        node = raw
        parts = dotted.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return parse_config(raw, str(p))


def parse_sets(items: list[str]) -> dict:
    """--set KEY=VALUE pairs; the value is JSON if it parses (7, 0.5, true, "x"), else a plain string."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. robots.count=7")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out
