"""LCI process: ``flexmlfd lci CONFIG --id ROBOT``.

Each tick: take the robot's private, passive-shared and calculated features of tick t, ask the policy
(Confident Execution), tell the robot what to run, publish the request (or its withdrawal) and the
tick's event. Teachers' demonstrations, corrections, undo and mode changes arrive on queryables and
are answered only once the record is fsynced to the robot's MCAP log (lci/commands.py).
"""

from __future__ import annotations

import logging
import time

from fleet import topology, trace
from fleet.bus import plausible
from fleet.bus.keys import Keys
from fleet.bus.messages import (
    PER_TICK,
    ActionCommand,
    ClockTick,
    FeatureValues,
    LciEvent,
    PolicyQuery,
    StateSnapshot,
    TrainPoint,
    TrainRequest,
)
from fleet.bus.node import Item, Node, id_of
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.lockstep.loop import Waiter
from policy_service.model import Model, decide, from_wire, params_of

from .cba import Answer, LciCore, needs_query
from .commands import TeacherCommands
from .log import DemoLog, LogRecord, log_metadata, log_path, recovered_mode
from .peers import Peers
from .shared_copy import SharedCopy

log = logging.getLogger(__name__)
CHECKED = frozenset({"clock", "private", "calculated", "shared", "teacher_done"})  # see fleet.bus.plausible.for_lci


