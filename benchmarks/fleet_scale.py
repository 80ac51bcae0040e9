"""One `flexmlfd run` of N robots for a fixed short simulated span, watched from outside: how long the
fleet takes to form (each role's processes that logged "up", over time), the Zenoh TCP links among its
processes, resident memory per role (RSS and PSS from /proc), whether scikit-learn / matplotlib are
mapped into each role, and the run's ticks/s, or what happened if it did not run. Prints one JSON line
(and, with --trace, the formation samples). Asserts nothing.

    .venv/bin/python benchmarks/fleet_scale.py 60 --span 10 [--form-timeout 400] [--trace]

Used by benchmarks/bench.py for the fleet sizes it reports.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

UP = re.compile(rb" up(?: \(|:| in )")


def load() -> str:
    """The machine's load averages (1, 5, 15 min), as every benchmark prints them next to its figures."""
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def rss_pss_kb(pid: int) -> tuple[int, int]:
    rss = pss = 0
    try:
        for line in open(f"/proc/{pid}/smaps_rollup"):
            if line.startswith("Rss:"):
                rss = int(line.split()[1])
            elif line.startswith("Pss:"):
                pss = int(line.split()[1])
    except OSError:
        pass
    return rss, pss


def maps_has(pid: int, *names: str) -> list[str]:
    try:
        text = open(f"/proc/{pid}/maps").read()
    except OSError:
        return []
    return [n for n in names if f"/{n}/" in text]


def socket_inodes(pid: int) -> set[int]:
    out = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                out.add(int(target[8:-1]))
    except OSError:
        pass
    return out


def established_links(pids: list[int]) -> int:
    """TCP connections established between the given processes (each counted once)."""
    ours = set().union(*(socket_inodes(p) for p in pids)) if pids else set()
    ends = 0
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            for line in open(table).readlines()[1:]:
                f = line.split()
                if f[3] == "01" and int(f[9]) in ours:
                    ends += 1
        except OSError:
            pass
    return ends // 2


def is_up(log: Path) -> bool:
    try:
        return bool(UP.search(log.read_bytes()))
    except OSError:
        return False


