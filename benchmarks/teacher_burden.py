"""Where the teacher's effort goes, and what a variant changes: whole training sessions in one process
(``fleet.inproc.training``: the same demonstrations and simulated time as ``flexmlfd run``), then the
learned policies judged on fresh episodes with no teacher (``fleet.inproc.offline.evaluate``, as
``flexmlfd evaluate``).

For each variant, robot count and seed it prints one row: demonstrations, corrections and mode
switches (the teacher's labels and clicks), demonstrations per robot, episodes, whether it learned,
the demonstrations given after each robot's first request-free episode (the tail), the fresh-episode
scores (episodes completed, steps whose action the rules accept), and after each robot's first quiet
episode the share of its episodes without a request (quiet) and the share in which the whole fleet
was (fleetq: what the stopping rule waits for). Then the means per variant, robot count and seed set:
the quality on fresh episodes (mean and worst run) beside its price (labels, the teacher's time).

    .venv/bin/python benchmarks/teacher_burden.py --robots 1,7 --seeds 1,2,3 --policy individual \\
        --variant base: --variant auto1:teacher.autonomy_after=1 [--episodes 20] [--jobs 2] [--json OUT] [--figure PNG]
    .venv/bin/python benchmarks/teacher_burden.py --robots 3 --seeds both:3    # tuning and held-out, side by side

Seeds (``fleet.experiments.seeds``, DESIGN.md "Seeds: tune on some, report on others"): ``tune`` is seeds
1-10, where choices are made; ``heldout`` is seeds 101-110, run once per change that affects learning and
never tuned on; ``both``, ``NAME:K`` (the first K of a set) or a list (``1,2,101``; a bare number is that
seed). The means keep the sets apart, one row each, never pooled.

A variant is NAME:KEY=VALUE,KEY=VALUE (dotted config overrides, as ``--set``, and ``features=nr`` or
``features=capacity-bool`` as ``experiment --features``; without it, the config's features, as
``experiment``); ``NAME:`` alone is the config as it is. ``--why`` also names, per run, where the
corrections, the demonstrations and the fresh episodes' unacceptable steps come from.

A config that lists its robots one by one (ball sorting, playground) keeps its fleet: ``--robots`` must
give its size. A heterogeneous fleet (the playground's humanoids and quadrupeds), which ``evaluate``
refuses, is judged on fresh episodes by ``benchmarks/fresh_any.py`` (each robot its own features).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path

from fleet.config import SHIPPED
from fleet.experiments.seeds import parse, set_of, split

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def parse_variant(text: str) -> tuple[str, dict]:
    from fleet.config import parse_sets

    name, _, rest = text.partition(":")
    return name, parse_sets([kv for kv in rest.split(",") if kv])


def one(job: tuple) -> dict:
    from fleet import metrics
    from fleet.config import load_config
    from fleet.experiments.runner import features_for
    from fleet.inproc.offline import Bundle, evaluate
    from fleet.inproc.training import train

    config, name, sets, robots, policy, seed, episodes, why = job
    sets = dict(sets)
    kind = sets.pop("features", None)  # nr | capacity-bool, as `experiment --features`; None: the config's
    feats = features_for(config, kind, robots) if kind else None
    over = {**sets, **({"features": feats} if feats else {}), "policy.mode": policy, "fleet.seed": seed}
    cfg = load_config(config, over)
    if cfg.robots.entries:  # listed robot by robot (ball sorting, playground): not resized, --robots must agree
        if len(cfg.robot_ids) != robots:
            raise ValueError(f"{config} lists {len(cfg.robot_ids)} robots: give --robots {len(cfg.robot_ids)}")
    else:
        cfg = load_config(config, {**over, "robots.count": robots})
    t0 = time.perf_counter()
    labels: list = []
    if why:  # record every demonstration and correction the teacher starts (benchmarks/burden_why.py)
        from burden_why import spy_teacher

        import fleet.inproc.training as it

        it.TeacherCore = spy_teacher(labels)
    r = train(cfg, keep=True)
    per_ep = metrics.requests_per_episode(r.records)
    # demonstrations after each robot's first episode without a request (the tail)
    tail = 0
    first_quiet = {}
    by_robot_demos = {}
    for rec in r.records:
        by_robot_demos.setdefault(rec.robot, []).append((rec.episode, rec.demonstrations))
    for rid, row in per_ep.items():
        q = next((e for e, n in enumerate(row) if n == 0), None)
        first_quiet[rid] = q
        if q is not None:
            before = max((d for e, d in by_robot_demos[rid] if e <= q), default=0)
            tail += r.demonstrations[rid] - before
    # after its first quiet episode, how often is a robot quiet, and how often is the whole fleet (the
    # stopping rule needs every robot quiet in the same episode: about the product of the robots' shares)
    shares = [
        sum(n == 0 for n in row[q:]) / len(row[q:])
        for rid, row in per_ep.items()
        if (q := first_quiet[rid]) is not None
    ]
    n_ep = len(next(iter(per_ep.values()), []))
    start = max((q for q in first_quiet.values() if q is not None), default=0)
    fleet_quiet = [all(row[e] == 0 for row in per_ep.values()) for e in range(start, n_ep)]
    out = {
        "variant": name,
        "sets": sets,
        "robots": robots,
        "policy": policy,
        "seed": seed,
        "seed_set": set_of(seed),
        "learned": r.learned,
        "robot_quiet_share": round(sum(shares) / len(shares), 3) if shares else None,
        "fleet_quiet_share": round(sum(fleet_quiet) / len(fleet_quiet), 3) if fleet_quiet else None,
        "demonstrations": r.demonstrations_total,
        "corrections": sum(r.corrections.values()),
        "mode_switches": r.switches,
        "teacher_s": round(r.teacher_s, 1),
        "per_robot": r.demonstrations,
        "episodes": r.episodes,
        "training_time_s": r.training_time_s,
        "tail_demonstrations": tail,
        "first_quiet_episode": first_quiet,
        "requests_per_episode": per_ep,
        "train_wall_s": round(r.wall_time_s, 1),
        "fit_s": round(r.fit_s, 1),
    }
    if episodes and cfg.heterogeneous:  # evaluate takes one state and action set; each robot its own here
        from fresh_any import evaluate_fleet

        ev = evaluate_fleet(cfg, r.models, r.params, episodes, seed=1000 + seed)
        out.update(eval_completed=ev["success_rate"], eval_acceptable=ev["agreement"])
    elif episodes:
        pid0 = next(iter(r.params))
        bundle = Bundle(
            policy,
            r.models,
            r.params[pid0],
            list(cfg.feature_names),
            list(cfg.actions),
            cfg.policy.classifier,
            counts={p: {"points": m.points} for p, m in r.models.items()},
        )
        ev = evaluate(cfg, bundle, episodes, seed=1000 + seed)
        out.update(eval_completed=ev["success_rate"], eval_acceptable=ev["agreement"])
        if why:
            from burden_why import fresh_mistakes

            out["fresh_why"] = fresh_mistakes(cfg, bundle, episodes, seed=1000 + seed)
    if why:
        from burden_why import summarise_labels

        from fleet.domains import load_domain

        out["labels_why"] = summarise_labels(labels, load_domain(cfg.fleet.task).rules().context(cfg))
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def fmt(r: dict) -> str:
    pr = list(r["per_robot"].values())
    ev = (
        f"{100 * r['eval_completed']:5.0f} % {100 * r['eval_acceptable']:5.1f} %"
        if "eval_completed" in r
        else "      -       -"
    )
    return (
        f"{r['variant']:<14} {r['robots']:>3} {r['policy']:<10} {r['seed_set']:<7} {r['seed']:>4} "
        f"{str(r['learned']):<5} {r['demonstrations']:>6} {r['corrections']:>5} {r['mode_switches']:>4} "
        f"{r['teacher_s']:>7.0f} {min(pr):>4}-{max(pr):<4} "
        f"{r['episodes']:>4} {r['training_time_s']:>7.0f} {r['tail_demonstrations']:>6} {ev} {r['wall_s']:>6.1f} "
        f"{_pct(r['robot_quiet_share']):>6} {_pct(r['fleet_quiet_share']):>6}"
    )


def mean_line(rs: list[dict], n: int) -> str:
    """One seed set's means: the price (labels, teacher time) beside the quality (fresh episodes)."""
    d = [r["demonstrations"] for r in rs]
    sd = statistics.stdev(d) if len(d) > 1 else 0.0
    ev = ""
    if all("eval_completed" in r for r in rs):
        ev = (
            f"  fresh {100 * statistics.fmean(r['eval_completed'] for r in rs):.0f} % / "
            f"{100 * statistics.fmean(r['eval_acceptable'] for r in rs):.1f} % "
            f"(worst {100 * min(r['eval_completed'] for r in rs):.0f} % / "
            f"{100 * min(r['eval_acceptable'] for r in rs):.1f} %)"
        )
    return (
        f"seeds {','.join(str(r['seed']) for r in rs)}: demos {statistics.fmean(d):6.1f} ± {sd:5.1f}  corr "
        f"{statistics.fmean(r['corrections'] for r in rs):5.1f}  labels "
        f"{statistics.fmean(r['demonstrations'] + r['corrections'] for r in rs):6.1f}  per robot "
        f"{statistics.fmean(d) / n:5.1f}  teacher {statistics.fmean(r['teacher_s'] for r in rs):6.0f} s  "
        f"learned {sum(r['learned'] for r in rs)}/{len(rs)}{ev}"
    )


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


