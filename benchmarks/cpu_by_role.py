"""Where a big fleet's CPU goes (issue 15: 100 robots at >= 1 tick/s on 2 cores): one `flexmlfd run`
of N robots over a short simulated span; every process's user+system CPU time sampled from
/proc/<pid>/stat until it exits, counted from the end of tick 0 (start-up and imports left out);
printed per role as CPU seconds in all, per process and per tick, and the share of the fleet's CPU.
The launcher (this process: the fleet's rendezvous) is a row of its own.
Asserts nothing; prints the load next to the figures.

    PYTHONPATH=. .venv/bin/python benchmarks/cpu_by_role.py 30 --span 20
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S  # utime + stime


def main() -> None:
    from fleet.config import SHIPPED, parse_sets
    from fleet.launch.launcher import overrides_from, run

    ap = argparse.ArgumentParser()
    ap.add_argument("robots", type=int)
    ap.add_argument("--span", type=float, default=20.0, help="simulated seconds")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    extra = {"clock.max_training_s": a.span, "clock.form_timeout_s": 240.0, **parse_sets(a.set)}
    procs: list = []
    last: dict[int, tuple[str, float]] = {}
    base: dict[int, float] = {}  # CPU at the end of tick 0
    done = threading.Event()
    me0: list[float] = []

    def sample(events: Path) -> None:
        while not done.is_set():
            started = events.exists() and events.stat().st_size > 0
            if started and not me0:
                me0.append(time.process_time())
            for p in list(procs):
                if p.popen is not None:
                    c = cpu_s(p.popen.pid)
                    if c is not None:
                        last[p.popen.pid] = (p.role, c)
                        if started:
                            base.setdefault(p.popen.pid, c)
            done.wait(0.5)

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix=f"cpu{a.robots}-") as d:
        threading.Thread(target=sample, args=(Path(d) / "events.jsonl",), daemon=True).start()
        s = run(
            str(SHIPPED / "beacon_homing.toml"),
            d,
            overrides_from(a.robots, "individual", a.seed, extra=extra),
            on_started=lambda ps, _s: procs.extend(ps),
        )
    done.set()
    me = time.process_time() - (me0[0] if me0 else 0.0)
    by: dict[str, list[float]] = {}
    for pid, (role, c) in last.items():
        by.setdefault(role, []).append(c - base.get(pid, c))  # a process restarted later: from its start
    by["launcher"] = [me]
    total = sum(sum(v) for v in by.values())
    ticks = max(1, s["ticks"] - 1)
    print(
        f"{a.robots} robots, {s['ticks']} ticks in {s['clock_wall_time_s']:.1f} s of clock wall time "
        f"({s['ticks_per_s']} ticks/s); load before {' '.join(f'{x:.1f}' for x in load0)}, "
        f"after {' '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )
    print("| role | processes | CPU s | per process | ms per tick (all) | share |")
    print("|---|---|---|---|---|---|")
    for role, v in sorted(by.items(), key=lambda kv: -sum(kv[1])):
        print(
            f"| {role} | {len(v)} | {sum(v):.1f} | {sum(v) / len(v):.2f} | {1000 * sum(v) / ticks:.0f} | "
            f"{100 * sum(v) / total:.0f}% |"
        )
    print(f"| all | {sum(len(v) for v in by.values())} | {total:.1f} | | {1000 * total / ticks:.0f} | 100% |")


if __name__ == "__main__":
    main()
