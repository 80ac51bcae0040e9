"""Task configuration: one TOML file per task, in the spirit of the paper's XML file.

``load_config(path, overrides)`` parses and validates everything before any process starts; a bad
file raises ``ConfigError`` whose message names the file, the key and the value. This module knows
no robot platform and no task rules (so `lci/` and `policy_service/` may use it); the launcher checks
the config against the platform registry of `sim/` and the task registry of `fleet/tasks/` as well.
"""
from __future__ import annotations

import importlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from fleet.bus.keys import check_chunk
from fleet.bus.messages import MODES


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names where it came from."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class FleetSection(_Strict):
    name: str
    task: str
    seed: int = 1

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        check_chunk(v, "fleet name")
        return v


class RobotEntry(_Strict):
    id: str
    platform: str
    policy: str | None = None  # policy group; default: own id (individual) or "common"
    space: str | None = None  # its features and actions: spaces.<name>; default: the space named
    # like its platform if there is one, else the top-level features and actions

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        check_chunk(v, "robot id")
        return v


class RobotsSection(_Strict):
    count: int = Field(default=0, ge=0, le=1000)
    platform: str = "wheeled"
    id_prefix: str = "robot"
    entries: list[RobotEntry] = []
    stagger_s: float = Field(default=0.0, ge=0)  # robot k (0-based) joins at k x stagger_s simulated seconds

    @model_validator(mode="after")
    def _one(self) -> RobotsSection:
        if not self.count and not self.entries:
            raise ValueError("give robots.count (with robots.platform) or a robots.entries of {id, platform}")
        if self.count and self.entries:
            raise ValueError(f"robots.count = {self.count} and robots.entries ({len(self.entries)} robots) are both "
                             "given; a fleet listed robot by robot cannot be resized with robots.count or --robots")
        return self


class PolicySection(_Strict):
    mode: Literal["individual", "common"] = "individual"
    classifier: str = "policy_service.classifiers.CalibratedSVC"
    params: dict[str, Any] = {}
    dist_multiplier: float = Field(default=3.0, gt=0)
    conf_no_error: float = Field(default=0.5, ge=0, le=1)
    min_points: int = Field(default=10, ge=1)  # fewer points: every step is a request
    cv_folds: int = Field(default=3, ge=2)
    thresholds: Literal["action", "boundary", "precision"] = "action"  # tau_conf per action, per decision
    #   boundary, or per action the lowest confidence above which held-out answers are right often enough
    max_error: float = Field(default=0.1, gt=0, lt=1)  # thresholds = "precision": the error rate allowed above tau
    discrete_novelty: bool = False  # d_NN with a discrete feature's unit step as long as a real feature's range
    symmetries: list[dict[str, Any]] = []  # exchangeable feature groups / mirrors (policy_service/symmetry.py)
    onehot: list[str] = []  # discrete features the classifier sees as one indicator per value (an id)

    @field_validator("classifier")
    @classmethod
    def _dotted(cls, v: str) -> str:
        if "." not in v:
            raise ValueError(f"{v!r} is not a dotted path module.Class")
        return v


class Feature(_Strict):
    name: str
    kind: Literal["private", "shared", "calculated"]
    type: Literal["real", "discrete", "bool"] = "real"
    min: float
    max: float

    @model_validator(mode="after")
    def _range(self) -> Feature:
        check_chunk(self.name, "feature name")
        if not (math.isfinite(self.min) and math.isfinite(self.max)) or self.max <= self.min:
            raise ValueError(f"feature {self.name!r}: range [{self.min}, {self.max}] is empty")
        return self


class Space(_Strict):
    """A state and action set: the robots of one platform (or any group) may use their own."""
    features: list[Feature] = Field(min_length=1)
    actions: list[str] = Field(min_length=2)


class TeacherSection(_Strict):
    kind: Literal["simulated", "human"] = "simulated"
    demo_response_s: float = Field(default=2.0, ge=0)
    correction_response_s: float = Field(default=2.0, ge=0)
    selection: str = "fifo"
    correct: bool = True
    # a teacher closer to a person (defaults: the papers' constant-time oracle)
    response: Literal["constant", "lognormal"] = "constant"  # lognormal: median = the *_response_s above
    response_sigma: float = Field(default=0.5, ge=0, le=3)  # sigma of log(response time), lognormal only
    switch_cost_s: float = Field(default=0.0, ge=0)  # added when the teacher turns to another robot
    miss_probability: float = Field(default=0.0, ge=0, le=1)  # chance of not noticing a wrong action, per look
    settle_radius: float = Field(default=0.1, gt=0)  # settle_most: states this close (range-scaled) are neighbours
    # the LCI's modes as the papers' teacher uses them: a robot that has shown it knows the task is switched
    # to autonomous (it asks no more; the teacher corrects its wrong actions), and back to CBA if it errs often
    autonomy_after: int = Field(default=0, ge=0)  # quiet episodes in a row before the switch (0: never)
    autonomy_requests: int = Field(default=0, ge=0)  # quiet: at most this many requests, no correction
    cba_after: int = Field(default=0, ge=0)  # corrections of an autonomous robot in one episode: back to cba (0: never)
    mode_response_s: float = Field(default=2.0, ge=0)  # simulated seconds per mode switch (one click)


