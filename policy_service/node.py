"""Policy service process: ``flexmlfd policy-service CONFIG``.

Queryables ``policy/<pid>/query`` (state -> action, confidence, nn distance, thresholds, autonomous?)
and ``policy/<pid>/train`` (add / remove labelled points). Queries are answered on the main thread
from the current model; fits run on a worker thread and the train query is answered once the new
model is in place, so a query is never held up by a fit and, in lockstep, the next tick sees the
demonstration that was just given.
"""
from __future__ import annotations

import logging
import queue
import threading
import time

import numpy as np

from fleet.bus.keys import Keys
from fleet.bus.messages import PolicyQuery, PolicyReply, PolicyAnswer, Thresholds, TrainReply, TrainRequest
from fleet.bus.node import Item, Node
from fleet.bus.trust import vector_out_of_range
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config

from .classifiers import make_classifier
from .policy import Dataset, Model, Params, empty_model, fit
from .symmetry import resolve

log = logging.getLogger(__name__)


def params_of(cfg: Config) -> Params:
    return Params(
        actions=tuple(cfg.actions),
        lows=tuple(f.min for f in cfg.features),
        highs=tuple(f.max for f in cfg.features),
        dist_multiplier=cfg.policy.dist_multiplier,
        conf_no_error=cfg.policy.conf_no_error,
        min_points=cfg.policy.min_points,
        cv_folds=cfg.policy.cv_folds,
        seed=cfg.fleet.seed,
        boundary=cfg.policy.thresholds == "boundary",
        precision=cfg.policy.max_error if cfg.policy.thresholds == "precision" else None,
        novelty_weights=(tuple(f.max - f.min if f.type != "real" else 1.0 for f in cfg.features)
                         if cfg.policy.discrete_novelty else None),
        symmetries=resolve(cfg.policy.symmetries, list(cfg.feature_names), list(cfg.actions)),
        onehot=onehot_of(cfg),
    )


def onehot_of(cfg: Config) -> tuple:
    """``policy.onehot``: (index, values) of each named discrete feature, its values every whole number
    of its declared range."""
    names = list(cfg.feature_names)
    out = []
    for n in cfg.policy.onehot:
        if n not in names:
            raise ValueError(f"policy.onehot: {n!r} is not a feature ({names})")
        f = cfg.features[names.index(n)]
        if f.type == "real":
            raise ValueError(f"policy.onehot: {n!r} is real; only a discrete or bool feature has values to name")
        out.append((names.index(n), tuple(float(v) for v in range(int(np.ceil(f.min)), int(np.floor(f.max)) + 1))))
    if out and cfg.policy.discrete_novelty:
        raise ValueError("policy.onehot and policy.discrete_novelty: choose one")
    return tuple(out)


class PolicyService:
    """Pure state of the service (no Zenoh): datasets and current models per policy id."""

    def __init__(self, cfg: Config):
        self.pids = set(cfg.policy_ids)
        # each policy has its own state and action set (a heterogeneous fleet: one per space)
        self.params_by = {p: params_of(cfg.for_policy(p)) for p in self.pids}
        self.estimator = make_classifier(cfg.policy.classifier, cfg.policy.params)
        self.datasets = {p: Dataset() for p in self.pids}
        self.models: dict[str, Model] = {p: empty_model(self.params_by[p]) for p in self.pids}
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
        rows = model.query(params.normalise(np.asarray(q.states)))
        return PolicyReply(
            answers=[PolicyAnswer(action=a, confidence=c, nn_distance=min(d, 1e9), autonomous=ok) for a, c, d, ok in rows],
            thresholds=Thresholds(confidence=model.tau_conf, distance=model.tau_dist),
            points=model.points, version=model.version)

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
        return dict(ds.points), ds.version

    def refit(self, pid: str, points: dict, version: int) -> Model:
        t0 = time.perf_counter()
        model = fit(points, version, self.params_by[pid], self.estimator)
        self.fit_seconds.append(time.perf_counter() - t0)
        return model


