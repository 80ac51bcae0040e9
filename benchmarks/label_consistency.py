"""Which training points keep tau_conf high? For one robot's demonstration log (OUT/logs/<robot>.mcap):
fit the policy service's classifier out of fold on every record (as the thresholds do) and sort the
points it gets wrong by the kind of state they are in under the beacon-homing rules:

    band   the target's |angle| in the tolerance band around align_rad (turn and Forward both fine)
    tie    another candidate beacon within tie_rad of the most centred one
    room   a candidate's (or my beacon's) teammate count one below the capacity or at it
    other  none of these

With --relabel, the same states are relabelled with the current rules of fleet/tasks/beacon_homing.py
(the teacher's label is a function of the state alone unless a rule uses the robot's recommendation,
which a log does not hold) and tau_conf is computed for both labellings. With --follow, the states are
replayed in order and labelled with the recommendation of a policy fitted on the labels so far when the
rules accept it (what the simulated teacher does now). key=value arguments replace task parameters
(e.g. tolerance_rad=0.2). Last, per action, the live fit's own out-of-fold confidences (the ones tau_conf
is made of) of right and of wrong predictions, and the share of right predictions that would still ask.

    .venv/bin/python benchmarks/label_consistency.py runs/a/logs/robot3.mcap [--relabel] [--follow] [key=value]
"""

import dataclasses
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.config import parse_config
from fleet.domains import load_domain
from lci.log import effective, read_log
from policy_service.classifiers import make_classifier
from policy_service.model import params_of
from policy_service.policy import fit as fit_policy
from policy_service.thresholds import cross_validated, misclassified_confidence


def kind_of(f: dict, ctx) -> str:
    from fleet.tasks.beacon_homing import _room, _steer, _visible

    mine = int(round(f.get("myBeaconID", -1)))
    kinds = []
    cands = [b for b in range(1, ctx.n_beacons + 1) if b != mine and _visible(f, b) and _room(f, b, ctx)]
    if cands:
        t = min(cands, key=lambda b: (abs(f[f"B{b}_a"]), b))
        if len(_steer(f[f"B{t}_a"], ctx)[1]) > 1:
            kinds.append("band")
        if any(b != t and abs(f[f"B{b}_a"]) <= abs(f[f"B{t}_a"]) + ctx.tie_rad for b in cands):
            kinds.append("tie")
    near = [
        b
        for b in range(1, ctx.n_beacons + 1)
        if (b == mine or _visible(f, b)) and f"B{b}_nr" in f and f[f"B{b}_nr"] in (ctx.capacity - 1, ctx.capacity)
    ]
    if near:
        kinds.append("room")
    return "+".join(kinds) or "other"


def flat(s) -> dict:
    return {**s.private, **s.shared, **s.calculated}


def thresholds(X, y, params, est):
    t, p, c = cross_validated(est, X, y, params.cv_folds, params.seed)
    return t, p, c, misclassified_confidence(t, p, c, params.actions, params.conf_no_error)


