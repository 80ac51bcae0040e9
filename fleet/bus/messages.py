"""Wire messages: JSON with a schema name, validated where they arrive. No pickle on the wire.

Each model's class name is its schema name; the Zenoh encoding is
``application/json;flexmlfd.<ClassName>``. ``decode`` checks both the schema name and the payload and
raises ``MessageError`` naming the key, the schema and what was wrong.
"""

from __future__ import annotations

import base64
import binascii
import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

MODES = ("off", "manual", "non_interactive", "cba", "autonomous")
Mode = Literal["off", "manual", "non_interactive", "cba", "autonomous"]


class MessageError(ValueError):
    """A message that failed validation on receipt."""


# Every number on the wire is finite (``allow_inf_nan=False`` on every float, nested ones too) and in a
# range: ticks, episodes, counts and ids below MAX_COUNT (a 1 s tick: 30 years), simulated times below
# MAX_TIME, positions within MAX_COORD metres, angles within MAX_ANGLE radians, confidences in [0, 1].
# The same check runs when a message is built (``revalidate_instances``: nested messages too), so a
# process cannot send, or relay inside its own message, what every receiver would reject.
MAX_COUNT = 10**9
MAX_TIME = 1e9
MAX_COORD = 1e4
MAX_ANGLE = 100.0
Tick = Annotated[int, Field(ge=0, le=MAX_COUNT)]
Count = Annotated[int, Field(ge=0, le=MAX_COUNT)]
Time = Annotated[float, Field(ge=0, le=MAX_TIME)]
Coord = Annotated[float, Field(ge=-MAX_COORD, le=MAX_COORD)]
Angle = Annotated[float, Field(ge=-MAX_ANGLE, le=MAX_ANGLE)]
Unit = Annotated[float, Field(ge=0, le=1 + 1e-9)]  # a probability (a normalised sum may end 1 ulp above 1)


class Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=False, allow_inf_nan=False, revalidate_instances="always")

    @classmethod
    def schema_name(cls) -> str:
        return f"flexmlfd.{cls.__name__}"

    @classmethod
    def encoding(cls) -> str:
        return f"application/json;{cls.schema_name()}"


def _finite(values: dict[str, float]) -> dict[str, float]:
    for k, v in values.items():
        if not math.isfinite(v):
            raise ValueError(f"feature {k!r} is {v}, not a finite number")
    return values


# ---------------------------------------------------------------- time
class ClockTick(Msg):
    tick: Tick
    time: Time  # simulated seconds
    episode: Count
    reset: bool = False  # start of an episode: robots go back to their start poses
    stop: bool = False  # the run is over: every process exits
    last: bool = False  # the run stops after this tick (the training cap): the teacher teaches nothing at it,
    # since no later tick would count or use it (the summary and the logs then agree)
    # every robot's latest pose as the clock heard it on robot/<rid>/pose (lockstep: the poses of
    # tick - 1, all of them): robots place their teammates' copies from these, so each robot gets
    # its teammates' poses in one message instead of one message from each teammate
    poses: dict[str, Pose] = {}


class EpisodeEnd(Msg):
    """A teacher ends the episode (the page's "episode done" control): the clock ends it at its next
    decided tick. ``tick``: the tick the teacher saw; ``teacher``: who ended it."""

    tick: Tick
    teacher: str


class TeacherJob(Msg):
    """What a teacher of a team works on (fleet/teacher/allocation.py): no other teacher takes its robot."""

    kind: Literal["demonstration", "correction", "mode"]
    robot: str
    due: Time  # simulated time it is done
    request_id: Annotated[int, Field(ge=1, le=MAX_COUNT)] | None = None