class Lci(TeacherCommands, Peers):
    """The LCI's shell state: core + log + the latest inputs by tick (the teacher's commands are
    answered by ``TeacherCommands.handle``, lci/commands.py; the teacher and the policy service
    coming and going by ``Peers``, lci/peers.py)."""

    def __init__(self, cfg: Config, rid: str, node: Node, out_dir: str):
        self.params = params_of(cfg.for_policy(cfg.policy_id(rid)))  # its policy's columns and actions
        cfg = cfg.for_robot(rid)  # this robot's own features and actions (a heterogeneous fleet)
        self.cfg, self.rid, self.node, self.keys = cfg, rid, node, node.keys
        self.pid = cfg.policy_id(rid)
        self.shared_policy = sum(cfg.policy_id(r) == self.pid for r in cfg.robot_ids) > 1
        self.replica_on = cfg.policy.replica and not self.shared_policy  # see took_model
        self.model: Model | None = None  # the copy of its policy it decides with (None: ask the service)
        # a shared policy's copy (the service puts it after each fit) and the version it must have
        self.shared_copy: SharedCopy | None = (
            SharedCopy(self.params) if self.shared_policy and cfg.policy.replica and cfg.policy.shared_replica else None
        )
        self.policy_version: int | None = None  # the model version the last successful train reply gave
        self.start_s = cfg.start_time(rid)  # a staggered robot stays off until it joins the fleet
        topics = {k: str(getattr(self.keys, k)(rid)) for k in ("demonstration", "correction", "undo", "mode")}
        self.log = DemoLog(log_path(cfg, out_dir, rid), topics, log_metadata(cfg, rid, self.pid))
        if self.log.recovered.truncated:
            log.warning(
                "lci %s: log %s was truncated (%s); recovered %d records",
                rid,
                self.log.path,
                self.log.recovered.error,
                len(self.log.records),
            )
        # the mode it had (a restart, a resumed session), else the config's: a staggered robot stays off
        # until it joins the fleet
        mode, self.join_mode = recovered_mode(self.log.modes, cfg.lci.initial_mode, self.start_s)
        self.core = LciCore(rid, self.pid, tuple(cfg.actions), mode=mode)
        if self.log.modes:
            log.info("lci %s: mode %s, as logged at tick %d", rid, mode, self.log.modes[-1].tick)
        self.untrained: list[LogRecord] = self.core.restore(list(self.log.records))
        if self.log.records:  # a restart: request ids must not repeat those of the last incarnation
            self.core.next_request_id = max((r.request_id or 0) for r in self.log.records) + 1000
        self.unremoved: list[str] = [f"{rid}:{r.undoes}" for r in self.log.records if r.kind == "undo"]
        self.clock: dict[int, ClockTick] = {}
        self.private: dict[int, FeatureValues] = {}
        self.calculated: dict[int, FeatureValues] = {}
        self.shared_values: dict[str, float] = {f.name: f.min for f in cfg.features_of("shared")}
        self.shared_version = 0
        self.has_calc = bool(cfg.features_of("calculated"))
        self.layout = [(f.name, f.kind) for f in cfg.features]  # the policy's input vector, in order
        self.shared_names = [f.name for f in cfg.features_of("shared")]
        self.tick = -1
        self.time = 0.0
        self.episode = 0
        # lockstep with the simulated teacher: tick t runs only once the teacher is done with t-1 (every
        # demonstration and correction of t-1 is in the log and the policy), except the first tick
        # after (re)joining, whose predecessor's "done" may have gone out before this LCI listened
        # (a team: every simulated teacher's done, fleet/teacher/allocation.py)
        self.teachers = list(cfg.simulated_teachers)
        self.wait_teacher = cfg.clock.mode == "lockstep" and bool(self.teachers)
        self.teacher_done = {t: -1 for t in self.teachers}
        self.teachers_gone: dict[str, float] = {}  # teachers whose token went -> when (monotonic s)
        self.teacher_back = False  # a teacher's token came back: say the pending request again
        self.policy_gone = False
        self.trained = 0  # how many of this LCI's train requests the service holds: what the next extends
        # when a token went (wall clock, fault handling only): lockstep ticks wait this long for the
        # teacher or the policy service to come back (restarted), then go on without
        self.gone_since = {"teacher": 0.0, "policy": 0.0}
        self.first_tick: int | None = None
        self.next_tick: int | None = None  # the next tick to run (None: no clock tick heard yet)
        self.quiet_since = time.monotonic()  # the last tick run
        self.decisions: list[float] = []  # seconds from state to action, per tick (logged at the end)
        self.queried = self.local = 0  # decisions that asked the policy; of them, answered by the copy here
        self.reread_at = 0.0
        self.latest_clock: int | None = None  # the latest clock tick taken (fleet.bus.plausible judges by it)
        self.ranges = {f.name: (f.min, f.max) for f in cfg.features}  # declared ranges, checked on receipt
        self.last_event: LciEvent | None = None
        self.last_action: ActionCommand | None = None  # put again to a robot that did its tick again

    # ------------------------------------------------------------ policy
    def ask_policy(self, vector: list[float]) -> Answer | None:
        """CBA's answer for a state: from this LCI's copy of its policy if it has one (a shared policy's:
        if it is the version the service holds, lci/shared_copy.py), else from the policy service. Both
        decide with ``policy_service.model.decide`` on the same arrays."""
        model = self.model if self.shared_copy is None else self.shared_copy.current()
        if model is None:
            return self.query(vector)
        ((a, c, nn, auto),) = decide(model, self.params, [vector])
        self.local += 1
        tau = None if model.boundary or a is None else model.tau_conf.get(a)  # per boundary: not one
        return Answer(a, c, nn, auto, model.version, tau)

    def took_shared(self, msg) -> None:
        """A shared policy's model, put by the service or carried by a query's reply."""
        why = self.shared_copy.take(msg)
        if why:
            self.node.refuse(self.keys.policy_model(self.pid), why)

    def took_model(self, msg) -> None:
        """A train reply's model (None: the service's classifier has no copy to give): the copy to
        decide with from now on; one that does not fit this policy is refused, and the service asked.
        ``policy.replica``: an individual policy changes only by this LCI's own train requests, so the
        model each reply carries is the service's current one until this LCI trains again (a shared
        policy changes with the others' demonstrations too: it is always asked)."""
        self.model = None
        if msg is None:
            return
        try:
            self.model = from_wire(msg, self.params)
        except ValueError as exc:
            self.node.refuse(self.keys.policy_train(self.pid), f"the model in its reply: {exc}")

    def query(self, vector: list[float]) -> Answer | None:
        # a shared policy's copy that is behind: the reply brings the current model (once per version)
        want = self.shared_copy is not None and self.shared_copy.want_model()
        replies = self.node.get(
            self.keys.policy_query(self.pid),
            PolicyQuery(states=[vector], model=want),
            timeout=self.cfg.clock.peer_timeout_s,
        )
        if not replies:
            log.warning("lci %s: no answer from policy %s", self.rid, self.pid)
            return None
        r = replies[0][1]
        if self.shared_copy is not None:
            self.shared_copy.service_has(r.version)
            if r.model is not None:
                self.took_shared(r.model)
        a = r.answers[0]
        tau = r.thresholds.confidence.get(a.action) if a.action is not None else None  # (none per boundary)
        return Answer(a.action, a.confidence, a.nn_distance, a.autonomous, r.version, tau)

    def train(self, timeout: float | None = None) -> bool:
        """Send every durable record the policy does not hold yet (ids make resends harmless)."""
        if not self.untrained and not self.unremoved:
            return True
        if self.policy_gone:
            return False  # sent when it is back (policy_restarted)
        for _ in range(3):  # a stale or a too-new request is answered with the version to extend: again with it
            req = TrainRequest(
                add=[TrainPoint(id=r.point_id, x=r.state.vector, label=r.action) for r in self.untrained],
                remove=list(self.unremoved),
                model=self.replica_on,
                source=self.rid,
                extends=self.trained,
            )
            timeout = timeout or self.cfg.clock.peer_timeout_s
            replies = self.node.get(self.keys.policy_train(self.pid), req, timeout=timeout)
            if not replies:
                break
            r = replies[0][1]
            if r.ok and r.taken:
                self.trained = r.source_version
                self.untrained, self.unremoved = [], []
                if self.replica_on:
                    self.took_model(r.model)
                self.policy_version = r.version
                if self.shared_copy is not None:
                    self.shared_copy.must_have(r.version)
                return True
            if r.source_version == req.extends and not r.ok:  # refused for what it holds, not its version
                break
            log.info(
                "lci %s: policy %s holds %d of its requests, not %d: resending",
                self.rid,
                self.pid,
                r.source_version,
                req.extends,
            )
            self.trained = r.source_version
        self.model = None  # the service may or may not hold these points now: ask it until a train succeeds
        err = replies[0][1].error if replies else "no reply"
        log.warning("lci %s: policy %s did not take %d points: %s", self.rid, self.pid, len(req.add), err)
        return False

    # ------------------------------------------------------------ publishing
    def publish_request(self, req, pending: bool, reason: str = "") -> None:
        self.node.publish(self.keys.request(self.rid), self.core.request_message(req, pending, reason))

    def publish_event(
        self, kind: str, action, state=None, answer: Answer | None = None, step=None, teacher: str = ""
    ) -> None:
        ev = self.core.event(self.tick, self.time, self.episode, kind, action, state, answer, step, teacher)
        self.node.publish(self.keys.event(self.rid), ev)
        if kind in PER_TICK:
            self.last_event = ev  # put again if the clock announces this tick again (a restarted clock)

    # ------------------------------------------------------------ the inbox
    def take(self, item: Item) -> bool:
        """One inbox item; then every tick that is ready. True: the stop tick came (the LCI is done)."""
        node, keys, rid = self.node, self.keys, self.rid
        next_tick, wall = self.next_tick, self.cfg.clock.mode == "wall"
        if item.tag in CHECKED:  # implausible for this LCI's view of time, out of range: dropped, logged
            why = (
                plausible.shared_value(id_of(item.key), item.msg.value, self.ranges)
                if item.tag == "shared"
                else plausible.for_lci(item.tag, item.msg, self.latest_clock, next_tick, not wall, self.ranges)
            )
            if why:
                node.refuse(item.key, why)
                return False
        if item.tag in ("clock", "private", "teacher_done"):
            trace.mark(item.tag, item.msg.tick)
        if item.tag == "clock":
            if next_tick is not None and item.msg.tick < next_tick:
                # a re-announced tick this LCI is done with: a restarted clock may not have its event
                if self.last_event is not None and self.last_event.tick == item.msg.tick:
                    node.publish(keys.event(rid), self.last_event)
                return False
            self.clock[item.msg.tick] = item.msg
            self.latest_clock = max(item.msg.tick, self.latest_clock if self.latest_clock is not None else -1)
            if next_tick is None:
                self.next_tick = self.first_tick = item.msg.tick  # joined (or rejoined) a running fleet here
                if item.msg.tick > 0:  # the robot may be waiting for an action of the tick before
                    node.publish(keys.action(rid), ActionCommand(tick=item.msg.tick - 1, action=None))
        elif item.tag in ("private", "calculated"):
            getattr(self, item.tag)[item.msg.tick] = item.msg
            last = self.last_action
            if item.tag == "private" and last is not None and last.tick == item.msg.tick and next_tick == last.tick + 1:
                # the state of a tick this LCI has decided, again: its robot was restarted after it put the
                # action, did that tick again, and waits for the action before its next one (issue 27)
                node.publish(keys.action(rid), last)
        elif item.tag == "shared":
            self.shared_values[id_of(item.key)] = item.msg.value
            self.shared_version = max(self.shared_version, item.msg.version)
        elif item.tag == "teacher":
            self.handle(item)
        elif item.tag == "teacher_done":
            self.on_teacher_done(item.msg.tick, id_of(item.key))
            if self.shared_copy is not None:  # the model version the teacher's commands of that tick trained
                self.shared_copy.must_have(item.msg.policies.get(self.pid, 0))
        elif item.tag == "model":
            self.took_shared(item.msg)
        elif item.tag == "alive_teacher":
            self.teacher_alive(bool(item.msg), id_of(item.key))
        elif item.tag == "alive_policy":
            self.policy_alive(bool(item.msg))
        return self.advance()

    def advance(self) -> bool:
        """Run every tick that is ready; True once the stop tick came."""
        if self.cfg.clock.mode == "wall" and self.next_tick is not None and not self.ready(self.next_tick):
            # wall clock: states of ticks its robot missed (its link was down) never come
            later = [t for t in self.private if t > self.next_tick and self.ready(t)]
            if later:
                log.info(
                    "lci %s: no state for ticks %d..%d, going on from %d",
                    self.rid,
                    self.next_tick,
                    min(later) - 1,
                    min(later),
                )
                self.next_tick = min(later)
        while self.next_tick is not None and self.ready(self.next_tick):
            if self.clock[self.next_tick].stop:
                return True
            self.do_tick(self.next_tick)
            self.next_tick += 1
            self.quiet_since = time.monotonic()
        return False

    def idle(self) -> None:
        """Every half second: read the robot's passive-shared values again if a put this LCI will never
        hear is announced (put before a restarted LCI listened, or its first get had no route yet); say
        what a stalled tick waits for."""
        t, now = self.next_tick, time.monotonic()
        p = self.private.get(t) if t is not None else None
        if (
            p is not None
            and p.shared_version > self.shared_version
            and now > self.reread_at
            and now - self.quiet_since > 0.5
        ):
            self.reread_at = now + 0.5
            for key, msg in self.node.get(self.keys.shared_any(self.rid), None, timeout=1.0):
                self.shared_values[id_of(key)] = msg.value
                self.shared_version = max(self.shared_version, msg.version)
        if t is not None and now - self.quiet_since > self.cfg.clock.peer_timeout_s:
            log.warning("lci %s: tick %d still waiting for %s", self.rid, t, self.missing(t))
            self.quiet_since = now

    # ------------------------------------------------------------ ticks
    def ready(self, t: int) -> bool:
        p = self.private.get(t)
        return t in self.clock and (
            self.clock[t].stop
            or (
                p is not None
                and (not self.has_calc or t in self.calculated)
                and self.shared_version >= p.shared_version
                and self.teacher_ok(t)
                and self.policy_ok()
            )
        )

    def missing(self, t: int) -> list[str]:
        """What tick ``t`` still waits for (for the log when a tick stalls)."""
        p = self.private.get(t)
        out = [
            what
            for what, ok in (
                ("the clock's tick", t in self.clock),
                ("the robot's private state", p is not None),
                ("the robot's calculated state", not self.has_calc or t in self.calculated),
                (
                    f"passive-shared version {p.shared_version if p else '?'} (have {self.shared_version})",
                    p is None or self.shared_version >= p.shared_version,
                ),
                (f"the teacher's done with tick {t - 1} (have {self.teachers_behind(t)})", self.teacher_ok(t)),
                ("the policy service (restarting)", self.policy_ok()),
            )
            if not ok
        ]
        return out

    def snapshot(self, t: int) -> StateSnapshot:
        priv = self.private[t].values
        calc = self.calculated[t].values if self.has_calc else {}
        vec = []
        for name, kind in self.layout:
            src = priv if kind == "private" else calc if kind == "calculated" else self.shared_values
            if name not in src:
                raise ValueError(f"robot {self.rid} sent no {kind} feature {name!r} at tick {t}")
            vec.append(float(src[name]))
        shared = {name: self.shared_values[name] for name in self.shared_names}
        return StateSnapshot(vector=vec, private=dict(priv), shared=shared, calculated=dict(calc))

    def do_tick(self, t: int) -> None:
        clk = self.clock[t]
        self.tick, self.time, self.episode = t, clk.time, clk.episode
        if self.join_mode is not None and clk.time + 1e-9 >= self.start_s:
            self.core.set_mode(self.join_mode)
            self.join_mode = None
        if clk.reset:
            old = self.core.new_episode()
            if old is not None:
                self.publish_request(old, pending=False, reason="episode")
        if self.untrained or self.unremoved:
            self.train(timeout=2.0)
        trace.mark("tick", t)
        t0 = time.perf_counter()  # a decision: state to action (through the policy service if asked)
        state = self.snapshot(t)
        ask = not (self.core.held and self.core.pending is None) and needs_query(
            self.core.mode,
            self.core.queued,
            self.core.pending is not None,
            self.shared_policy or self.core.changed_while_pending,
        )
        if ask:
            trace.mark("q_start", t)
        answer = self.ask_policy(state.vector) if ask else None
        if ask:
            trace.mark("q_end", t)
        step = self.core.step(t, clk.time, clk.episode, state, answer)
        self.last_action = ActionCommand(tick=t, action=step.action)
        self.node.publish(self.keys.action(self.rid), self.last_action)
        self.decisions.append(time.perf_counter() - t0)
        trace.mark("decided", t)
        self.queried += ask
        if step.withdrawn is not None:
            self.publish_request(step.withdrawn, pending=False, reason=step.withdraw_reason)
        if step.new_request is not None:
            self.publish_request(step.new_request, pending=True)
        self.publish_event(step.kind, step.action, state=state, answer=step.answer)
        trace.mark("tick_end", t)
        for d in (self.private, self.calculated, self.clock):
            for k in [k for k in d if k < t - 2]:
                del d[k]


