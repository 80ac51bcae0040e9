"""The sections of a task config, each a strict pydantic model (unknown keys refused) with its defaults
and bounds: ``[fleet]``, ``[robots]`` (and its entries), ``[policy]``, a feature, a space (a state and
action set), ``[teacher]``, ``[clock]``, ``[gui]``, ``[log]``, ``[lci]``, ``[supervision]``, ``[zenoh]``.
``fleet.config.Config`` puts them together and checks what spans sections. Like ``fleet.config``, this
knows no robot platform and no task rules.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from fleet.bus.keys import check_chunk
from fleet.bus.messages import MODES


class Strict(BaseModel):
    """A section: unknown keys are refused (a typo is an error, not a default)."""

    model_config = ConfigDict(extra="forbid")


class FleetSection(Strict):
    name: str
    task: str
    seed: int = 1

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        check_chunk(v, "fleet name")
        return v


class RobotEntry(Strict):
    id: str
    platform: str
    policy: str | None = None  # policy group; default: own id (individual) or "common"
    space: str | None = None  # its features and actions: spaces.<name>; default: the space named
    # like its platform if there is one, else the top-level features and actions
    external: bool = False  # run by a program outside flexmlfd (docs/robot-contract.md): `run` starts no
    # robot process for it, writes OUT/external-<id>.json (endpoint, token) and waits for it like any other

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        check_chunk(v, "robot id")
        return v


class RobotsSection(Strict):
    count: int = Field(default=0, ge=0, le=1000)
    platform: str = "wheeled"
    id_prefix: str = "robot"
    entries: list[RobotEntry] = []
    stagger_s: float = Field(default=0.0, ge=0)  # robot k (0-based) joins at k x stagger_s simulated seconds
    external: list[str] = []  # ids of robots run by programs outside flexmlfd (as an entry's external = true;
    # `run --external-robot ID`)

    @model_validator(mode="after")
    def _one(self) -> RobotsSection:
        if not self.count and not self.entries:
            raise ValueError("give robots.count (with robots.platform) or a robots.entries of {id, platform}")
        if self.count and self.entries:
            raise ValueError(
                f"robots.count = {self.count} and robots.entries ({len(self.entries)} robots) are both "
                "given; a fleet listed robot by robot cannot be resized with robots.count or --robots"
            )
        return self


class PolicySection(Strict):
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
    replica: bool = True  # an LCI decides with a copy of its individual policy (each train reply carries it)
    # and with a copy of its shared (common, group) policy, which the policy service puts after each fit
    # (policy/<pid>/model); with replica = false every decision is a query either way
    shared_replica: bool = True

    @field_validator("classifier")
    @classmethod
    def _dotted(cls, v: str) -> str:
        if "." not in v:
            raise ValueError(f"{v!r} is not a dotted path module.Class")
        return v


class Feature(Strict):
    name: str
    kind: Literal["private", "shared", "calculated"]
    type: Literal["real", "discrete", "bool"] = "real"
    min: float
    max: float
    unit: str | None = None  # if given, it must be the unit the robot's platform declares (checked with the domain)

    @model_validator(mode="after")
    def _range(self) -> Feature:
        check_chunk(self.name, "feature name")
        if not (math.isfinite(self.min) and math.isfinite(self.max)) or self.max <= self.min:
            raise ValueError(f"feature {self.name!r}: range [{self.min}, {self.max}] is empty")
        return self


class Space(Strict):
    """A state and action set: the robots of one platform (or any group) may use their own."""

    features: list[Feature] = Field(min_length=1)
    actions: list[str] = Field(min_length=2)


class TeacherEntry(Strict):
    """One teacher of a team (``teacher.team``): its id (its liveliness and signing identity is
    teacher/<id>) and what it does differently from ``[teacher]`` (unset: the section's value)."""

    id: str
    kind: Literal["simulated", "human"] | None = None
    demo_response_s: float | None = Field(default=None, ge=0)
    correction_response_s: float | None = Field(default=None, ge=0)
    mode_response_s: float | None = Field(default=None, ge=0)
    response: Literal["constant", "lognormal"] | None = None
    response_sigma: float | None = Field(default=None, ge=0, le=3)
    switch_cost_s: float | None = Field(default=None, ge=0)
    miss_probability: float | None = Field(default=None, ge=0, le=1)
    port: int | None = Field(default=None, ge=0, le=65535)  # a person's page (default: gui.port + its place)

    @field_validator("id")
    @classmethod
    def _id(cls, v: str) -> str:
        check_chunk(v, "teacher id")
        return v


class TeacherSection(Strict):
    kind: Literal["simulated", "human"] = "simulated"
    # several teachers share the fleet (fleet/teacher/allocation.py): a count (ids sim1..simN, or
    # person1..personN for people) or a team of entries, each with its own settings
    count: int = Field(default=1, ge=1, le=100)
    team: list[TeacherEntry] = []
    allocation: str = "shared"  # who serves which request or robot: shared | partition | priority | dotted path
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
    # which corrections count towards cba_after: any, or only those of an action the policy was unsure of
    # (below its tau_conf or beyond tau_dist: the LCI's event says so, and the GUI shows it)
    cba_on: Literal["any", "unsure"] = "any"
    mode_response_s: float = Field(default=2.0, ge=0)  # simulated seconds per mode switch (one click)

    @model_validator(mode="after")
    def _team(self) -> TeacherSection:
        if self.team and self.count not in (1, len(self.team)):
            raise ValueError(
                f"teacher.count = {self.count} and teacher.team ({len(self.team)} teachers) disagree; give one"
            )
        ids = [e.id for e in self.team]
        if len(set(ids)) != len(ids):
            raise ValueError(f"teacher.team: duplicate ids in {ids}")
        return self


class ClockSection(Strict):
    mode: Literal["lockstep", "wall"] = "lockstep"
    tick_s: float = Field(default=0.25, gt=0, le=5)
    max_training_s: float = Field(default=14400.0, gt=0)
    max_episode_s: float = Field(default=240.0, gt=0)
    clean_episodes: int = Field(default=1, ge=1)  # learned: this many episodes in a row with no request, no correction
    # ... and every robot that acts has acted on its policy this many steps in a row with no request and no
    # correction (0: not asked; fleet/lockstep/episodes.py)
    certify_steps: int = Field(default=0, ge=0)
    autonomy_window_s: float = Field(default=30.0, gt=0)
    peer_timeout_s: float = Field(default=20.0, gt=0)
    # before tick 0: how long the clock waits for the whole fleet (0: 6 x peer_timeout_s + 2 s per process);
    # then the run ends naming who is missing and why (fleet/launch/formation.py)
    form_timeout_s: float = Field(default=0.0, ge=0)
    speed: float = Field(default=1.0, gt=0, le=100)  # wall mode: simulated seconds per wall second


class GuiSection(Strict):
    host: str = "127.0.0.1"  # bind address of the teacher's web page; 0.0.0.0 to serve other hosts
    port: int = Field(default=8080, ge=0, le=65535)  # 0: any free port
    ack_timeout_s: float = Field(default=5.0, gt=0)  # how long a click waits for the LCI's acknowledgement


class LogSection(Strict):
    dir: str = "logs"


class LciSection(Strict):
    initial_mode: str = "cba"

    @field_validator("initial_mode")
    @classmethod
    def _mode(cls, v: str) -> str:
        if v not in MODES:
            raise ValueError(f"{v!r}: choose from {', '.join(MODES)}")
        return v


class SupervisionSection(Strict):
    # `flexmlfd run` restarts a process that dies, at most max_restarts times in any restart_period_s
    # seconds of wall time (per process); one that dies more often than that ends the run
    max_restarts: int = Field(default=5, ge=0)
    restart_period_s: float = Field(default=60.0, gt=0)


class ZenohSection(Strict):
    # `flexmlfd run`'s children; "auto": peers for small fleets, clients of the launcher as router for
    # large ones (fleet.bus.zconfig.fleet_mode)
    mode: Literal["auto", "peer", "client", "router"] = "auto"
    connect: list[str] = []
    listen: list[str] = []
    multicast: bool = False
