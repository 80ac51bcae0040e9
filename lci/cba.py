"""Confidence-Based Autonomy for one robot, as plain logic on plain data (no Zenoh, no disk).

``LciCore`` holds the execution mode, the pending demonstration request, the queued action and a
short window of its recent autonomous steps (a correction names the step it relabels: ``find_step``).
The process shell (lci/node.py) asks the policy, writes the log and talks to the robot and the
teachers; this class decides.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from fleet.bus.messages import MODES, DemoRequest, LciEvent, StateSnapshot

from .log import LogRecord, counts, effective, last_undoable

# a correction relabels one of the robot's last CORRECTION_WINDOW autonomous steps: long enough for a person's
# reaction and a few seconds of looking (a step of one tick each; 60 s at the beacon config's 1 s tick), short
# enough that a label is about a state the teacher can still have judged
CORRECTION_WINDOW = 60


class Refused(ValueError):
    """A teacher's command the LCI cannot carry out; the message says why."""


@dataclass
class Answer:
    """The policy's answer for one state."""

    action: str | None
    confidence: float
    nn_distance: float
    autonomous: bool
    version: int = 0
    tau_conf: float | None = None  # tau_conf of the action (None: not known, e.g. per decision boundary)


@dataclass
class Request:
    id: int
    tick: int
    time: float
    state: StateSnapshot
    recommendation: str | None
    confidence: float | None
    version: int
    tau_conf: float | None = None  # the recommendation's tau_conf, as the policy answered
    nn_distance: float | None = None  # d_NN of its state, as the policy answered


@dataclass
class Step:
    """What the LCI does in one tick."""

    action: str | None  # the primitive the robot runs next (None: hold still)
    kind: str  # autonomous | request | waiting | demonstrated | manual | idle
    new_request: Request | None = None
    withdrawn: Request | None = None
    withdraw_reason: str = ""
    answer: Answer | None = None


def needs_query(mode: str, queued: str | None, pending: bool = False, shared_policy: bool = True) -> bool:
    """Whether this tick's decision needs the policy's answer. While a request is pending, only a
    change of the policy can settle it: one that other robots also teach, or this robot's own
    correction or undo given meanwhile (``shared_policy`` covers both)."""
    if mode == "autonomous":
        return True
    return mode == "cba" and queued is None and (not pending or shared_policy)


def find_step(history, tick: int | None, robot: str) -> tuple:
    """The autonomous step a correction names (``tick``; None: the last one) among ``history``'s
    (tick, time, episode, state, action), oldest first; ``Refused`` saying why there is none."""
    if not history:
        raise Refused(f"robot {robot} has made no autonomous step yet")
    if tick is None:
        return history[-1]
    first, last = history[0][0], history[-1][0]
    if tick > last:
        raise Refused(f"robot {robot}: tick {tick} is after its last autonomous step (t{last})")
    if tick < first:
        raise Refused(
            f"robot {robot} no longer holds tick {tick}: it keeps its last {len(history)} autonomous steps "
            f"(t{first}..t{last})"
        )
    for h in reversed(history):
        if h[0] == tick:
            return h
    raise Refused(
        f"robot {robot} made no autonomous step at tick {tick} (it asked, was shown or held still then); "
        f"it holds t{first}..t{last}"
    )


