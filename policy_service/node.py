"""Policy service process: ``flexmlfd policy-service CONFIG``.

Queryables ``policy/<pid>/query`` (state -> action, confidence, nn distance, thresholds, autonomous?)
and ``policy/<pid>/train`` (add / remove labelled points); a shared policy's model is put on
``policy/<pid>/model`` after each fit (``policy.shared_replica``: its LCIs decide with that copy).
Queries are answered on the main thread from the current model; fits run on a worker thread and the
train query is answered once the new model is in place, so a query is never held up by a fit and, in
lockstep, the next tick sees the demonstration that was just given.
"""

from __future__ import annotations

import logging
import queue
import threading
import time

from fleet import topology, trace
from fleet.bus.keys import Keys
from fleet.bus.messages import PolicyAnswer, PolicyQuery, PolicyReply, Thresholds, TrainReply, TrainRequest
from fleet.bus.node import Item, Node
from fleet.bus.trust import vector_out_of_range
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.lockstep.loop import Waiter

from .classifiers import make_classifier
from .model import decide, params_of
from .policy import Dataset, Model, answering, empty_model, fit

log = logging.getLogger(__name__)


class PolicyService:
    """Pure state of the service (no Zenoh): datasets and current models per policy id."""

    def __init__(self, cfg: Config):
        self.pids = set(cfg.policy_ids)
        # each policy has its own state and action set (a heterogeneous fleet: one per space)
        self.params_by = {p: params_of(cfg.for_policy(p)) for p in self.pids}
        self.estimator = make_classifier(cfg.policy.classifier, cfg.policy.params)
        self.datasets = {p: Dataset() for p in self.pids}
        # each model as it answers (policy.answering: with the message a reply carries it in)
        self.models: dict[str, Model] = {p: answering(empty_model(P), P) for p, P in self.params_by.items()}
        # the shared policies (more than one robot's) whose model is put on policy/<pid>/model after each fit,
        # for their LCIs to decide with (policy.shared_replica)
        self.published = (
            {p for p in self.pids if sum(cfg.policy_id(r) == p for r in cfg.robot_ids) > 1}
            if cfg.policy.replica and cfg.policy.shared_replica
            else set()
        )
        # (policy, source LCI) -> how many of its train requests were taken: the version the next extends
        self.sources: dict[tuple[str, str], int] = {}
        self.fit_seconds: list[float] = []

    def check_pid(self, pid: str) -> None:
        if pid not in self.pids:
            raise ValueError(f"unknown policy id {pid!r}; this fleet has {sorted(self.pids)}")

    def answer(self, pid: str, q: PolicyQuery) -> PolicyReply:
        self.check_pid(pid)
        model = self.models[pid]
        params = self.params_by[pid]
        for s in q.states:  # finite and within the declared ranges, as the LCI builds them
            why = vector_out_of_range(s, params.lows, params.highs)
            if why:
                raise ValueError(f"policy {pid!r}: {why}")
        rows = decide(model, params, q.states)
        return PolicyReply(
            answers=[PolicyAnswer(action=a, confidence=c, nn_distance=d, autonomous=ok) for a, c, d, ok in rows],
            thresholds=Thresholds(confidence=model.tau_conf, distance=model.tau_dist),
            points=model.points,
            version=model.version,
            model=model.wire if q.model else None,
        )

    def source_version(self, pid: str, source: str) -> int:
        return self.sources.get((pid, source), 0)

    def stale(self, pid: str, req: TrainRequest, sender: str | None = None) -> bool:
        """True for a duplicate or stale request (it extends fewer of its source's requests than were
        taken: answered with the current state, nothing changed). ValueError for one signed by another
        LCI than its source, or one that extends requests this service never took (it restarted, or one
        was lost: the LCI resends from the version in the reply)."""
        self.check_pid(pid)
        if sender is not None and sender != f"lci/{req.source}":
            raise ValueError(f"a train request for source {req.source!r} signed by {sender}")
        if not req.source:
            return False
        have = self.source_version(pid, req.source)
        if req.extends > have:
            raise ValueError(
                f"extends {req.extends} of {req.source}'s requests, this service holds {have}: resend from {have}"
            )
        return req.extends < have

    def apply(self, pid: str, req: TrainRequest) -> tuple[dict, int]:
        self.check_pid(pid)
        params = self.params_by[pid]
        for p in req.add:  # every point checked before any is taken: a bad one leaves the dataset as it was
            why = vector_out_of_range(p.x, params.lows, params.highs, f"point {p.id!r}")
            if why:
                raise ValueError(f"policy {pid!r}: {why}")
            if p.label not in params.actions:
                raise ValueError(f"point {p.id!r}: label {p.label!r} is not one of the actions {list(params.actions)}")
        ds = self.datasets[pid]
        ds.apply([(p.id, p.x, p.label) for p in req.add], req.remove, params.actions)
        if req.source:
            self.sources[(pid, req.source)] = req.extends + 1
        return dict(ds.points), ds.version

    def refit(self, pid: str, points: dict, version: int) -> Model:
        t0 = time.perf_counter()
        model = fit(points, version, self.params_by[pid], self.estimator)
        self.fit_seconds.append(time.perf_counter() - t0)
        return model


