"""The papers' metrics, as pure functions of a run's per-tick records (simulated seconds).

A record is one LCI's event of one tick: {"t": tick, "time": s, "r": robot, "k": kind, "p": pending,
"q": request id, "d": demonstrations so far, "c": corrections so far, "m": mode, "e": episode}.
"""
from __future__ import annotations

from collections import defaultdict


def compact(ev) -> dict:
    """One LCI event (fleet.bus.messages.LciEvent) of one tick as a record."""
    return {"t": ev.tick, "time": ev.time, "e": ev.episode, "r": ev.robot, "k": ev.kind, "a": ev.action,
            "p": ev.pending, "q": ev.request_id, "d": ev.demonstrations, "c": ev.corrections, "m": ev.mode}


def by_tick(records: list[dict]) -> dict[int, list[dict]]:
    out: dict[int, list[dict]] = defaultdict(list)
    for r in records:
        out[r["t"]].append(r)
    return dict(out)


def longest_request_period(records: list[dict], tick_s: float) -> float:
    """Attention demand: the longest continuous period with at least one request pending."""
    ticks = by_tick(records)
    best = run = 0
    prev = None
    for t in sorted(ticks):
        busy = any(r["p"] for r in ticks[t])
        run = run + 1 if busy and (prev is None or t == prev + 1) else (1 if busy else 0)
        best = max(best, run)
        prev = t
    return best * tick_s


def simultaneous_requests(records: list[dict], tick_s: float) -> dict[int, float]:
    """Time (s) spent with exactly k requests pending, per k."""
    out: dict[int, float] = defaultdict(float)
    for rows in by_tick(records).values():
        out[sum(1 for r in rows if r["p"])] += tick_s
    return dict(sorted(out.items()))


def request_waits(records: list[dict], tick_s: float) -> list[dict]:
    """Every request: robot, id, start time and how long it was pending (request to answer/withdrawal)."""
    open_: dict[tuple[str, int], dict] = {}
    for r in sorted(records, key=lambda r: (r["t"], r["r"])):
        if r["p"] and r["q"] is not None:
            key = (r["r"], r["q"])
            if key not in open_:
                open_[key] = {"robot": r["r"], "request_id": r["q"], "start": r["time"], "ticks": 0}
            open_[key]["ticks"] += 1
    out = []
    for w in open_.values():
        w["wait_s"] = w.pop("ticks") * tick_s
        out.append(w)
    return sorted(out, key=lambda w: (w["start"], w["robot"]))


def mean_wait(records: list[dict], tick_s: float) -> float:
    waits = request_waits(records, tick_s)
    return sum(w["wait_s"] for w in waits) / len(waits) if waits else 0.0


def autonomy_series(records: list[dict], tick_s: float, window_s: float, every_s: float | None = None,
                    robot: str | None = None) -> list[list[float]]:
    """[time, fraction of steps executed autonomously] over a sliding window (Fig. 5 / 3).
    Steps are robot-ticks in CBA or autonomous mode; ``robot`` restricts to one robot."""
    ticks = by_tick([r for r in records if robot is None or r["r"] == robot])
    if not ticks:
        return []
    every = max(1, int(round((every_s or window_s / 3) / tick_s)))
    win = max(1, int(round(window_s / tick_s)))
    order = sorted(ticks)
    auto = [sum(1 for r in ticks[t] if r["k"] == "autonomous") for t in order]
    steps = [sum(1 for r in ticks[t] if r["m"] in ("cba", "autonomous")) for t in order]
    out = []
    sa = ss = 0
    for i in range(len(order)):
        sa += auto[i]
        ss += steps[i]
        if i >= win:
            sa -= auto[i - win]
            ss -= steps[i - win]
        if (i + 1) % every == 0 or i == len(order) - 1:
            out.append([round((order[i] + 1) * tick_s, 6), round(sa / ss, 6) if ss else 0.0])
    return out


ACTIVE = ("cba", "non_interactive", "autonomous")  # modes in which a robot takes steps (not off, not manual)


def waiting_fraction(records: list[dict]) -> dict[str, float]:
    """Per robot, the fraction of its steps spent waiting for a demonstration (steps: ticks in an
    active mode, so a staggered robot's ticks before it joined do not count)."""
    n: dict[str, int] = defaultdict(int)
    w: dict[str, int] = defaultdict(int)
    for r in records:
        if r.get("m", "cba") not in ACTIVE:
            continue
        n[r["r"]] += 1
        w[r["r"]] += 1 if r["p"] else 0
    return {k: w[k] / n[k] for k in sorted(n)}


