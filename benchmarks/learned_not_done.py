"""Why a session stops "learned" while its policies fail fresh episodes (issue 25, item 3): which robots,
which states, and what the policy's confidence and d_NN were there; and what the session showed, before
it stopped, that could have said the policy was not done.

For each fleet size, policy and seed: a whole training session in one process (``fleet.inproc.training``,
the same session as ``flexmlfd run``), every LCI step observed; then the learned policies on fresh
episodes (seed + 1000, as ``teacher_burden.py`` and ``experiment``), every step judged by the rules.
Per run it prints

- the fresh episodes: completed, steps acceptable, and per robot the acceptable share;
- the unacceptable fresh steps: how many the policy was confident of (c >= tau_conf(a) and d_NN <=
  tau_dist: CBA would have acted, not asked) and how many it was not (CBA would have asked), with the
  confidence margin c - tau_conf(a) and d_NN / tau_dist, and their kinds (``burden_why.category``);
- the training session's end: the modes the robots were in during the clean episodes that stopped it,
  how many steps each acted on while unsure (autonomous mode: no request is made, so the stopping rule
  never sees it), and the robot's points;
- a judgement per robot: does its share of unsure steps in the clean episodes, or its points, or its mode,
  tell the robots that fail fresh episodes from those that do not?

    .venv/bin/python benchmarks/learned_not_done.py --robots 1,3 --policy individual --seeds tune [--json OUT]

Seeds as ``teacher_burden.py`` (``fleet.experiments.seeds``): choices are made on ``tune`` (1-10) only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def session(cfg):
    """The training session with every LCI step seen: (session, steps), steps = [(tick, robot, mode,
    kind, Answer | None)]."""
    from fleet.inproc.training import Session

    steps: list[tuple] = []
    holder: dict = {}

    def observe(tick, rid, step, model):
        steps.append((tick, rid, holder["s"].cores[rid].mode, step.kind, step.answer))

    s = Session(cfg, observe, keep=True)
    holder["s"] = s
    s.run()
    return s, steps


def ending(s, steps) -> dict:
    """What the clean episodes that ended training looked like, per robot."""
    eps = s.judge.episodes.list
    need = s.cfg.clock.clean_episodes
    clean = [e for e in eps[-need:] if e.get("clean")] if s.judge.episodes.learned else []
    ticks = {t for e in clean for t in range(e["start_tick"], e["end_tick"] + 1)}
    out: dict[str, dict] = {}
    for tick, rid, mode, _kind, ans in steps:
        if tick not in ticks:
            continue
        r = out.setdefault(rid, {"steps": 0, "unsure": 0, "modes": Counter()})
        r["steps"] += 1
        r["modes"][mode] += 1
        if ans is not None and not ans.autonomous:
            r["unsure"] += 1
    pts = {p: m.points for p, m in s.service.models.items()}
    for rid, r in out.items():
        r["modes"] = dict(r["modes"])
        r["unsure_share"] = round(r["unsure"] / r["steps"], 3) if r["steps"] else None
        r["points"] = pts.get(s.pids[rid])
    return out


def fresh(cfg, s, episodes: int, seed: int) -> dict:
    """The learned policies on fresh episodes; every unacceptable step with its confidence and d_NN."""
    from burden_why import category

    from fleet.domains import rules_of
    from fleet.inproc.offline import Bundle, autonomous_episodes

    task = rules_of(cfg)
    ctx = task.context(cfg)
    pid0 = next(iter(s.service.params_by))
    models = dict(s.service.models)
    bundle = Bundle(
        cfg.policy.mode,
        models,
        s.service.params_by[pid0],
        list(cfg.feature_names),
        list(cfg.actions),
        cfg.policy.classifier,
        counts={p: {"points": m.points} for p, m in models.items()},
    )
    per_robot: dict[str, list[int]] = {}
    bad: list[dict] = []

    def step(rid, f, answer):
        a, c, d, ok = answer
        r = per_robot.setdefault(rid, [0, 0])
        r[0] += 1
        best, accept = task.oracle(f, ctx)
        if a in accept:
            r[1] += 1
            return
        m = models[s.pids[rid]]
        tau = m.tau_conf.get(a, m.tau_conf.get("*", 1.0)) if isinstance(m.tau_conf, dict) else None
        bad.append(
            {
                "robot": rid,
                "kind": category(f, ctx, a),
                "confident": bool(ok),
                "margin": None if tau is None else round(c - tau, 3),
                "nn_ratio": round(d / m.tau_dist, 2) if m.tau_dist else None,
                "confidence": round(c, 3),
            }
        )

    per_ep, _ = autonomous_episodes(cfg, bundle, episodes, seed, step)
    return {
        "completed": sum(e["completed"] for e in per_ep),
        "episodes": len(per_ep),
        "acceptable": round(sum(v[1] for v in per_robot.values()) / max(1, sum(v[0] for v in per_robot.values())), 4),
        "per_robot": {r: round(v[1] / v[0], 3) for r, v in per_robot.items()},
        "bad": bad,
    }


def one(job) -> dict:
    from fleet.config import load_config

    config, robots, policy, seed, episodes = job
    cfg = load_config(config, {"robots.count": robots, "policy.mode": policy, "fleet.seed": seed})
    s, steps = session(cfg)
    end = ending(s, steps)
    fr = fresh(cfg, s, episodes, 1000 + seed)
    bad = fr.pop("bad")
    conf = [b for b in bad if b["confident"]]
    return {
        "robots": robots,
        "policy": policy,
        "seed": seed,
        "learned": s.judge.episodes.learned,
        "episodes": len(s.judge.episodes.list),
        "demonstrations": sum(c.demonstrations for c in s.cores.values()),
        "corrections": sum(c.corrections for c in s.cores.values()),
        "teacher_s": round(s.teacher.busy_s, 1),
        "fresh": fr,
        "unacceptable": len(bad),
        "unacceptable_confident": len(conf),
        "kinds_confident": dict(Counter(b["kind"].split("@")[0] for b in conf).most_common()),
        "kinds_unsure": dict(Counter(b["kind"].split("@")[0] for b in bad if not b["confident"]).most_common()),
        "margin_confident_median": statistics.median([b["margin"] for b in conf if b["margin"] is not None])
        if conf
        else None,
        "nn_ratio_median": statistics.median([b["nn_ratio"] for b in bad if b["nn_ratio"] is not None])
        if bad
        else None,
        "bad_by_robot": dict(Counter(b["robot"] for b in bad)),
        "ending": end,
    }


def show(r: dict) -> None:
    f = r["fresh"]
    print(
        f"N={r['robots']} {r['policy']} seed {r['seed']}: learned {r['learned']} after {r['episodes']} episodes, "
        f"{r['demonstrations']} demos + {r['corrections']} corr, teacher {r['teacher_s']:.0f} s; fresh "
        f"{f['completed']}/{f['episodes']} completed, {100 * f['acceptable']:.1f} % acceptable; "
        f"{r['unacceptable']} unacceptable steps, {r['unacceptable_confident']} of them confident "
        f"(median margin {r['margin_confident_median']}), median d_NN/tau_dist {r['nn_ratio_median']}",
        flush=True,
    )
    print(f"    confident mistakes: {r['kinds_confident']}  unsure mistakes: {r['kinds_unsure']}", flush=True)
    for rid, e in sorted(r["ending"].items()):
        print(
            f"    {rid}: fresh {100 * f['per_robot'].get(rid, 0):.1f} % ok ({r['bad_by_robot'].get(rid, 0)} bad); "
            f"clean episodes: modes {e['modes']}, unsure steps {e['unsure']}/{e['steps']}, points {e['points']}",
            flush=True,
        )


def main() -> None:
    import multiprocessing as mp

    from fleet.config import SHIPPED
    from fleet.experiments.seeds import parse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(SHIPPED / "beacon_homing.toml"))
    ap.add_argument("--robots", default="1,3")
    ap.add_argument("--policy", default="individual")
    ap.add_argument("--seeds", default="tune")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json")
    a = ap.parse_args()
    jobs = [
        (a.config, n, pol, s, a.episodes)
        for pol in a.policy.split(",")
        for n in map(int, a.robots.split(","))
        for s in parse(a.seeds, bare_is_count=False)
    ]
    rows = []
    with mp.get_context("spawn").Pool(max(1, a.jobs)) as pool:
        for r in pool.imap(one, jobs):
            rows.append(r)
            show(r)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
