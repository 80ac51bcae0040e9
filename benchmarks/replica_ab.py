"""The LCI's copy of its policy against asking the policy service for every decision (docs/ARCHITECTURE.md
"The LCI's copy of its policy"): an individual policy's copy (``policy.replica`` true / false), or with
``--policy common`` the common policy's (``policy.shared_replica`` true / false): the same 7-robot
session to learned, per seed, the two runs one after the other. Prints markdown: wall and clock time,
ticks and demonstrations (the same session either way), and the decision's p50/p99 (state to action
in the LCI, from the LCIs' own timings: the median LCI and the worst). Asserts nothing; the machine's
load is printed next to each run.

    .venv/bin/python benchmarks/replica_ab.py --seeds 1,2,3 [--robots 7] [--span S] [--policy common]
"""

from __future__ import annotations

import argparse
import datetime
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from fleet_scale import load, measure  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--robots", type=int, default=7)
    ap.add_argument("--span", type=float, default=14400.0, help="clock.max_training_s (default: to learned)")
    ap.add_argument("--policy", choices=("individual", "common"), default="individual")
    a = ap.parse_args()
    switch = "policy.replica" if a.policy == "individual" else "policy.shared_replica"
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    now = f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M UTC}"
    print(f"{now}, commit {rev.stdout.strip()}, {a.robots} robots, {a.policy} policy ({switch})")
    print()
    print(
        "| seed | decisions | wall (clock) | ticks | demonstrations | asked the policy (its copy / the service) | "
        "decision p50 (worst LCI) | p99 (worst LCI) | load at the start |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for seed in [int(s) for s in a.seeds.split(",")]:
        runs = {}
        for replica in (True, False):
            lo = load()
            r = measure(a.robots, a.span, policy=a.policy, seed=seed, extra={switch: replica})
            what = "the LCI's copy" if replica else "every one a query"
            if not r["ok"]:
                print(f"| {seed} | {what} | failed: {r['error'][:200]} | | | | | | {lo} |")
                continue
            runs[replica] = r
            d = r.get("decisions") or {}
            asked, local = d.get("asked", 0), d.get("local", 0)
            print(
                f"| {seed} | {what} | {r['wall_s']:.1f} s ({r['clock_wall_s']:.1f} s) | {r['ticks']} | "
                f"{r['demonstrations']} | {asked} ({local} / {asked - local}) | "
                f"{d.get('p50_ms_median')} ms ({d.get('p50_ms_max')}) | {d.get('p99_ms_median')} ms "
                f"({d.get('p99_ms_max')}) | {lo} |",
                flush=True,
            )
        if len(runs) == 2:
            same = all(runs[True][k] == runs[False][k] for k in ("ticks", "demonstrations_per_robot", "learned"))
            print(f"| {seed} | the same session? | **{same}** (ticks, demonstrations per robot, learned) | | | | | | |")


if __name__ == "__main__":
    main()