def decisions(proc_dir: Path) -> dict:
    """The LCIs' own decision times (state to action), from their logs' last line about them: the worst
    p50 and p99 over the robots, and how many decisions in all."""
    pat = re.compile(
        r"decisions: (\d+) \((\d+) asked the policy(?:, (\d+) of them its copy here)?\), p50 ([\d.]+) ms, "
        r"p99 ([\d.]+) ms"
    )
    rows = []
    for f in sorted(proc_dir.glob("lci-*.log")):
        found = pat.findall(f.read_text(errors="replace"))
        if found:
            n, asked, local, p50, p99 = found[-1]
            rows.append((float(n), float(asked), float(p50), float(p99), float(local or 0)))
    if not rows:
        return {}
    return {
        "lcis": len(rows),
        "n": int(sum(r[0] for r in rows)),
        "asked": int(sum(r[1] for r in rows)),
        "local": int(sum(r[4] for r in rows)),  # of them answered by the LCI's copy of its policy (policy.replica)
        "p50_ms_median": sorted(r[2] for r in rows)[len(rows) // 2],
        "p50_ms_max": max(r[2] for r in rows),
        "p99_ms_median": sorted(r[3] for r in rows)[len(rows) // 2],
        "p99_ms_max": max(r[3] for r in rows),
    }


def measure(
    robots: int,
    span_s: float,
    form_timeout_s: float = 0.0,
    policy: str = "individual",
    seed: int = 1,
    extra: dict | None = None,
    trace: bool = False,
) -> dict:
    from fleet.config import SHIPPED
    from fleet.launch.launcher import overrides_from, run

    sets = {"clock.max_training_s": span_s, **(extra or {})}
    if form_timeout_s:
        sets["clock.form_timeout_s"] = form_timeout_s
    res: dict = {"robots": robots, "span_s": span_s, "processes": 0}
    samples: list[dict] = []
    started = threading.Event()
    procs_box: list = []
    done = threading.Event()

    def on_started(procs, _settings):
        procs_box.extend(procs)
        started.set()

    def sampler():
        started.wait()
        t0 = time.monotonic()
        peak: dict[str, list[int]] = {}
        libs: dict[str, list[str]] = {}
        formed_at = None
        while not done.is_set():
            pids = [p.popen.pid for p in procs_box if p.popen and p.popen.poll() is None]
            pids.append(os.getpid())  # the launcher (the fleet's rendezvous) runs in this process
            up: dict[str, int] = {}
            for p in procs_box:
                up[p.role] = up.get(p.role, 0) + is_up(p.log_path)
            total_rss = total_pss = 0
            checked: set[str] = set()
            for p in procs_box:
                if p.popen and p.popen.poll() is None:
                    rss, pss = rss_pss_kb(p.popen.pid)
                    total_rss += rss
                    total_pss += pss
                    cur = peak.setdefault(p.role, [0, 0, 0])
                    cur[0], cur[1] = max(cur[0], rss), max(cur[1], pss)
                    if rss and p.role not in checked:  # one process per role and sample: what it has mapped
                        checked.add(p.role)
                        have = libs.setdefault(p.role, [])
                        have += [
                            x
                            for x in maps_has(p.popen.pid, "sklearn", "matplotlib", "scipy", "pybullet")
                            if x not in have
                        ]
            s = {
                "t": round(time.monotonic() - t0, 1),
                "up": up,
                "alive": len(pids),
                "rss_mb": total_rss // 1024,
                "pss_mb": total_pss // 1024,
                "links": established_links(pids),
            }
            samples.append(s)
            if trace:
                print(json.dumps(s), flush=True)
            if formed_at is None and sum(up.values()) >= len(procs_box):
                formed_at = s["t"]
            done.wait(2.0 if robots < 50 else 4.0)
        res["peak_rss_mb_per_role"] = {r: v[0] // 1024 for r, v in peak.items()}
        res["peak_pss_mb_per_role"] = {r: v[1] // 1024 for r, v in peak.items()}
        res["libs_mapped_per_role"] = libs
        res["all_logged_up_s"] = formed_at

    th = threading.Thread(target=sampler, daemon=True)
    th.start()
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=f"bench{robots}-") as d:
        try:
            s = run(
                str(SHIPPED / "beacon_homing.toml"),
                d,
                overrides_from(robots, policy, seed, extra=sets),
                on_started=on_started,
            )
            res.update(
                ok=True,
                ticks=s["ticks"],
                ticks_per_s=s["ticks_per_s"],
                wall_s=s["wall_time_s"],
                clock_wall_s=s["clock_wall_time_s"],
                demonstrations=s["demonstrations_total"],
            )
            clock_log = (Path(d) / "proc" / "clock.log").read_text(errors="replace")
            m = re.search(r"fleet up in ([\d.]+) s", clock_log)
            res["fleet_up_s"] = float(m.group(1)) if m else None
            res["demonstrations_per_robot"] = s["demonstrations_per_robot"]
            res["learned"] = s["learned"]
            res["decisions"] = decisions(Path(d) / "proc")
            m = re.search(
                r"fits: (\d+), median ([\d.]+) ms, max ([\d.]+) ms, total ([\d.]+) s",
                (Path(d) / "proc" / "policy-service.log").read_text(errors="replace"),
            )
            res["fits"] = dict(zip(("n", "median_ms", "max_ms", "total_s"), map(float, m.groups()))) if m else None
        except Exception as exc:  # noqa: BLE001 - a benchmark reports what happened
            res.update(ok=False, error=str(exc)[:1500])
        res["total_s"] = round(time.monotonic() - t0, 1)
        done.set()
        th.join(timeout=10)
    res["processes"] = len(procs_box)
    if samples:
        res["max_links"] = max(x["links"] for x in samples)
        res["max_total_rss_mb"] = max(x["rss_mb"] for x in samples)
        res["max_total_pss_mb"] = max(x["pss_mb"] for x in samples)
        res["formation"] = [x for i, x in enumerate(samples) if i % max(1, len(samples) // 8) == 0][:10]
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("robots", type=int)
    ap.add_argument("--span", type=float, default=10.0, help="simulated seconds (clock.max_training_s)")
    ap.add_argument("--form-timeout", type=float, default=0.0, help="clock.form_timeout_s (0: the default)")
    ap.add_argument("--policy", default="individual")
    ap.add_argument("--set", action="append", default=[], help="more KEY=VALUE config settings")
    ap.add_argument("--trace", action="store_true", help="print every sample")
    a = ap.parse_args()
    from fleet.config import parse_sets

    print(json.dumps(measure(a.robots, a.span, a.form_timeout, a.policy, extra=parse_sets(a.set), trace=a.trace)))


if __name__ == "__main__":
    main()
