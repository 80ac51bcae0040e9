"""`make bench`: issue 15's figures from one run on this machine, printed as markdown (commit the output
in docs/results/bench.md). Asserts nothing; every figure is next to the machine's load at the time.

    .venv/bin/python benchmarks/bench.py            # the full version (~15 min on an idle 2-core machine)
    .venv/bin/python benchmarks/bench.py --quick    # short spans, no 100-robot run (~4 min)

1. the same 7-robot individual session (beacon homing, seed 1) distributed (`flexmlfd run`) and in one
   process (fleet.inproc.training, as benchmarks/inproc_train.py): wall times, their ratio, and whether
   both give the same demonstrations;
2. ticks/s at 7, 30 and 100 robots over a fixed short simulated span (or what happened, and when);
3. resident memory per process of each role (RSS and PSS, /proc/<pid>/smaps_rollup), and whether
   scikit-learn / matplotlib / scipy are mapped into it;
4. p50/p99 of a decision (an LCI's state to action: with its copy of its individual policy, or through
   the policy service), from the LCIs' own timings; the same session with every decision a query
   (``policy.replica = false``), and the 7-robot common policy with every decision a query and with the
   LCIs' copies of it (``policy.shared_replica``);
5. fit time (fit + thresholds) against dataset size.
"""

from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from fleet_scale import load, measure  # noqa: E402


def mem_available_gb() -> float:
    for line in open("/proc/meminfo"):
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) / 2**20
    return 0.0


def out(line: str = "") -> None:
    print(line, flush=True)


def fit_vs_size(sizes) -> list[tuple[int, float, float]]:
    from policy_service.classifiers import CalibratedSVC
    from policy_service.policy import Params, fit

    rng = np.random.default_rng(0)
    actions = ("Forward", "Left", "Right", "Search", "Stop")
    P = Params(actions=actions, lows=(0,) * 10, highs=(1,) * 10, min_points=10)
    rows = []
    for n in sizes:
        X = rng.random((n, 10))
        y = np.array(actions)[np.argmax(X[:, :5], axis=1)]
        pts = {str(i): (list(x), a) for i, (x, a) in enumerate(zip(X, y))}
        ts = []
        for _ in range(3 if n <= 1000 else 1):
            t0 = time.perf_counter()
            m = fit(pts, 1, P, CalibratedSVC())
            ts.append(time.perf_counter() - t0)
        q = X[:1]
        t0 = time.perf_counter()
        for _ in range(200):
            m.query(q)
        rows.append((n, min(ts), (time.perf_counter() - t0) / 200))
    return rows


def inproc(robots: int, span_s: float | None) -> dict:
    from fleet.config import SHIPPED, load_config
    from fleet.inproc.training import train
    from fleet.launch.launcher import overrides_from

    sets = {"clock.max_training_s": span_s} if span_s else {}
    cfg = load_config(str(SHIPPED / "beacon_homing.toml"), overrides_from(robots, "individual", 1, extra=sets))
    t0 = time.monotonic()
    sys.stdout.flush()
    keep, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)  # pybullet's connect prints to the C stdout
    try:
        r = train(cfg)
    finally:
        os.dup2(keep, 1)
        os.close(null)
        os.close(keep)
    return {
        "wall_s": round(time.monotonic() - t0, 1),
        "learned": r.learned,
        "ticks": r.ticks,
        "demonstrations_per_robot": dict(r.demonstrations),
        "demonstrations": r.demonstrations_total,
        "fit_s": round(r.fit_s, 1),
    }


