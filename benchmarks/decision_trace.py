"""Where a decision's time and a lockstep session's wall time go (issue 15), from one `flexmlfd run` with
timing marks (``fleet/trace.py``: ``FLEXMLFD_TRACE=DIR``; every process writes its marks, one monotonic
clock for all). Prints markdown; asserts nothing. The machine's load is printed next to the figures.

    .venv/bin/python benchmarks/decision_trace.py                 # 7 robots, individual, seed 1, to learned
    .venv/bin/python benchmarks/decision_trace.py --robots 7 --seed 2 --span 300 [--set k=v ...]
    .venv/bin/python benchmarks/decision_trace.py --dir TRACE_DIR  # analyse the marks of an earlier run

With the LCI's copy of its individual policy (``policy.replica``, the default) only each robot's first
decisions ask the service: ``--set policy.replica=false`` splits every decision's round trip.
A decision (an LCI's state to action, ``lci/node.py`` ``do_tick``) that asks the policy service is split
into: the query's way there (LCI send -> the service's Zenoh callback), its wait in the service's inbox
(behind other queries being answered, or for the main thread to wake and get the GIL), the answer
(predict + reply), the way back, and the LCI's own work; and whether a fit ran meanwhile. A tick
(clock announce t -> announce t+1) is split along its critical path: the clock's tick to the robot,
the robot's physics and sensing, its state to the LCI, the LCI waiting for the teacher's "done with
t-1" (demonstrations: log fsync, train, fit), the decision, the event to the clock, the clock's own work.
"""

from __future__ import annotations

import argparse
import collections
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet_scale import load  # noqa: E402

from fleet import trace  # noqa: E402


def pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p / 100 * len(xs)))] if xs else float("nan")


def ms(x) -> str:
    return f"{x * 1e3:.2f}"


def row(name, xs, total=None) -> str:
    s = (
        f"| {name} | {ms(pct(xs, 50))} | {ms(pct(xs, 90))} | {ms(pct(xs, 99))} | "
        f"{ms(max(xs) if xs else float('nan'))} | {ms(sum(xs) / max(1, len(xs)))}"
    )
    if total is not None:
        s += f" | {sum(xs):.1f} s ({sum(xs) / total:.0%})"
    return s + " |"


def marks(d: Path) -> dict[str, list]:
    return {f.stem: [(t / 1e9, w, k, x) for t, w, k, x in trace.read(f)] for f in sorted(d.glob("*.tsv"))}


def by(rows, what) -> dict[int, float]:
    """tick -> time of the first mark ``what`` of that tick."""
    out: dict[int, float] = {}
    for t, w, k, _ in rows:
        if w == what and k not in out:
            out[k] = t
    return out