def main(cfg: Config, settings: ZenohSettings) -> int:
    keys = Keys(cfg.fleet.name)
    svc = PolicyService(cfg)
    with Node(keys, "policy", "service", settings) as node:
        stop = node.stop_on_signals()
        node.queryable(keys.policy_query("*"), PolicyQuery, "query")
        node.queryable(keys.policy_train("*"), TrainRequest, "train")
        # the run is over when the clock is: its liveliness token gone, and the LCIs' too (they end on the
        # clock's stop tick; a clock that died and is being restarted leaves them waiting). The service needs
        # nothing else from the clock, so it does not take every tick's message just to look for a stop
        node.watch_alive("clock", "alive_clock")
        node.watch_alive("lci", "alive_lci")
        clock_seen, clock_gone_at, lcis = False, None, set()
        jobs: queue.Queue = queue.Queue()

        def worker() -> None:
            while True:
                job = jobs.get()
                if job is None:
                    return
                pid, points, version = job
                try:
                    node.inbox.put(Item("fitted", pid, svc.refit(pid, points, version)))
                except Exception as exc:  # a classifier that cannot fit this data
                    log.exception("policy %s: fit failed", pid)
                    node.inbox.put(Item("fit_failed", pid, str(exc)))

        threading.Thread(target=worker, daemon=True, name="fit").start()
        in_flight: dict[str, list[Item]] = {}  # train queries whose points the running fit includes
        queued: dict[str, list[Item]] = {}  # train queries that arrived during that fit

        def start_fit(pid: str, items: list[Item]) -> None:
            ds = svc.datasets[pid]
            in_flight[pid] = items
            jobs.put((pid, dict(ds.points), ds.version))

        log.info("policy service up: policies %s, classifier %s", sorted(svc.pids), cfg.policy.classifier)
        while not stop.is_set():
            if clock_seen and clock_gone_at is not None and (
                    not lcis or time.monotonic() - clock_gone_at > 3 * cfg.clock.peer_timeout_s):
                break
            try:
                item = node.inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            if item.tag == "query":
                pid = keys.robot_of(item.key)
                try:
                    node.reply(item, svc.answer(pid, item.msg))
                except ValueError as exc:
                    node.refuse(item.key, str(exc), "refused")
                    item.query.reply_err(str(exc))
                    item.query.drop()
            elif item.tag == "train":
                pid = keys.robot_of(item.key)
                try:
                    svc.apply(pid, item.msg)
                except ValueError as exc:
                    node.refuse(item.key, str(exc), "refused")
                    node.reply(item, TrainReply(ok=False, error=str(exc)))
                    continue
                if pid in in_flight:
                    queued.setdefault(pid, []).append(item)  # one more fit, for all of these, when this one ends
                else:
                    start_fit(pid, [item])
            elif item.tag in ("fitted", "fit_failed"):
                pid, result = item.key, item.msg
                for i in in_flight.pop(pid, []):
                    if item.tag == "fitted":
                        node.reply(i, TrainReply(ok=True, points=result.points, version=result.version))
                    else:
                        node.reply(i, TrainReply(ok=False, error=f"fit failed: {result}"))
                if item.tag == "fitted" and svc.models[pid].version < result.version:
                    svc.models[pid] = result
                if queued.get(pid):
                    start_fit(pid, queued.pop(pid))
            elif item.tag == "alive_clock":
                clock_seen = True
                clock_gone_at = None if item.msg else time.monotonic()
            elif item.tag == "alive_lci":
                (lcis.add if item.msg else lcis.discard)(item.key)
        jobs.put(None)
        if svc.fit_seconds:
            fs = sorted(svc.fit_seconds)
            log.info("fits: %d, median %.1f ms, max %.1f ms, total %.1f s", len(fs), 1e3 * fs[len(fs) // 2],
                     1e3 * fs[-1], sum(fs))
    return 0