def waiting_series(records: list[dict], tick_s: float, bin_s: float) -> list[list[float]]:
    """[end of bin, fraction of robot-steps spent waiting for a demonstration] per bin of ``bin_s``
    over training (Fig. 11 / 10): the fleet's mean percentage of time waiting as training goes on."""
    per = max(1, int(round(bin_s / tick_s)))
    n: dict[int, int] = defaultdict(int)
    w: dict[int, int] = defaultdict(int)
    for r in records:
        if r.get("m", "cba") not in ACTIVE:
            continue
        b = r["t"] // per
        n[b] += 1
        w[b] += 1 if r["p"] else 0
    return [[round((b + 1) * per * tick_s, 6), round(w[b] / n[b], 6)] for b in sorted(n)]


def requests_per_episode(records: list[dict]) -> dict[str, list[int]]:
    """Per robot, the demonstration requests it made in each episode, episode 0 first: the tail of
    training (how long each robot keeps asking after it first had a quiet episode)."""
    n = 1 + max((r["e"] for r in records), default=-1)
    out: dict[str, list[int]] = {}
    for r in records:
        row = out.setdefault(r["r"], [0] * n)
        if r["k"] == "request":
            row[r["e"]] += 1
    return dict(sorted(out.items()))


def mode_changes(records: list[dict]) -> dict[str, int]:
    """Per robot, how often its mode changed after it first took part (a staggered robot's join from
    "off" is not a change): the teacher's switches to autonomous, back to CBA, off or manual."""
    last: dict[str, str] = {}
    out: dict[str, int] = defaultdict(int)
    for r in sorted(records, key=lambda r: (r["t"], r["r"])):
        m = r.get("m", "cba")
        prev = last.get(r["r"])
        if prev is None:
            if m in ACTIVE:
                last[r["r"]] = m
            continue
        if m != prev:
            out[r["r"]] += 1
            last[r["r"]] = m
    return {k: out.get(k, 0) for k in sorted(set(last) | set(out))}


def return_on_human_effort(successes: int, teacher_s: float, untaught: float | None = None) -> float:
    """Fleet-DAgger's ROHE, here successful (completed) episodes per minute of teacher time.

    When the teacher spent no time: ``untaught`` if given, else infinite if an episode succeeded and 0
    if none did (what a run's summary says; the experiments' aggregates pass 0.0, so a mean over seeds
    stays finite)."""
    if teacher_s > 0:
        return successes / (teacher_s / 60.0)
    if untaught is not None:
        return untaught
    return float("inf") if successes else 0.0


def final_counts(records: list[dict]) -> tuple[dict[str, int], dict[str, int]]:
    """Demonstrations and corrections per robot (the cumulative counts of each robot's last record)."""
    last: dict[str, dict] = {}
    for r in records:
        if r["r"] not in last or r["t"] >= last[r["r"]]["t"]:
            last[r["r"]] = r
    return ({k: v["d"] for k, v in sorted(last.items())}, {k: v["c"] for k, v in sorted(last.items())})


def training_time(episodes: list[dict], learned: bool, ticks: int, tick_s: float) -> float:
    """Start to learned: the end of the episode that made the run learned (the last of
    ``clock.clean_episodes`` clean ones in a row), else the whole run."""
    marked = any(ep.get("learned") for ep in episodes)  # episode lists written before the mark: the first clean
    for ep in episodes:
        if ep.get("learned") if marked else ep.get("clean"):
            return ep["end_time"]
    return ticks * tick_s


def summary(records: list[dict], episodes: list[dict], learned: bool, ticks: int, tick_s: float, *, robots: list[str],
            policy: str, seed: int, window_s: float, teacher_busy_s: float | None = None) -> dict:
    demos, corrs = final_counts(records)
    demos = {r: demos.get(r, 0) for r in robots}
    corrs = {r: corrs.get(r, 0) for r in robots}
    train_s = training_time(episodes, learned, ticks, tick_s)
    completed = sum(1 for e in episodes if e.get("completed"))
    extra = {}
    if teacher_busy_s is not None:
        extra = {"teacher_time_s": round(teacher_busy_s, 6),
                 "return_on_human_effort": round(return_on_human_effort(completed, teacher_busy_s), 6)}
    return {
        "robots": len(robots),
        "policy": policy,
        "seed": seed,
        "episodes": len(episodes),
        "episodes_completed": completed,
        "demonstrations_total": sum(demos.values()),
        "demonstrations_per_robot": demos,
        "corrections_total": sum(corrs.values()),
        "corrections_per_robot": corrs,
        "requests_total": len(request_waits(records, tick_s)),
        "mode_changes_total": sum(mode_changes(records).values()),
        "training_time_s": round(train_s, 6),
        "longest_request_period_s": round(longest_request_period(records, tick_s), 6),
        "mean_wait_s": round(mean_wait(records, tick_s), 6),
        "time_with_k_requests_s": {str(k): round(v, 6) for k, v in simultaneous_requests(records, tick_s).items()},
        "waiting_fraction": {k: round(v, 6) for k, v in waiting_fraction(records).items()},
        "autonomy": autonomy_series(records, tick_s, window_s),
        "waiting_over_time": waiting_series(records, tick_s, window_s),
        **extra,
        "learned": bool(learned),
        "ticks": ticks,
    }