def analyse(d: Path) -> dict:
    m = marks(d)
    lcis = {k[4:]: v for k, v in m.items() if k.startswith("lci-")}
    robots = {k[6:]: v for k, v in m.items() if k.startswith("robot-")}
    svc = next(v for k, v in m.items() if k.startswith("policy-"))
    clock = m["clock-main"]
    teacher = next((v for k, v in m.items() if k.startswith("teacher-")), [])

    # ---- the policy service's side of each query, matched to the LCI's in order, per robot
    fits = []
    open_fit = {}
    for t, w, _k, x in svc:
        if w == "fit_start":
            open_fit[x] = t
        elif w == "fit_end" and x in open_fit:
            fits.append((open_fit.pop(x), t, x))
    served = collections.defaultdict(list)  # robot -> [(in, take, replied)]
    pending_in = collections.defaultdict(list)
    cur: dict[str, float] = {}
    answering = []  # (take, replied) of every query, any robot
    for t, w, _k, x in svc:
        if w == "in:query":
            pending_in[x.rsplit("/", 2)[-2] if x.endswith("/query") else x].append(t)
        elif w == "take_query":
            cur[x] = t
        elif w == "replied_query" and x in cur:
            q_in = pending_in[x].pop(0) if pending_in[x] else cur[x]
            served[x].append((q_in, cur.pop(x), t))
            answering.append((served[x][-1][1], t))
    answering.sort()

    def fit_during(a, b) -> bool:
        return any(s < b and e > a for s, e, _ in fits)

    def behind(a, b, own) -> float:
        return sum(max(0.0, min(b, e) - max(a, s)) for s, e in answering if (s, e) != own and s < b and e > a)

    dec = collections.defaultdict(list)
    tail_rows = []
    for rid, rows in lcis.items():
        start, qs, qe, decided = by(rows, "tick"), by(rows, "q_start"), by(rows, "q_end"), by(rows, "decided")
        srv = served.get(rid, [])
        for i, t in enumerate(sorted(qs)):
            if t not in qe or t not in decided:
                continue
            if i >= len(srv):  # answered by the LCI's copy of its policy (policy.replica), after its queries
                dec["total_local"].append(decided[t] - start[t])
                continue
            q_in, take, rep = srv[i]
            total = decided[t] - start[t]
            parts = {
                "total": total,
                "round_trip": qe[t] - qs[t],
                "to_service": q_in - qs[t],
                "inbox_behind_queries": behind(q_in, take, (take, rep)),
                "answer": rep - take,
                "back_to_lci": qe[t] - rep,
                "lci_own": total - (qe[t] - qs[t]),
            }
            parts["inbox_wake_gil"] = (take - q_in) - parts["inbox_behind_queries"]
            parts["fit_running"] = float(fit_during(qs[t], qe[t]))
            for k, v in parts.items():
                dec[k].append(v)
            tail_rows.append(parts)
        for t in decided:
            if t not in qs:
                dec["total_unasked"].append(decided[t] - start[t])
    cut = pct(dec["total"], 99)
    tail = [r for r in tail_rows if r["total"] >= cut]

    # ---- the critical path of each tick
    ann, ready = by(clock, "announce"), by(clock, "ready")
    L = {
        r: {w: by(v, w) for w in ("clock", "private", "teacher_done", "tick", "decided", "tick_end")}
        for r, v in lcis.items()
    }
    R = {r: {w: by(v, w) for w in ("clock", "physics", "physics_end", "published")} for r, v in robots.items()}
    seg = collections.defaultdict(list)
    periods = []
    ticks = sorted(t for t in ann if t + 1 in ann and t in ready)
    for t in ticks:
        A, A1 = ann[t], ann[t + 1]
        ends = {r: L[r]["tick_end"].get(t) for r in L}
        if any(v is None for v in ends.values()):
            continue
        r = max(ends, key=ends.get)  # the LCI whose event came last
        lr, rr = L[r], R[r]
        try:
            priv, S, E = lr["private"][t], lr["tick"][t], ends[r]
            rc, ps, pe, pub = (
                rr["clock"][t],
                rr["physics"].get(t, rr["clock"][t]),
                rr["physics_end"].get(t, rr["clock"][t]),
                rr["published"][t],
            )
        except KeyError:
            continue
        periods.append(A1 - A)
        seg["clock -> robot (hop)"].append(rc - A)
        seg["robot waits (action, poses of t-1)"].append(max(0.0, ps - rc))
        seg["robot physics"].append(max(0.0, pe - ps))
        seg["robot sensing + publish"].append(pub - max(pe, rc))
        seg["robot -> LCI (hop)"].append(min(priv, S) - pub)
        seg["LCI waits for the teacher's done (t-1)"].append(max(0.0, S - max(priv, A)))
        seg["LCI decision + event"].append(E - S)
        seg["LCI event -> clock (hop, other inputs)"].append(ready[t] - E)
        seg["clock judges, writes, announces"].append(A1 - ready[t])
    # the teacher's side: commands per tick
    ev_in, done = by(teacher, "events_in"), by(teacher, "done")
    cmd_s = collections.defaultdict(float)
    ncmd = collections.Counter()
    st = None
    for t, w, k, _x in teacher:
        if w == "cmd_start":
            st = t
        elif w == "cmd_end" and st is not None:
            cmd_s[k] += t - st
            ncmd[k] += 1
            st = None
    teach = [done[t] - ev_in[t] for t in ticks if t in done and t in ev_in]
    lci_cmd = collections.defaultdict(list)
    for rows in lcis.values():
        c0 = c1 = None
        for t, w, _k, _x in rows:
            if w == "command":
                c0 = t
            elif w == "logged" and c0 is not None:
                lci_cmd["log append + fsync"].append(t - c0)
                c1 = t
            elif w == "trained" and c1 is not None:
                lci_cmd["train round trip (incl. fit)"].append(t - c1)
                c0 = c1 = None
    # the physics across robots: busy time
    phys = [e - s for rr in R.values() for t, s in rr["physics"].items() if (e := rr["physics_end"].get(t))]
    return {
        "dec": dec,
        "tail": tail,
        "seg": seg,
        "periods": periods,
        "teach": teach,
        "cmds": sum(ncmd.values()),
        "cmd_s": sum(cmd_s.values()),
        "lci_cmd": lci_cmd,
        "fits": [e - s for s, e, _ in fits],
        "phys": phys,
        "ticks": len(ticks),
    }