def row_scale(r: dict) -> str:
    if r.get("skipped"):
        return f"| {r['robots']} | {r['processes']} | skipped: {r['skipped']} | | | | | {r['load']} |"
    if not r["ok"]:
        err = r["error"].replace("\n", " / ").replace("|", "\\|")[:600]
        return (
            f"| {r['robots']} | {r['processes']} | **did not run** after {r['total_s']} s: {err} | | "
            f"{r.get('max_links', '')} | {r.get('max_total_rss_mb', '')} / {r.get('max_total_pss_mb', '')} | | "
            f"{r['load']} |"
        )
    return (
        f"| {r['robots']} | {r['processes']} | {r['ticks_per_s']} ticks/s ({r['ticks']} ticks in "
        f"{r['clock_wall_s']:.1f} s) | {r['fleet_up_s']} s | {r.get('max_links', '')} | "
        f"{r.get('max_total_rss_mb', '')} / {r.get('max_total_pss_mb', '')} | {r['total_s']} s | {r['load']} |"
    )


def decision_line(what: str, run: dict) -> str:
    d = run.get("decisions") or {}
    if not d:
        return f"{what}: no LCI said"
    return (
        f"{what}, {d['n']} decisions, {d['asked']} asked the policy ({d['local']} of them the LCI's copy, "
        f"{d['asked'] - d['local']} the policy service): p50 {d['p50_ms_median']} ms (worst LCI {d['p50_ms_max']} ms), "
        f"p99 {d['p99_ms_median']} ms (worst LCI {d['p99_ms_max']} ms)"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="short spans, no 100-robot run")
    ap.add_argument("--sizes", default="7,30,100", help="fleet sizes for ticks/s")
    a = ap.parse_args()
    t_all = time.monotonic()
    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    out(f"# bench ({'quick' if a.quick else 'full'})")
    out()
    out(
        f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M UTC}, commit {rev}, {os.cpu_count()} cores, "
        f"{mem_available_gb():.1f} GiB available"
    )
    out(f"`uptime` at the start: {subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
    out()

    l_fits = load()
    fits = fit_vs_size((50, 100, 300, 1000) if a.quick else (50, 100, 300, 1000, 3000))
    # 1. distributed vs in-process, the same session
    span7 = 300.0 if a.quick else None  # the full version: to learned (or the training cap)
    out(
        "## 1. The same 7-robot individual session (beacon homing, seed 1"
        + (f", {span7:.0f} s simulated)" if span7 else ", to learned)")
    )
    out()
    l0 = load()
    dist = measure(7, span7 or 14400.0)
    dist["load"] = l0
    l1 = load()
    inp = inproc(7, span7)
    out("| run | wall | ticks | learned | demonstrations | load (1, 5, 15 min) |")
    out("|---|---|---|---|---|---|")
    if dist["ok"]:
        out(
            f"| distributed (`flexmlfd run`, {dist['processes']} processes) | {dist['wall_s']:.1f} s (clock "
            f"{dist['clock_wall_s']:.1f} s) | {dist['ticks']} | {dist['learned']} | {dist['demonstrations']} | {l0} |"
        )
    else:
        out(f"| distributed | failed: {dist['error'][:300]} | | | | {l0} |")
    out(
        f"| in one process (fleet.inproc.training) | {inp['wall_s']:.1f} s | {inp['ticks']} | {inp['learned']} | "
        f"{inp['demonstrations']} | {l1} |"
    )
    out()
    if dist["ok"]:
        same = dist["demonstrations_per_robot"] == inp["demonstrations_per_robot"] and dist["ticks"] == inp["ticks"]
        out(
            f"- in-process / distributed wall: **{inp['wall_s'] / dist['wall_s']:.0%}** of the in-process speed "
            f"(distributed {dist['wall_s'] / inp['wall_s']:.2f}x slower; clock time only: "
            f"{inp['wall_s'] / dist['clock_wall_s']:.0%})"
        )
        out(
            f"- the same demonstrations per robot and ticks: **{same}** (distributed "
            f"{dist['demonstrations_per_robot']}, in-process {inp['demonstrations_per_robot']})"
        )
        f = dist.get("fits") or {}
        if f:
            out(
                f"- the policy service's fits: {f['n']:.0f}, median {f['median_ms']} ms, max {f['max_ms']} ms, "
                f"{f['total_s']} s in all (in-process: {inp['fit_s']} s of fits)"
            )
        out("- " + decision_line("**decision** (state to action in the LCI)", dist))
    # the same session with every decision a query to the policy service (policy.replica = false), and the
    # 7-robot common policy asked for every decision and decided with the LCIs' copies of it
    for what, policy, extra in (
        (
            "the same session, every decision a query to the policy service (`policy.replica = false`)",
            "individual",
            {"policy.replica": False},
        ),
        (
            "7 robots, common policy, every decision a query (`policy.shared_replica = false`)",
            "common",
            {"policy.shared_replica": False},
        ),
        (
            "7 robots, common policy, the LCIs' copies of it (`policy.shared_replica = true`)",
            "common",
            {"policy.shared_replica": True},
        ),
    ):
        lo = load()
        r = measure(7, span7 or 14400.0, policy=policy, extra=extra)
        if r["ok"]:
            out(
                f"- {what}: {r['wall_s']:.1f} s wall (clock {r['clock_wall_s']:.1f} s), {r['ticks']} ticks, "
                f"{r['demonstrations']} demonstrations; load {lo}"
            )
            out("  - " + decision_line("decision", r))
        else:
            out(f"- {what}: failed: {r['error'][:300]}; load {lo}")
    out()

    # 2. ticks/s by fleet size, 3. memory
    span = 10.0 if a.quick else 30.0
    out(f"## 2. Ticks/s by fleet size ({span:.0f} s simulated, individual, seed 1; zenoh.mode auto)")
    out()
    out(
        "| robots | processes | throughput | fleet up after | max TCP links | max RSS / PSS sum (MB) | whole run | "
        "load at its start |"
    )
    out("|---|---|---|---|---|---|---|---|")
    rows = [dict(dist, robots=7, span_s=span7)] if dist["ok"] else []
    if rows:
        out(row_scale(rows[0]) + " (the session of 1.)")
    for n in [int(x) for x in a.sizes.split(",") if int(x) != 7]:
        if a.quick and n > 50:
            continue
        need = n * 0.09 + 1.0  # GiB: ~85 MB PSS per robot + its LCI (clients of a router), measured
        if mem_available_gb() < need + 4:
            r = {
                "robots": n,
                "processes": 2 * n + 3,
                "skipped": f"needs ~{need:.0f} GiB, {mem_available_gb():.1f} GiB available",
                "load": load(),
            }
        else:
            lo = load()
            r = measure(n, span, form_timeout_s=240.0 if n >= 50 else 0.0)
            r["load"] = lo
        rows.append(r)
        out(row_scale(r))
    out()
    out("## 3. Resident memory per process (peak over the run, MB)")
    out()
    out("| robots | role | RSS | PSS | scikit-learn / matplotlib / scipy / pybullet mapped |")
    out("|---|---|---|---|---|")
    for r in rows:
        for role, rss in (r.get("peak_rss_mb_per_role") or {}).items():
            libs = ", ".join((r.get("libs_mapped_per_role") or {}).get(role, [])) or "none"
            out(f"| {r['robots']} | {role} | {rss} | {r['peak_pss_mb_per_role'].get(role, '')} | {libs} |")
    out()
    out("## 4. Fit time against dataset size (CalibratedSVC + thresholds, 10 features, 5 actions)")
    out()
    out(f"measured first, before any fleet ran; load {l_fits}")
    out()
    out("| points | fit | query |")
    out("|---|---|---|")
    for n, t_fit, t_q in fits:
        out(f"| {n} | {t_fit * 1e3:.1f} ms | {t_q * 1e6:.0f} us |")
    out()
    out(
        f"bench done in {time.monotonic() - t_all:.0f} s; `uptime` at the end: "
        f"{subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}"
    )


if __name__ == "__main__":
    main()
