"""Offline CBA replay of the playground, for tuning the domain's parameters quickly (not a test).

All six worlds in this one process (teammates at their poses of the tick before, as the robot
processes do), each robot's policy from the policy service's own ``fit`` (same normalisation and
thresholds), the teacher's rules answering every request at once (no response time, so the counts are
not the fleet's), corrections of wrong autonomous actions, until an episode with neither.

    .venv/bin/python -W ignore benchmarks/playground_replay.py fleet/configs/playground.toml --episodes 20 \
        --set task.align_rad=0.2 --set 'policy.params={"C": 1000.0, "gamma": 30}' [--verbose-from 8]
"""

import argparse
import json

import numpy as np

from fleet.config import load_config
from fleet.domains import load_domain
from fleet.domains.interface import Peers
from fleet.dotted import resolve_dotted
from policy_service.model import params_of
from policy_service.policy import fit

ap = argparse.ArgumentParser()
ap.add_argument("config")
ap.add_argument("--seed", type=int, default=1)
ap.add_argument("--set", action="append", default=[])
ap.add_argument("--episodes", type=int, default=40)
ap.add_argument("--verbose-from", type=int, default=999)
a = ap.parse_args()
ov = {"fleet.seed": a.seed}
for s in a.set:
    k, v = s.split("=", 1)
    ov[k] = json.loads(v)
cfg = load_config(a.config, ov)
task = load_domain("playground").rules()
ctx = task.context(cfg)
ids = cfg.robot_ids
kind = load_domain("playground").world()
worlds = [kind.make(cfg, r) for r in ids]
ctxs = {r: task.for_robot(ctx, r) for r in ids}
rngs = [np.random.default_rng([a.seed, i, 7]) for i in range(len(ids))]
pids = {r: cfg.policy_id(r) for r in ids}
params = {p: params_of(cfg.for_policy(p)) for p in set(pids.values())}
est = resolve_dotted(cfg.policy.classifier)(**cfg.policy.params)
data = {p: {} for p in params}
models = {p: fit({}, 0, params[p], est) for p in params}
feat_names = {r: cfg.for_robot(r).feature_names for r in ids}
demos = {r: 0 for r in ids}
corr = {r: 0 for r in ids}
n = 0
for ep in range(a.episodes):
    for w in worlds:
        w.reset(ep)
    poses = {i: w.pose() for i, w in enumerate(worlds)}
    shared = {i: {} for i in range(len(ids))}
    feats = {
        i: w.sense(rngs[i], Peers(shared={}, poses={j: poses[j] for j in poses if j != i}))
        for i, w in enumerate(worlds)
    }
    ep_req = {r: 0 for r in ids}
    ep_corr = 0
    done = False
    for tick in range(1, 180):  # noqa: B007 (read after the loop)
        acts = {}
        dirty = set()
        for i, r in enumerate(ids):
            p = pids[r]
            x = [feats[i][f] for f in feat_names[r]]
            act, conf, d, auto = models[p].query(params[p].normalise([x]))[0]
            best, ok = task.oracle(feats[i], ctxs[r])
            if not auto and ep >= a.verbose_from and cfg.for_robot(r).feature_names[0] == "RecvdQRIOCall":
                m = models[p]
                why = "far" if d > m.tau_dist else "unsure"
                print(
                    "  REQ",
                    r,
                    why,
                    {k: round(v, 2) for k, v in feats[i].items()},
                    "best",
                    best,
                    "pred",
                    act,
                    round(conf, 2),
                    "tau",
                    round(m.tau_conf.get(act, 1), 2),
                    "d",
                    round(d, 3),
                    round(m.tau_dist, 3),
                )
            if not auto:
                n += 1
                data[p][f"{r}:{n}"] = (x, best)
                demos[r] += 1
                ep_req[r] += 1
                dirty.add(p)
                acts[i] = best
            else:
                acts[i] = act
                if act not in ok:
                    n += 1
                    data[p][f"{r}:{n}"] = (x, best)
                    corr[r] += 1
                    ep_corr += 1
                    dirty.add(p)
        for p in dirty:
            models[p] = fit(dict(data[p]), n, params[p], est)
        for i, w in enumerate(worlds):
            w.set_teammates({j: poses[j] for j in poses if j != i})
            w.step(acts[i])
        newposes = {i: w.pose() for i, w in enumerate(worlds)}
        newshared = {i: {k: v for k, v in feats[i].items() if k == "CalledAIBOs"} for i in feats}
        feats = {
            i: w.sense(
                rngs[i],
                Peers(
                    shared={j: newshared[j] for j in newshared if j != i}, poses={j: poses[j] for j in poses if j != i}
                ),
            )
            for i, w in enumerate(worlds)
        }
        poses = newposes
        by = {ids[i]: {**feats[i], "action": acts[i], "world": worlds[i].facts()} for i in feats}
        if task.episode_done(by, ctx):
            done = True
            break
    clean = done and sum(ep_req.values()) == 0 and ep_corr == 0
    print(
        ep,
        "done" if done else "TIMEOUT",
        tick * 0.5,
        "req",
        ep_req,
        "corr",
        ep_corr,
        "total demos",
        sum(demos.values()),
        "corr",
        sum(corr.values()),
        flush=True,
    )
    if clean:
        print(
            "LEARNED after",
            ep + 1,
            "episodes; demos",
            demos,
            "total",
            sum(demos.values()),
            "corrections",
            sum(corr.values()),
        )
        break
for p, m in models.items():
    print(
        p,
        "tau_conf",
        {k: round(v, 2) for k, v in m.tau_conf.items()},
        "tau_dist",
        round(m.tau_dist, 3),
        "points",
        m.points,
    )