@dataclass
class LciCore:
    robot: str
    policy: str
    actions: tuple[str, ...]
    mode: str = "cba"
    pending: Request | None = None
    queued: str | None = None  # the demonstrated (or manual) action to run next tick
    records: list[LogRecord] = field(default_factory=list)
    window: int = CORRECTION_WINDOW  # autonomous steps kept for corrections
    history: deque = field(default_factory=deque)  # (tick, time, episode, state, action), the last ``window``
    next_request_id: int = 1
    demonstrations: int = 0
    corrections: int = 0
    undos: int = 0
    changed_while_pending: bool = False  # a correction or undo retrained the policy under the request
    corrected: dict = field(default_factory=dict)  # tick of a corrected step -> (action, seq) of its correction
    held: bool = False  # a teacher holds the robot still to judge its recent steps (not logged: a restart lets go)
    # request id -> (teacher, seq) of the demonstration that answered it: a second one is refused
    answered_by: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode {self.mode!r}: choose from {MODES}")
        if self.window < 1:
            raise ValueError(f"window {self.window}: keep at least one autonomous step")
        self.history = deque(self.history, maxlen=self.window)

    # ---------------------------------------------------------------- what it says
    def event(
        self,
        tick: int,
        time: float,
        episode: int,
        kind: str,
        action: str | None,
        state: StateSnapshot | None = None,
        answer: Answer | None = None,
        step: int | None = None,
        teacher: str = "",
    ) -> LciEvent:
        """The LCI's event of a tick (or of a command) as it publishes it on lci/<robot>/event; ``step``: the
        tick of the step a correction relabelled."""
        return LciEvent(
            robot=self.robot,
            tick=max(tick, 0),
            time=time,
            episode=episode,
            mode=self.mode,
            kind=kind,
            action=action,
            confidence=answer.confidence if answer else None,
            autonomous=kind == "autonomous",
            confident=answer.autonomous if answer else None,
            pending=self.pending is not None,
            request_id=self.pending.id if self.pending else None,
            state=state,
            demonstrations=self.demonstrations,
            corrections=self.corrections,
            undos=self.undos,
            policy=self.policy,
            step=step,
            teacher=teacher,
            held=self.held,
        )

    def request_message(self, req: Request, pending: bool, reason: str = "") -> DemoRequest:
        """A request (pending) or its withdrawal (not pending, with the reason) on lci/<robot>/request."""
        return DemoRequest(
            robot=self.robot,
            request_id=req.id,
            tick=req.tick,
            time=req.time,
            pending=pending,
            state=req.state,
            recommendation=req.recommendation,
            confidence=req.confidence,
            tau_conf=req.tau_conf,
            reason=reason,
            nn_distance=req.nn_distance,
            teacher=self.answered_by.get(req.id, ("", 0))[0] if reason == "answered" else "",
        )

    # ---------------------------------------------------------------- per tick
    def new_episode(self) -> Request | None:
        """Episode reset: a pending request is withdrawn and a demonstrated action (about a state of the
        last episode) is dropped; an action the teacher drives in manual mode still runs."""
        old, self.pending = self.pending, None
        if self.mode != "manual":
            self.queued = None
        return old

    def step(self, tick: int, time: float, episode: int, state: StateSnapshot, answer: Answer | None) -> Step:
        mode = self.mode
        if mode == "off":
            return Step(None, "idle")
        if mode == "manual":
            a, self.queued = self.queued, None
            return Step(a, "manual" if a else "idle")
        if self.queued is not None and mode in ("cba", "non_interactive"):
            a, self.queued = self.queued, None
            return Step(a, "demonstrated")
        if self.held and self.pending is None:
            return Step(None, "idle")  # held still by the teacher: no decision, no request
        if mode == "autonomous":
            a = answer.action if answer else None
            if a is not None:
                self.history.append((tick, time, episode, state, a))
            return Step(a, "autonomous" if a else "idle", answer=answer)
        if mode == "non_interactive":
            if self.pending:
                return Step(None, "waiting")
            return self._request(tick, time, state, None)
        # cba: Confident Execution
        if self.pending is not None:
            if answer and answer.autonomous and answer.version != self.pending.version:
                old, self.pending = self.pending, None  # another demonstration settled it
                self.history.append((tick, time, episode, state, answer.action))
                return Step(answer.action, "autonomous", withdrawn=old, withdraw_reason="confident", answer=answer)
            return Step(None, "waiting", answer=answer)
        if answer is not None and answer.autonomous:
            self.history.append((tick, time, episode, state, answer.action))
            return Step(answer.action, "autonomous", answer=answer)
        return self._request(tick, time, state, answer)

    def _request(self, tick, time, state, answer: Answer | None) -> Step:
        self.changed_while_pending = False
        req = Request(
            self.next_request_id,
            tick,
            time,
            state,
            answer.action if answer else None,
            answer.confidence if answer else None,
            answer.version if answer else -1,
            answer.tau_conf if answer else None,
            answer.nn_distance if answer and answer.nn_distance is not None else None,
        )
        self.next_request_id += 1
        self.pending = req
        return Step(None, "request", new_request=req, answer=answer)

    # ---------------------------------------------------------------- teacher commands
    def check_action(self, action: str) -> None:
        if action not in self.actions:
            raise Refused(f"action {action!r} is not one of this robot's actions {list(self.actions)}")

    def _record(
        self, kind, tick, time, episode, action=None, state=None, undoes=None, teacher="teacher", request_id=None
    ) -> LogRecord:
        seq = (self.records[-1].seq + 1) if self.records else 1
        return LogRecord(
            seq=seq,
            kind=kind,
            robot=self.robot,
            policy=self.policy,
            tick=tick,
            time=time,
            episode=episode,
            action=action,
            state=state,
            undoes=undoes,
            teacher=teacher,
            request_id=request_id,
        )

    def plan_demonstration(self, action: str, request_id: int | None, episode: int, teacher: str) -> LogRecord | None:
        """Check a demonstration; return the record to log (None in manual mode: nothing is learned)."""
        self.check_action(action)
        if self.mode == "manual":
            self.queued = action
            return None
        if self.mode not in ("cba", "non_interactive"):
            raise Refused(f"robot {self.robot} is in mode {self.mode!r}, which takes no demonstrations")
        if request_id is not None and request_id in self.answered_by:  # a second teacher for one request
            who, seq = self.answered_by[request_id]
            raise Refused(f"request {request_id} of robot {self.robot} was already answered by {who} (#{seq})")
        if self.pending is None:
            raise Refused(f"robot {self.robot} has no pending request")
        if request_id is not None and request_id != self.pending.id:
            raise Refused(
                f"request {request_id} of robot {self.robot} is no longer pending (pending: {self.pending.id})"
            )
        p = self.pending
        return self._record("demonstration", p.tick, p.time, episode, action, p.state, teacher=teacher, request_id=p.id)

    def plan_correction(self, action: str, tick: int | None, teacher: str) -> LogRecord:
        self.check_action(action)
        if self.mode not in ("cba", "autonomous", "non_interactive"):
            raise Refused(f"robot {self.robot} is in mode {self.mode!r}, which takes no corrections")
        t, tm, ep, state, _wrong = find_step(self.history, tick, self.robot)
        if t in self.corrected:
            done, seq = self.corrected[t]
            raise Refused(
                f"robot {self.robot}: its step at tick {t} is already corrected to {done} (#{seq}); undo that first"
            )
        return self._record("correction", t, tm, ep, action, state, teacher=teacher)

    def plan_undo(self, tick: int, time: float, episode: int, teacher: str) -> LogRecord:
        last = last_undoable(self.records)
        if last is None:
            raise Refused(f"robot {self.robot}: nothing to undo")
        return self._record("undo", tick, time, episode, undoes=last.seq, teacher=teacher)

    def commit(self, rec: LogRecord) -> Request | None:
        """The record is durable: apply it. Returns the request it answered, if any."""
        self.records.append(rec)
        answered = None
        if rec.kind == "demonstration":
            self.demonstrations += 1
            if rec.request_id is not None:
                self.answered_by[rec.request_id] = (rec.teacher, rec.seq)
            if self.pending is not None and rec.request_id == self.pending.id:
                answered, self.pending = self.pending, None
                self.queued = rec.action
        elif rec.kind == "correction":
            self.corrections += 1
            self.corrected[rec.tick] = (rec.action, rec.seq)
        elif rec.kind == "undo":
            self.undos += 1
            self.corrected = {t: c for t, c in self.corrected.items() if c[1] != rec.undoes}
        if rec.kind != "demonstration" and self.pending is not None:
            self.changed_while_pending = True
        return answered

    def set_hold(self, mode: str, on: bool) -> None:
        """Hold the robot still (``on``) or let it go on, in the mode the teacher saw (``mode``)."""
        if mode != self.mode:
            raise Refused(f"robot {self.robot} is in mode {self.mode!r}, not {mode!r}; nothing held or let go")
        if on and self.mode in ("off", "manual"):
            raise Refused(f"robot {self.robot} is in mode {self.mode!r}: it acts on nothing to hold")
        self.held = on

    def set_mode(self, mode: str) -> Request | None:
        if mode not in MODES:
            raise Refused(f"mode {mode!r}: choose from {MODES}")
        self.mode = mode
        self.held = False  # a mode switch lets a held robot go on
        old = None
        if mode not in ("cba", "non_interactive") and self.pending is not None:
            old, self.pending = self.pending, None
        self.queued = None
        return old

    def restore(self, records: list[LogRecord]) -> list[LogRecord]:
        """Rebuild from a log; returns the points the policy must hold."""
        self.records = list(records)
        self.answered_by = {
            r.request_id: (r.teacher, r.seq) for r in records if r.kind == "demonstration" and r.request_id
        }
        n = counts(records)
        self.demonstrations, self.corrections, self.undos = n["demonstration"], n["correction"], n["undo"]
        return effective(self.records)