def report(a: dict, head: str) -> None:
    p = print
    p(head)
    p()
    dec = a["dec"]
    n = len(dec["total"])
    p(
        f"### Decisions that asked the policy service ({n}; {len(dec['total_unasked'])} did not ask: p50 "
        f"{ms(pct(dec['total_unasked'], 50))} ms, p99 {ms(pct(dec['total_unasked'], 99))} ms; "
        f"{len(dec['total_local'])} asked the LCI's copy of its policy: p50 {ms(pct(dec['total_local'], 50))} ms, "
        f"p99 {ms(pct(dec['total_local'], 99))} ms)"
    )
    p()
    p("| part (ms) | p50 | p90 | p99 | max | mean |")
    p("|---|---|---|---|---|---|")
    for k in (
        "total",
        "round_trip",
        "to_service",
        "inbox_behind_queries",
        "inbox_wake_gil",
        "answer",
        "back_to_lci",
        "lci_own",
    ):
        p(row(k, dec[k]))
    p()
    fr = sum(dec["fit_running"])
    p(f"- a fit ran during {fr:.0f} of {n} queries ({fr / max(1, n):.1%})")
    if a["tail"]:
        t = a["tail"]
        mean = {k: sum(r[k] for r in t) / len(t) for k in t[0]}
        p(
            f"- the slowest 1 % ({len(t)} decisions, >= {ms(pct(dec['total'], 99))} ms), mean parts: "
            + ", ".join(f"{k} {ms(v)}" for k, v in mean.items() if k not in ("total", "fit_running"))
            + f"; a fit ran during {mean['fit_running']:.0%} of them"
        )
    p()
    per = a["periods"]
    tot = sum(per)
    p(
        f"### A tick's critical path ({len(per)} ticks, {tot:.1f} s; period p50 {ms(pct(per, 50))} ms, p99 "
        f"{ms(pct(per, 99))} ms)"
    )
    p()
    p("| segment (ms) | p50 | p90 | p99 | max | mean | sum (share of the ticks' time) |")
    p("|---|---|---|---|---|---|---|")
    for k, v in a["seg"].items():
        p(row(k, v, tot))
    p()
    f = a["fits"]
    p(
        f"- the teacher: {a['cmds']} commands, {a['cmd_s']:.1f} s waiting for their acknowledgements; per tick "
        f"(its events in -> its done) p50 {ms(pct(a['teach'], 50))} ms, p99 {ms(pct(a['teach'], 99))} ms"
    )
    for k, v in a["lci_cmd"].items():
        p(f"- in the LCI, per command: {k} p50 {ms(pct(v, 50))} ms, p99 {ms(pct(v, 99))} ms, {sum(v):.1f} s in all")
    p(f"- fits: {len(f)}, p50 {ms(pct(f, 50))} ms, p99 {ms(pct(f, 99))} ms, {sum(f):.1f} s in all")
    ph = a["phys"]
    p(
        f"- physics, every robot: p50 {ms(pct(ph, 50))} ms, p99 {ms(pct(ph, 99))} ms, "
        f"{sum(ph):.1f} s in all (7 processes)"
    )


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    try:
        f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return -1.0


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds of each thread of a process so far, by thread name (Zenoh's runtime threads, the
    Python main thread as the process's own name)."""
    out: dict[str, float] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            head, tail = open(f"/proc/{pid}/task/{tid}/stat").read().rsplit(")", 1)
            name = head.split("(", 1)[1]
            f = tail.split()
            name = "main" if tid == str(pid) else name.rstrip("0123456789-") or name
            out[name] = out.get(name, 0.0) + (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            continue
    return out


def run(robots: int, seed: int, span: float | None, sets: dict, d: Path) -> dict:
    """One traced run; the summary, with the CPU seconds each role's processes used (sampled every
    0.5 s from /proc, the last sample before each ended) and the launcher's own."""
    import threading

    from fleet.config import SHIPPED
    from fleet.launch.launcher import overrides_from
    from fleet.launch.launcher import run as launch

    os.environ["FLEXMLFD_TRACE"] = str(d / "trace")
    extra = dict(sets)
    if span:
        extra["clock.max_training_s"] = span
    procs: list = []
    last: dict[int, tuple[str, float]] = {}
    threads: dict[int, tuple[str, dict]] = {}
    done = threading.Event()

    def sampler():
        while not done.is_set():
            for p in list(procs):
                if p.popen is not None:
                    c = cpu_s(p.popen.pid)
                    if c >= 0:
                        last[p.popen.pid] = (p.role, c)
                        threads[p.popen.pid] = (p.role, thread_cpu_s(p.popen.pid))
            done.wait(0.5)

    th = threading.Thread(target=sampler, daemon=True)
    th.start()
    t0, c0 = time.monotonic(), time.process_time()
    try:
        s = launch(
            str(SHIPPED / "beacon_homing.toml"),
            str(d / "out"),
            overrides_from(robots, "individual", seed, extra=extra),
            on_started=lambda ps, _s: procs.extend(ps),
        )
    finally:
        done.set()
        th.join(timeout=5)
    s["bench_wall_s"] = round(time.monotonic() - t0, 1)
    cpu = collections.Counter()
    for role, c in last.values():
        cpu[role] += c
    cpu["launcher"] = time.process_time() - c0
    s["cpu_s"] = dict(cpu)
    by_thread: dict[str, collections.Counter] = {}
    for role, ts in threads.values():
        by_thread.setdefault(role, collections.Counter()).update(ts)
    s["thread_cpu_s"] = {r: dict(c.most_common(6)) for r, c in by_thread.items()}
    return s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=7)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--span", type=float, default=None, help="clock.max_training_s (default: to learned)")
    ap.add_argument("--set", action="append", default=[], help="more KEY=VALUE config settings")
    ap.add_argument("--dir", help="analyse this trace directory instead of running")
    ap.add_argument("--keep", help="keep the run's files here")
    a = ap.parse_args()
    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    if a.dir:
        report(analyse(Path(a.dir)), f"## trace of {a.dir} (load now {load()})")
        return
    from fleet.config import parse_sets

    with tempfile.TemporaryDirectory(prefix="dtrace-") as tmp:
        d = Path(a.keep) if a.keep else Path(tmp)
        l0 = load()
        s = run(a.robots, a.seed, a.span, parse_sets(a.set), d)
        l1 = load()
        head = (
            f"## {a.robots} robots, individual, seed {a.seed}"
            f"{f', {a.span:g} s simulated' if a.span else ', to learned'}"
            f" ({datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M UTC}, commit {rev}"
            f"{' + changes' if subprocess.run(['git', '-C', str(ROOT), 'diff', '--quiet']).returncode else ''})\n\n"
            f"load (1, 5, 15 min) at the start {l0}, at the end {l1}; learned {s['learned']}, {s['ticks']} ticks, "
            f"{s['demonstrations_total']} demonstrations {json.dumps(s['demonstrations_per_robot'])}, wall "
            f"{s['wall_time_s']} s (clock {s['clock_wall_time_s']} s, {s['ticks_per_s']} ticks/s)"
        )
        cpu = s["cpu_s"]
        head += (
            "\n\nCPU seconds by role (all its processes): "
            + ", ".join(f"{k} {v:.1f}" for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]))
            + f"; {sum(cpu.values()):.1f} s in all over {s['wall_time_s']} s wall on {os.cpu_count()} cores"
            + "\n\nCPU seconds by thread (the busiest, per role): "
            + "; ".join(
                f"{r}: " + ", ".join(f"{n} {v:.1f}" for n, v in ts.items()) for r, ts in s["thread_cpu_s"].items()
            )
        )
        report(analyse(d / "trace"), head)


if __name__ == "__main__":
    main()