class TeacherTick(Msg):
    """A simulated teacher is done with this tick (every reply it waited for has come back); in a team,
    also its claim: what it holds after the tick and what it finished at it (a person's page puts one
    too, at its own pace, saying whether a page is open and which robots the person took)."""

    tick: Tick
    teacher: str
    busy_s: Time = 0.0  # simulated seconds the teacher has spent so far
    job: TeacherJob | None = None  # what it works on after this tick (None: free)
    done: list[TeacherJob] = []  # what it finished at this tick
    present: bool = True  # a person's page: someone is at it (else the person holds nothing)
    takes: dict[str, Tick] = {}  # a person's page: robot -> the clock tick the person took it (from another's queue)
    # shared policy id -> the version of the model its LCIs' acks of this tick's commands reported (the
    # policy service holds at least that model at the next tick: an LCI's copy of an older one is not used)
    policies: dict[str, Count] = Field(default={}, max_length=1000)


# ---------------------------------------------------------------- robot
class FeatureValues(Msg):
    """All private (or all calculated) features of one robot at one tick."""

    tick: Tick
    time: Time
    values: dict[str, float]
    shared_version: Count = 0  # how many passive-shared puts preceded this message

    _check = field_validator("values")(_finite)


class SharedFeature(Msg):
    """A passive-shared feature, put only when its value changes."""

    tick: Tick
    value: float
    version: int = Field(ge=1, le=MAX_COUNT)

    @field_validator("value")
    @classmethod
    def _fin(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError(f"value {v} is not finite")
        return v


class Pose(Msg):
    tick: Tick
    time: Time
    episode: Count
    x: Coord
    y: Coord
    yaw: Angle
    radius: float = Field(gt=0, le=MAX_COORD)
    shared_version: Count = 0  # passive-shared puts of this robot so far
    handovers: Count = 0  # objects this robot has handed to teammates so far


ClockTick.model_rebuild()


class Handover(Msg):
    """Robot -> teammate: an object leaves the sender's world and arrives in the receiver's (a ball
    passed down the teammate's ramp). Deterministic in lockstep: the receiver takes, before tick t,
    every handover its teammates' poses of t-1 announce."""

    tick: Tick
    to: str
    seq: int = Field(ge=1, le=MAX_COUNT)  # the sender's running count, as its Pose.handovers
    item: dict[str, Any] = {}


class ActionCommand(Msg):
    """LCI -> robot: the primitive to run during the next tick (None: hold still, the robot is paused)."""

    tick: Tick
    action: str | None = None


class RobotStatus(Msg):
    tick: Tick
    status: Literal["idle", "executing"]
    action: str | None = None
    # what the world itself says about the task's progress (balls still to sort, a class led out);
    # read by the episode manager, never by the LCI or the policy
    world: dict[str, float] = {}


# ---------------------------------------------------------------- LCI <-> teachers
class StateSnapshot(Msg):
    """A robot's state as its LCI saw it: the policy's input vector and the features by kind."""

    vector: list[float]
    private: dict[str, float] = {}
    shared: dict[str, float] = {}
    calculated: dict[str, float] = {}


def flat(state: StateSnapshot) -> dict[str, float]:
    """A state snapshot's features by name, whatever their kind (what a task's rules read)."""
    return {**state.private, **state.shared, **state.calculated}


class DemoRequest(Msg):
    """A pending demonstration request, or its withdrawal (pending=False)."""

    robot: str
    request_id: int = Field(ge=1, le=MAX_COUNT)
    tick: Tick
    time: Time
    pending: bool
    state: StateSnapshot
    recommendation: str | None = None
    confidence: Unit | None = None
    tau_conf: Unit | None = None  # tau_conf of the recommendation (None: not known): below it the policy is unsure
    reason: str = ""  # why withdrawn: answered | confident | mode | episode
    nn_distance: Annotated[float, Field(ge=0, le=1e12)] | None = None  # d_NN of the state (novelty; None: no data)
    teacher: str = ""  # withdrawn as answered: the teacher who answered it


class Demonstration(Msg):
    """teacher -> LCI: the action for the pending request (or, in manual mode, the action to run)."""

    action: str
    request_id: Annotated[int, Field(ge=1, le=MAX_COUNT)] | None = None  # None: whatever request is pending now
    teacher: str = "teacher"


class Correction(Msg):
    """teacher -> LCI: relabel the state of the autonomous step at ``tick``, the one the teacher judged
    (None: the LCI's last one). The LCI keeps a window of recent autonomous steps and refuses a tick
    outside it, or one already corrected, saying why (lci.cba.find_step)."""

    action: str
    tick: Tick | None = None
    teacher: str = "teacher"


class Undo(Msg):
    teacher: str = "teacher"


class ModeChange(Msg):
    """teacher -> LCI: switch the execution mode; with ``hold`` set, instead hold the robot still (True: the
    person judges its recent steps) or let it go on (False), in the mode it is in (``mode`` must be it)."""

    mode: Mode
    teacher: str = "teacher"
    hold: bool | None = None


class Ack(Msg):
    """Reply of every LCI queryable. ok=True only once the change is on disk."""

    ok: bool
    error: str = ""
    seq: Count | None = None
    trained: bool = False
    mode: Mode | None = None
    policy_version: Count | None = None  # a shared policy's: the model version its train reply gave
    # a query refused as a replay: the latest number the answerer took from the querier on that key (the
    # querier's own numbers were used by someone else holding its keys; it resends numbered after this)
    latest: Count | None = None


EventKind = Literal[
    "autonomous", "request", "waiting", "demonstrated", "manual", "idle", "demonstration", "correction", "undo", "mode"
]
PER_TICK = frozenset({"autonomous", "request", "waiting", "demonstrated", "manual", "idle"})  # one per tick


class LciEvent(Msg):
    """What an LCI did: one per tick (autonomous/request/waiting/demonstrated/manual/idle), plus one
    per demonstration, correction, undo or mode change when it is durable."""

    robot: str
    tick: Tick
    time: Time
    episode: Count
    mode: Mode
    kind: EventKind
    action: str | None = None
    confidence: Unit | None = None
    autonomous: bool = False
    # the policy's own test for the action acted on (c >= tau_conf(a) and d_NN <= tau_dist): False is an
    # action it was unsure of, which in CBA mode would have been a request; None: no policy answer
    confident: bool | None = None
    pending: bool = False
    request_id: Count | None = None
    state: StateSnapshot | None = None
    demonstrations: Count = 0  # cumulative counts, so a lost event loses no total
    corrections: Count = 0
    undos: Count = 0
    policy: str = ""
    step: Tick | None = None  # a correction's event: the tick of the step it relabelled
    held: bool = False  # a teacher holds the robot still (ModeChange.hold): it acts on nothing meanwhile
    teacher: str = ""  # a demonstration's, correction's, undo's or mode change's event: the teacher who gave it


# ---------------------------------------------------------------- LCI <-> policy service
class PolicyQuery(Msg):
    states: list[list[float]] = Field(min_length=1)
    model: bool = False  # reply with the current model too (an LCI whose copy of a shared policy is not current)


class Thresholds(Msg):
    confidence: dict[str, Unit]
    distance: float = Field(ge=0, le=1e9)


class PolicyAnswer(Msg):
    action: str | None
    confidence: Unit
    nn_distance: float = Field(ge=0, le=1e9)
    autonomous: bool


class PolicyReply(Msg):
    answers: list[PolicyAnswer]
    thresholds: Thresholds
    points: Count
    version: Count
    model: PolicyModel | None = None  # asked for (PolicyQuery.model): the model that gave these answers


class TrainPoint(Msg):
    id: str
    x: list[float]
    label: str


class TrainRequest(Msg):
    """Points to add and ids to remove. ``source``: the LCI's robot id; ``extends``: how many of this
    source's requests the service had taken when it was made (the dataset version it extends): the
    service takes it only if that is still so, and answers a duplicate or stale one with its current
    state (issue 26). An empty ``source``: not versioned (taken as it comes)."""

    add: list[TrainPoint] = []
    remove: list[str] = []
    model: bool = False  # reply with the fitted policy (an LCI that decides with its own copy of it)
    source: str = ""
    extends: Count = 0


class Array(Msg):
    """A float64 array as bytes (little-endian, C order, base64): exact, and ~2x shorter than JSON
    numbers. ``value()`` checks the size against the shape and every number finite."""

    shape: list[Annotated[int, Field(ge=0, le=10**7)]] = Field(max_length=4)
    data: str

    @classmethod
    def of(cls, a) -> Array:
        import numpy as np  # here: the processes that never see an array (the clock) need no numpy

        a = np.asarray(a, dtype="<f8", order="C")  # (ascontiguousarray would make a scalar 1-d)
        return cls(shape=list(a.shape), data=base64.b64encode(a.tobytes()).decode())

    def value(self):
        """The array (a numpy.ndarray)."""
        import numpy as np

        try:
            raw = base64.b64decode(self.data, validate=True)
        except binascii.Error as exc:
            raise ValueError(f"not base64: {exc}") from None
        n = math.prod(self.shape)
        if len(raw) != 8 * n:
            raise ValueError(f"{len(raw)} bytes for shape {self.shape} (needs {8 * n})")
        a = np.frombuffer(raw, dtype="<f8").reshape(self.shape).astype(float)  # a copy: aligned, writable
        if not np.all(np.isfinite(a)):
            raise ValueError("holds a number that is not finite")
        return a


class PolicyModel(Msg):
    """A fitted policy as the policy service answers with it (``policy_service/model.py``): the
    classifier's arrays (``policy_service/rbf.py``; kind "none": no classifier yet, every step a
    request), the points in d_NN's space (``X``, and ``weights``) and the CBA thresholds."""

    version: Count
    points: Count
    kind: Literal["none", "calibrated", "coupled"]
    classes: list[str] = Field(default=[], max_length=1000)
    arrays: dict[str, Array] = Field(max_length=16)
    tau_conf: dict[str, Unit]
    tau_dist: float = Field(ge=0, le=1e9)
    boundary: bool = False


class TrainReply(Msg):
    ok: bool
    error: str = ""
    points: Count = 0
    version: Count = 0
    model: PolicyModel | None = None  # asked for (TrainRequest.model): the policy after this fit
    taken: bool = True  # False: a duplicate or stale request, answered with the current state
    source_version: Count = 0  # the service's count of the source's requests (what the next one extends)


SCHEMAS: dict[str, type[Msg]] = {
    m.schema_name(): m
    for m in (
        ClockTick,
        TeacherTick,
        FeatureValues,
        SharedFeature,
        Pose,
        Handover,
        ActionCommand,
        RobotStatus,
        DemoRequest,
        Demonstration,
        Correction,
        Undo,
        ModeChange,
        Ack,
        LciEvent,
        PolicyQuery,
        PolicyReply,
        TrainRequest,
        TrainReply,
        PolicyModel,
    )
}


def encode(msg: Msg) -> bytes:
    return msg.model_dump_json().encode()


def decode(payload: bytes, encoding: str | None, expected: type[Msg] | tuple[type[Msg], ...], where: str) -> Msg:
    """Validate one received message; raise MessageError naming ``where`` (the key) and the fault."""
    types = expected if isinstance(expected, tuple) else (expected,)
    enc = str(encoding or "")
    schema = enc.split(";", 1)[1] if ";" in enc else ""
    match = [t for t in types if t.schema_name() == schema]
    if not match:
        names = ", ".join(t.schema_name() for t in types)
        raise MessageError(f"{where}: encoding {enc!r} is not one of {names}")
    try:
        return match[0].model_validate_json(payload)
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first.get("loc", ())) or "(message)"
        raise MessageError(
            f"{where}: {schema} field {loc}: {first.get('msg')} (got {str(first.get('input'))[:80]!r})"
        ) from None