def main(cfg: Config, rid: str, settings: ZenohSettings, out_dir: str = ".") -> int:
    keys = Keys(cfg.fleet.name)
    with Node(keys, "lci", rid, settings) as node:
        stop = node.stop_on_signals()
        lci = Lci(cfg, rid, node, out_dir)
        node.subscribe(keys.clock(), "clock")
        node.subscribe(keys.state(rid, "private"), "private")
        node.subscribe(keys.state(rid, "calculated"), "calculated")
        node.subscribe(keys.shared_any(rid), "shared")
        for topic in (keys.demonstration(rid), keys.correction(rid), keys.undo(rid), keys.mode(rid)):
            node.queryable(topic, "teacher")
        if lci.wait_teacher:
            node.subscribe(keys.teacher_tick("*"), "teacher_done")
        node.watch_alive("teacher", "alive_teacher")  # a restarted teacher is told the pending request again
        node.watch_alive("policy", "alive_policy")  # a restarted policy service is sent the points again
        if lci.shared_copy is not None:  # the shared policy's model after each fit (lci/shared_copy.py)
            node.subscribe(keys.policy_model(lci.pid), "model")
        for key, msg in node.get(keys.shared_any(rid), None, timeout=2.0):
            why = plausible.shared_value(id_of(key), msg.value, lci.ranges)
            if why:
                node.refuse(key, why)
                continue
            lci.shared_values[id_of(key)] = msg.value  # a (re)started LCI reads its robot's current shared values
            lci.shared_version = max(lci.shared_version, msg.version)
        if lci.untrained or lci.unremoved:
            node.wait_alive("policy", {topology.POLICY_ID}, timeout=cfg.clock.peer_timeout_s)
            lci.train()
            log.info("lci %s: rebuilt policy %s from %d logged records", rid, lci.pid, len(lci.log.records))
        log.info("lci %s up (policy %s, mode %s)", rid, lci.pid, lci.core.mode)
        try:
            Waiter(node, lci.take, ready=lambda: False, stop=stop, poll_s=0.5, idle=lci.idle, idle_s=0.5).run()
        finally:
            lci.log.close()
            if lci.decisions:
                ds = sorted(lci.decisions)
                log.info(
                    "lci %s: decisions: %d (%d asked the policy, %d of them its copy here), p50 %.2f ms, "
                    "p99 %.2f ms, max %.2f ms",
                    rid,
                    len(ds),
                    lci.queried,
                    lci.local,
                    1e3 * ds[len(ds) // 2],
                    1e3 * ds[min(len(ds) - 1, int(0.99 * len(ds)))],
                    1e3 * ds[-1],
                )
    return 0