class ClockSection(_Strict):
    mode: Literal["lockstep", "wall"] = "lockstep"
    tick_s: float = Field(default=0.25, gt=0, le=5)
    max_training_s: float = Field(default=14400.0, gt=0)
    max_episode_s: float = Field(default=240.0, gt=0)
    clean_episodes: int = Field(default=1, ge=1)  # learned: this many episodes in a row with no request, no correction
    autonomy_window_s: float = Field(default=30.0, gt=0)
    peer_timeout_s: float = Field(default=20.0, gt=0)
    # before tick 0: how long the clock waits for the whole fleet (0: 6 x peer_timeout_s + 2 s per process);
    # then the run ends naming who is missing and why (fleet/launch/formation.py)
    form_timeout_s: float = Field(default=0.0, ge=0)
    speed: float = Field(default=1.0, gt=0, le=100)  # wall mode: simulated seconds per wall second


class GuiSection(_Strict):
    host: str = "127.0.0.1"  # bind address of the teacher's web page; 0.0.0.0 to serve other hosts
    port: int = Field(default=8080, ge=0, le=65535)  # 0: any free port
    ack_timeout_s: float = Field(default=5.0, gt=0)  # how long a click waits for the LCI's acknowledgement


class LogSection(_Strict):
    dir: str = "logs"


class LciSection(_Strict):
    initial_mode: str = "cba"

    @field_validator("initial_mode")
    @classmethod
    def _mode(cls, v: str) -> str:
        if v not in MODES:
            raise ValueError(f"{v!r}: choose from {', '.join(MODES)}")
        return v


class SupervisionSection(_Strict):
    # `flexmlfd run` restarts a process that dies, at most max_restarts times in any restart_period_s
    # seconds of wall time (per process); one that dies more often than that ends the run
    max_restarts: int = Field(default=5, ge=0)
    restart_period_s: float = Field(default=60.0, gt=0)


class ZenohSection(_Strict):
    # `flexmlfd run`'s children; "auto": peers for small fleets, clients of the launcher as router for
    # large ones (fleet.bus.zconfig.fleet_mode)
    mode: Literal["auto", "peer", "client", "router"] = "auto"
    connect: list[str] = []
    listen: list[str] = []
    multicast: bool = False


class Config(_Strict):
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
                (f"spaces.{n}.", s.features, s.actions) for n, s in self.spaces.items()]:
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
                raise ValueError(f"robots: robot {r.id!r} space = {r.space!r}: no such space; "
                                 f"spaces are {sorted(self.spaces)}")
            name = self.space_of(r.id)
            if name == "default" and (not self.features or len(self.actions) < 2):
                raise ValueError(f"robot {r.id!r} has no space of its own, so the top-level features (at least "
                                 f"one) and actions (at least two) are needed; got {len(self.features)} features, "
                                 f"actions {self.actions}")
        spaces_of: dict[str, set[str]] = {}
        for rid in ids:
            spaces_of.setdefault(self.policy_id(rid), set()).add(self.space_of(rid))
        for pid, names in spaces_of.items():
            if len(names) > 1:
                raise ValueError(f"robots: policy {pid!r} is learned by robots of different spaces {sorted(names)}; "
                                 f"one policy needs one state and action set")
        return self

    # ---------------------------------------------------------- derived
    def robot_entries(self) -> list[RobotEntry]:
        if self.robots.entries:
            return list(self.robots.entries)
        return [RobotEntry(id=f"{self.robots.id_prefix}{i + 1}", platform=self.robots.platform)
                for i in range(self.robots.count)]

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
        """"individual" (a policy per robot), "common" (one for all) or "groups" (robots' entries name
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


def check_classifier(cfg: Config, source: str = "<config>"):
    """Import the configured classifier and make one with policy.params, as the policy service will: it
    must take those parameters and offer ``predict_proba`` (kept out of parse_config so robots need not
    import sklearn). Returns the class."""
    try:
        cls = resolve_dotted(cfg.policy.classifier)
    except ConfigError as exc:
        raise ConfigError(f"{source}: policy.classifier = {cfg.policy.classifier!r}: {exc}") from None
    if not hasattr(cls, "predict_proba"):  # said first: other parameters would not make it usable
        raise ConfigError(f"{source}: policy.classifier = {cfg.policy.classifier!r}: it has no predict_proba: CBA "
                          "needs a confidence; choose one that has (e.g. policy_service.classifiers.CalibratedSVC)")
    from policy_service.classifiers import make_classifier

    try:
        make_classifier(cfg.policy.classifier, cfg.policy.params)
    except ValueError as exc:
        raise ConfigError(f"{source}: policy.classifier = {cfg.policy.classifier!r} with policy.params = "
                          f"{cfg.policy.params}: {exc}") from None
    return cls


SHIPPED = Path(__file__).parent / "configs"  # the shipped task configs (package data), found by name


def shipped_configs() -> list[str]:
    return sorted(p.stem for p in SHIPPED.glob("*.toml"))


def config_path(path: str | Path) -> Path:
    """A config file by path, or a shipped one by name (``beacon_homing`` or ``beacon_homing.toml``)."""
    p = Path(path)
    if p.exists() or len(p.parts) != 1:
        return p
    shipped = SHIPPED / (p.name if p.suffix else p.name + ".toml")
    if shipped.exists():
        return shipped
    raise ConfigError(f"config {str(p)!r}: no such file, and no shipped config of that name "
                      f"(shipped: {', '.join(shipped_configs())})")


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


def resolve_dotted(path: str):
    """Import ``pkg.module.Name``; ConfigError if it cannot be found."""
    mod_name, _, attr = path.rpartition(".")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ConfigError(f"cannot import module {mod_name!r} ({exc})") from None
    try:
        return getattr(mod, attr)
    except AttributeError:
        raise ConfigError(f"module {mod_name!r} has no {attr!r}") from None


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