HEAD = (
    f"{'variant':<14} {'N':>3} {'policy':<10} {'set':<7} {'seed':>4} {'lrnd':<5} {'demos':>6} {'corr':>5} "
    f"{'mode':>4} {'teach_s':>7} {'per robot':<9} {'eps':>4} {'train_s':>7} {'tail':>6} {'fresh ok':>7} "
    f"{'accept':>7} {'wall':>6} {'quiet':>6} {'fleetq':>6}"
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(SHIPPED / "beacon_homing.toml"))
    ap.add_argument("--robots", default="1,7")
    ap.add_argument(
        "--seeds",
        default="1,2,3",
        help="tune (1-10), heldout (101-110), both, NAME:K (e.g. both:3), or a list (1,2,101); default 1,2,3",
    )
    ap.add_argument("--policy", default="individual")
    ap.add_argument("--variant", action="append", default=[], help="NAME:KEY=VALUE,... (repeat)")
    ap.add_argument("--episodes", type=int, default=20, help="fresh episodes to judge each learned policy (0: none)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--why",
        action="store_true",
        help="also name where the corrections, demonstrations and the "
        "fresh episodes' unacceptable steps come from (benchmarks/burden_why.py)",
    )
    ap.add_argument("--json", help="also write every row to this JSON file")
    ap.add_argument(
        "--figure",
        help="also draw each variant's requests per episode, every robot, of its largest fleet's first seed (PNG)",
    )
    a = ap.parse_args()
    try:
        seeds = parse(a.seeds, bare_is_count=False)
    except ValueError as exc:
        ap.error(str(exc))
    variants = [parse_variant(v) for v in (a.variant or ["config:"])]
    jobs = [
        (a.config, name, sets, n, pol, s, a.episodes, a.why)
        for name, sets in variants
        for pol in a.policy.split(",")
        for n in map(int, a.robots.split(","))
        for s in seeds
    ]
    print(HEAD, flush=True)
    rows = []
    with mp.get_context("spawn").Pool(max(1, a.jobs)) as pool:
        for r in pool.imap(one, jobs):
            rows.append(r)
            print(fmt(r), flush=True)
            if a.why:
                for key in ("labels_why", "fresh_why"):
                    if key in r:
                        print(f"    {key}: {json.dumps(r[key])}", flush=True)
    print(
        "\nmeans over seeds, each seed set apart (never pooled): demos ± sd, corrections, labels (demos +"
        " corrections), per robot, the teacher's time, learned; fresh completed / acceptable, mean (worst run)"
    )
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["variant"], r["policy"], r["robots"]), []).append(r)
    for (v, pol, n), all_rs in groups.items():
        by_set = split([r["seed"] for r in all_rs])
        for name, ss in by_set.items():
            print(f"  {v:<14} {pol:<10} N={n:<3} {name:<7} {mean_line([r for r in all_rs if r['seed'] in ss], n)}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    if a.figure:
        from fleet.experiments.plots import tail

        panels = {}
        for (v, pol, n), rs in groups.items():
            if n == max(k[2] for k in groups if k[:2] == (v, pol)):
                r = min(rs, key=lambda r: r["seed"])
                panels[
                    f"{v}, {pol}, {n} robots, seed {r['seed']}: {r['demonstrations']} demonstrations, "
                    f"{r['corrections']} corrections"
                ] = r["requests_per_episode"]
        print(f"figure: {tail(panels, Path(a.figure), 'requests per episode, each robot')}")


if __name__ == "__main__":
    main()