def main() -> None:
    path = sys.argv[1]
    log = read_log(path)
    cfg = parse_config(json.loads(log.metadata["config"]["json"]))
    task = load_domain(cfg.fleet.task).rules()
    ctx = task.context(cfg)
    for a in sys.argv[2:]:  # key=value: try other task parameters (e.g. tolerance_rad=0.2)
        if "=" in a:
            k, v = a.split("=")
            ctx = dataclasses.replace(ctx, **{k: float(v)})
    params = params_of(cfg)
    est = make_classifier(cfg.policy.classifier, cfg.policy.params)
    recs = [r for r in effective([r for _, r, _ in log.records]) if r.state is not None]
    X = params.normalise([r.state.vector for r in recs])
    y = np.array([r.action for r in recs])
    print(f"{path}: {len(recs)} records, {Counter(y.tolist())}")
    # cross_validated keeps the order of KFold's test folds: map back to the records
    from sklearn.model_selection import KFold

    order = np.concatenate(
        [
            test
            for _, test in KFold(n_splits=min(params.cv_folds, len(y)), shuffle=True, random_state=params.seed).split(X)
        ]
    )
    t, p, c, tau = thresholds(X, y, params, est)
    print("tau_conf (logged labels):", {a: round(v, 2) for a, v in tau.items()})
    if len(t) == len(order):
        wrong = np.nonzero(t != p)[0]
        by = Counter()
        conf = {}
        for i in wrong:
            k = kind_of(flat(recs[order[i]].state), ctx)
            by[(k, t[i], p[i])] += 1
            conf.setdefault(k, []).append(c[i])
        print(f"out-of-fold wrong: {len(wrong)} of {len(t)}")
        for k, v in sorted(conf.items(), key=lambda kv: -len(kv[1])):
            print(f"  {k:14s} {len(v):4d} wrong, mean confidence {np.mean(v):.2f}")
        for (k, a, b), n in by.most_common(12):
            print(f"    {k:14s} teacher {a:8s} policy {b:8s} x{n}")
        allk = Counter(kind_of(flat(r.state), ctx) for r in recs)
        print("  all points by kind:", dict(allk))
    if "--relabel" in sys.argv:
        y2 = np.array([task.oracle(flat(r.state), ctx)[0] for r in recs])
        print(f"relabelled: {int(np.sum(y2 != y))} of {len(y)} labels change")
        t2, p2, c2, tau2 = thresholds(X, y2, params, est)
        print(
            f"tau_conf (relabelled): { {a: round(v, 2) for a, v in tau2.items()} }, "
            f"out-of-fold wrong {int(np.sum(t2 != p2))} of {len(t2)}"
        )
    if "--follow" in sys.argv:
        # a teacher that demonstrates the robot's recommendation when it is acceptable: replay the states in
        # order, the recommendation from a policy fitted on the labels so far (refitted every 10 records)
        y3, model = [], None
        for i, r in enumerate(recs):
            best, ok = task.oracle(flat(r.state), ctx)
            if i >= params.min_points and (model is None or i % 10 == 0):
                model = fit_policy({f"p{j}": (recs[j].state.vector, y3[j]) for j in range(i)}, i, params, est)
            rec = model.query(params.normalise([r.state.vector]))[0][0] if model is not None else None
            y3.append(rec if rec in ok else best)
        y3 = np.array(y3)
        print(f"following acceptable recommendations: {int(np.sum(y3 != y))} of {len(y)} labels change")
        t3, p3, c3, tau3 = thresholds(X, y3, params, est)
        print(
            f"tau_conf (followed): { {a: round(v, 2) for a, v in tau3.items()} }, "
            f"out-of-fold wrong {int(np.sum(t3 != p3))} of {len(t3)}"
        )
        if len(t3) == len(order):
            conf = {}
            for i in np.nonzero(t3 != p3)[0]:
                conf.setdefault(kind_of(flat(recs[order[i]].state), ctx), []).append(c3[i])
            for k, v in sorted(conf.items(), key=lambda kv: -len(kv[1])):
                print(f"  {k:14s} {len(v):4d} wrong, mean confidence {np.mean(v):.2f}")

    # the live fit: tau_conf from the classifier's own out-of-fold probabilities
    pts = {f"p{i:05d}": (r.state.vector, r.action) for i, r in enumerate(recs)}
    m = fit_policy(pts, 1, params, est)
    oof = getattr(m.estimator, "oof_proba_", None)
    if oof is not None:
        ys = np.array([pts[k][1] for k in sorted(pts)])
        classes = np.asarray(m.estimator.classes_)
        pred, conf = classes[np.argmax(oof, axis=1)], oof.max(axis=1)
        print("live fit, out-of-fold confidence (p10/p50/p90) of right and wrong predictions:")

        def q(v) -> str:
            return "/".join(f"{x:.2f}" for x in np.percentile(v, [10, 50, 90])) if len(v) else "-"

        for a in params.actions:
            ok, bad = (pred == a) & (ys == a), (pred == a) & (ys != a)
            print(
                f"  {a:8s} tau_conf {m.tau_conf[a]:.2f}  right {int(ok.sum()):4d} at {q(conf[ok])}  "
                f"wrong {int(bad.sum()):3d} at {q(conf[bad])}  right but below tau_conf: "
                f"{float(np.mean(conf[ok] < m.tau_conf[a])) if ok.any() else 0.0:.0%}"
            )


if __name__ == "__main__":
    main()
