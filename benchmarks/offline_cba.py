"""Confident Execution replayed offline on logged states, to compare classifiers and their parameters
without a fleet. For each robot log given, its states (in logged order) are a stream; a policy starts
empty and, state by state, either asks (not confident: the rules' best action is added, as a
demonstration), is corrected (confident but outside what the rules accept: added, as a correction) or is
right on its own. The figures are how many points each variant needed and how often it still asked in
the last quarter of the stream. The states are the ones a real run asked about, so the stream is
harder than a run's; it ranks variants, it does not predict a run's counts.

    .venv/bin/python benchmarks/offline_cba.py LOG.mcap [LOG.mcap ...] [--every K] \
        --variant 'policy_service.classifiers.CoupledSVC {"gamma": 10}' [--variant ...]

A variant is a classifier's dotted path and its parameters as JSON, optionally followed by
``thresholds=boundary``. Refits happen after every added point (``--every K``: every K-th, faster).
"""

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.config import parse_config
from fleet.domains import load_domain
from lci.log import effective, read_log
from policy_service.classifiers import make_classifier
from policy_service.model import params_of
from policy_service.policy import empty_model, fit


def stream(path: str):
    log = read_log(path)
    cfg = parse_config(json.loads(log.metadata["config"]["json"]))
    recs = [r for r in effective([r for _, r, _ in log.records]) if r.state is not None]
    return cfg, recs


def replay(cfg, recs, est, params, every: int):
    task = load_domain(cfg.fleet.task).rules()
    ctx = task.context(cfg)
    pts: dict[str, tuple[list[float], str]] = {}
    model = empty_model(params)
    asks, corrections, quarter_asks = 0, 0, 0
    pending = 0
    q0 = len(recs) * 3 // 4
    for i, r in enumerate(recs):
        f = {**r.state.private, **r.state.shared, **r.state.calculated}
        best, ok = task.oracle(f, ctx)
        a, _c, _nn, auto = model.query(params.normalise([r.state.vector]))[0]
        if auto and a in ok:
            continue
        if auto:
            corrections += 1
        else:
            asks += 1
            quarter_asks += i >= q0
        pts[f"p{i:05d}"] = (list(r.state.vector), best)
        pending += 1
        if pending >= every or len(pts) < 20:
            model = fit(pts, i + 1, params, est)
            pending = 0
    return asks, corrections, quarter_asks / max(1, len(recs) - q0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="+")
    ap.add_argument("--variant", action="append", required=True)
    ap.add_argument("--every", type=int, default=1)
    args = ap.parse_args()
    streams = [stream(p) for p in args.logs]
    print(f"{len(streams)} streams, {sum(len(r) for _, r in streams)} states")
    for v in args.variant:
        parts = v.split(None, 1)
        dotted, rest = parts[0], (parts[1] if len(parts) > 1 else "{}")
        boundary = "thresholds=boundary" in rest
        raw = rest.replace("thresholds=boundary", "").strip() or "{}"
        est = make_classifier(dotted, json.loads(raw))
        t0 = time.perf_counter()
        tot_a = tot_c = 0
        rates = []
        for cfg, recs in streams:
            params = replace(params_of(cfg), boundary=boundary)
            a, c, rate = replay(cfg, recs, est, params, args.every)
            tot_a, tot_c = tot_a + a, tot_c + c
            rates.append(rate)
        print(
            f"{v:70s} asks {tot_a:5d} corrections {tot_c:4d} points {tot_a + tot_c:5d} "
            f"last-quarter ask rate {np.mean(rates):.2f}  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