class FitQueue:
    """Fit coalescing on plain data: one fit at a time per policy; train requests that arrive during a
    fit wait, and all of them are answered by the one fit that starts when it ends (it includes their
    points). ``T`` is whatever stands for a request (the process keeps Zenoh query items)."""

    def __init__(self):
        self.in_flight: dict[str, list] = {}  # requests whose points the running fit includes
        self.queued: dict[str, list] = {}  # requests that arrived during that fit

    def train(self, pid: str, request) -> bool:
        """A train request whose points are in the dataset; True: start a fit for it now."""
        if pid in self.in_flight:
            self.queued.setdefault(pid, []).append(request)  # one more fit, for all of these, when this ends
            return False
        self.in_flight[pid] = [request]
        return True

    def fitted(self, pid: str) -> tuple[list, bool]:
        """The running fit of ``pid`` ended: the requests it answers, and whether to start the next one
        (for the requests that waited, which are then in flight)."""
        done = self.in_flight.pop(pid, [])
        waiting = self.queued.pop(pid, [])
        if waiting:
            self.in_flight[pid] = waiting
        return done, bool(waiting)


class ServiceShell:
    """The policy service's process state around ``PolicyService``: the fit worker, fit coalescing,
    and when the run is over (the clock's liveliness token gone, and the LCIs' too: they end on the
    clock's stop tick; a clock that died and is being restarted leaves them waiting). The service needs
    nothing else from the clock, so it does not take every tick's message just to look for a stop."""

    def __init__(self, cfg: Config, node: Node, svc: PolicyService):
        self.cfg, self.node, self.svc, self.keys = cfg, node, svc, node.keys
        self.fits = FitQueue()
        self.jobs: queue.Queue = queue.Queue()
        self.clock_seen, self.clock_gone_at, self.lcis = False, None, set()
        threading.Thread(target=self.worker, daemon=True, name="fit").start()

    def worker(self) -> None:
        """Fits run here, off the main thread: a query is never held up by a fit."""
        while True:
            job = self.jobs.get()
            if job is None:
                return
            pid, points, version = job
            try:
                trace.mark("fit_start", -1, pid)
                model = self.svc.refit(pid, points, version)
                trace.mark("fit_end", -1, pid)
                self.node.inbox.put(Item("fitted", pid, model))
            except Exception as exc:  # a classifier that cannot fit this data
                log.exception("policy %s: fit failed", pid)
                self.node.inbox.put(Item("fit_failed", pid, str(exc)))

    def start_fit(self, pid: str) -> None:
        ds = self.svc.datasets[pid]
        self.jobs.put((pid, dict(ds.points), ds.version))

    def over(self) -> bool:
        return (
            self.clock_seen
            and self.clock_gone_at is not None
            and (not self.lcis or time.monotonic() - self.clock_gone_at > 3 * self.cfg.clock.peer_timeout_s)
        )

    def take(self, item: Item) -> bool:
        """One inbox item; True once the run is over."""
        node, svc = self.node, self.svc
        if item.tag == "query":
            pid = self.keys.robot_of(item.key)
            trace.mark("take_query", -1, pid)
            try:
                node.reply(item, svc.answer(pid, item.msg))
                trace.mark("replied_query", -1, pid)
            except ValueError as exc:
                node.refuse(item.key, str(exc), "refused")
                item.query.reply_err(str(exc))
                item.query.drop()
        elif item.tag == "train":
            pid, req = self.keys.robot_of(item.key), item.msg
            try:
                if svc.stale(pid, req, item.sender):  # a duplicate or a stale one: the current state, no change
                    have = svc.source_version(pid, req.source)
                    node.refuse(
                        item.key,
                        f"a duplicate or stale train request of {req.source} (extends {req.extends}, "
                        f"{have} taken): answered with the current state, nothing changed",
                        "refused",
                    )
                    model = svc.models[pid]
                    wire = getattr(model, "wire", None) if req.model else None
                    node.reply(
                        item,
                        TrainReply(
                            ok=True,
                            taken=False,
                            points=model.points,
                            version=model.version,
                            model=wire,
                            source_version=have,
                        ),
                    )
                    return self.over()
                svc.apply(pid, req)
            except ValueError as exc:
                node.refuse(item.key, str(exc), "refused")
                have = svc.source_version(pid, req.source) if pid in svc.pids else 0
                node.reply(item, TrainReply(ok=False, error=str(exc), source_version=have))
                return self.over()
            if self.fits.train(pid, item):
                self.start_fit(pid)
        elif item.tag in ("fitted", "fit_failed"):
            self.fitted(item)
        elif item.tag == "alive_clock":
            self.clock_seen = True
            self.clock_gone_at = None if item.msg else time.monotonic()
        elif item.tag == "alive_lci":
            (self.lcis.add if item.msg else self.lcis.discard)(item.key)
        return self.over()

    def fitted(self, item: Item) -> None:
        """A fit ended: take the model, then answer the train requests it includes (the model is in
        place before anyone hears the fit is done), start the next fit."""
        pid, result = item.key, item.msg
        if item.tag == "fitted" and self.svc.models[pid].version < result.version:
            self.svc.models[pid] = result
            if pid in self.svc.published and result.wire is not None:
                # before any train reply: in lockstep the LCIs hear it while the teacher finishes the tick
                self.node.publish(self.keys.policy_model(pid), result.wire)
                trace.mark("published_model", -1, pid)
        done, again = self.fits.fitted(pid)
        for i in done:
            if item.tag == "fitted":
                model = result.wire if i.msg.model else None  # encoded once, by the fit (policy.answering)
                have = self.svc.source_version(pid, i.msg.source)
                reply = TrainReply(
                    ok=True, points=result.points, version=result.version, model=model, source_version=have
                )
                self.node.reply(i, reply)
                trace.mark("replied_train", -1, pid)
            else:
                self.node.reply(i, TrainReply(ok=False, error=f"fit failed: {result}"))
        if again:
            self.start_fit(pid)


def main(cfg: Config, settings: ZenohSettings) -> int:
    keys = Keys(cfg.fleet.name)
    svc = PolicyService(cfg)
    with Node(keys, "policy", topology.POLICY_ID, settings) as node:
        stop = node.stop_on_signals()
        node.queryable(keys.policy_query("*"), "query")
        node.queryable(keys.policy_train("*"), "train")
        node.watch_alive("clock", "alive_clock")
        node.watch_alive("lci", "alive_lci")
        shell = ServiceShell(cfg, node, svc)
        log.info("policy service up: policies %s, classifier %s", sorted(svc.pids), cfg.policy.classifier)
        Waiter(node, shell.take, ready=shell.over, stop=stop, poll_s=0.5).run()
        shell.jobs.put(None)
        if svc.fit_seconds:
            fs = sorted(svc.fit_seconds)
            log.info(
                "fits: %d, median %.1f ms, max %.1f ms, total %.1f s",
                len(fs),
                1e3 * fs[len(fs) // 2],
                1e3 * fs[-1],
                sum(fs),
            )
    return 0
