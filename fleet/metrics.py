"""The papers' metrics, as pure functions of a run's per-tick records (simulated seconds).

A record (``EventRecord``) is one LCI's event of one tick, as OUT/events.jsonl keeps it, one JSON object
a line with these field names as keys.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, fields

# the keys of records written before they were words (read back by ``EventRecord.from_json``: an
# experiment's finished runs from an older version, read again for its report)
OLD_KEYS = {
    "t": "tick",
    "e": "episode",
    "r": "robot",
    "k": "kind",
    "a": "action",
    "p": "pending",
    "q": "request_id",
    "d": "demonstrations",
    "c": "corrections",
    "m": "mode",
}


@dataclass(slots=True)
class EventRecord:
    """One LCI's event (fleet.bus.messages.LciEvent) of one tick, the part the metrics use."""

    tick: int
    time: float
    episode: int
    robot: str
    kind: str  # autonomous | request | waiting | demonstrated | manual | idle (fleet.bus.messages.PER_TICK)
    action: str | None
    pending: bool  # a request of this robot is pending
    request_id: int | None
    demonstrations: int  # so far (cumulative)
    corrections: int  # so far
    mode: str = "cba"  # records written before modes existed have none: CBA

    @classmethod
    def of(cls, ev) -> EventRecord:
        """The record of an LCI event of one tick."""
        return cls(
            ev.tick,
            ev.time,
            ev.episode,
            ev.robot,
            ev.kind,
            ev.action,
            ev.pending,
            ev.request_id,
            ev.demonstrations,
            ev.corrections,
            ev.mode,
        )

    def as_json(self) -> dict:
        """The record as a line of OUT/events.jsonl holds it."""
        return {f: getattr(self, f) for f in FIELDS}

    @classmethod
    def from_json(cls, d: dict) -> EventRecord:
        """A line of OUT/events.jsonl; also one written with the old one-letter keys (``OLD_KEYS``)."""
        if "tick" not in d:
            d = {OLD_KEYS.get(k, k): v for k, v in d.items()}
        return cls(**{k: d[k] for k in FIELDS if k in d})


FIELDS = tuple(f.name for f in fields(EventRecord))


def read_records(path) -> list[EventRecord]:
    """The records of an events.jsonl file (also of one written with the old keys)."""
    with open(path) as f:
        return [EventRecord.from_json(json.loads(line)) for line in f if line.strip()]


def by_tick(records: list[EventRecord]) -> dict[int, list[EventRecord]]:
    out: dict[int, list[EventRecord]] = defaultdict(list)
    for r in records:
        out[r.tick].append(r)
    return dict(out)


def longest_request_period(records: list[EventRecord], tick_s: float) -> float:
    """Attention demand: the longest continuous period with at least one request pending."""
    ticks = by_tick(records)
    best = run = 0
    prev = None
    for t in sorted(ticks):
        busy = any(r.pending for r in ticks[t])
        run = run + 1 if busy and (prev is None or t == prev + 1) else (1 if busy else 0)
        best = max(best, run)
        prev = t
    return best * tick_s


def simultaneous_requests(records: list[EventRecord], tick_s: float) -> dict[int, float]:
    """Time (s) spent with exactly k requests pending, per k."""
    out: dict[int, float] = defaultdict(float)
    for rows in by_tick(records).values():
        out[sum(1 for r in rows if r.pending)] += tick_s
    return dict(sorted(out.items()))


def request_waits(records: list[EventRecord], tick_s: float) -> list[dict]:
    """Every request: robot, id, start time and how long it was pending (request to answer/withdrawal)."""
    open_: dict[tuple[str, int], dict] = {}
    for r in sorted(records, key=lambda r: (r.tick, r.robot)):
        if r.pending and r.request_id is not None:
            key = (r.robot, r.request_id)
            if key not in open_:
                open_[key] = {"robot": r.robot, "request_id": r.request_id, "start": r.time, "ticks": 0}
            open_[key]["ticks"] += 1
    out = []
    for w in open_.values():
        w["wait_s"] = w.pop("ticks") * tick_s
        out.append(w)
    return sorted(out, key=lambda w: (w["start"], w["robot"]))


def mean_wait(records: list[EventRecord], tick_s: float) -> float:
    waits = request_waits(records, tick_s)
    return sum(w["wait_s"] for w in waits) / len(waits) if waits else 0.0


def autonomy_series(
    records: list[EventRecord], tick_s: float, window_s: float, every_s: float | None = None, robot: str | None = None
) -> list[list[float]]:
    """[time, fraction of steps executed autonomously] over a sliding window (Fig. 5 / 3).
    Steps are robot-ticks in CBA or autonomous mode; ``robot`` restricts to one robot."""
    ticks = by_tick([r for r in records if robot is None or r.robot == robot])
    if not ticks:
        return []
    every = max(1, int(round((every_s or window_s / 3) / tick_s)))
    win = max(1, int(round(window_s / tick_s)))
    order = sorted(ticks)
    auto = [sum(1 for r in ticks[t] if r.kind == "autonomous") for t in order]
    steps = [sum(1 for r in ticks[t] if r.mode in ("cba", "autonomous")) for t in order]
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


def waiting_fraction(records: list[EventRecord]) -> dict[str, float]:
    """Per robot, the fraction of its steps spent waiting for a demonstration (steps: ticks in an
    active mode, so a staggered robot's ticks before it joined do not count)."""
    n: dict[str, int] = defaultdict(int)
    w: dict[str, int] = defaultdict(int)
    for r in records:
        if r.mode not in ACTIVE:
            continue
        n[r.robot] += 1
        w[r.robot] += 1 if r.pending else 0
    return {k: w[k] / n[k] for k in sorted(n)}


def waiting_series(records: list[EventRecord], tick_s: float, bin_s: float) -> list[list[float]]:
    """[end of bin, fraction of robot-steps spent waiting for a demonstration] per bin of ``bin_s``
    over training (Fig. 11 / 10): the fleet's mean percentage of time waiting as training goes on."""
    per = max(1, int(round(bin_s / tick_s)))
    n: dict[int, int] = defaultdict(int)
    w: dict[int, int] = defaultdict(int)
    for r in records:
        if r.mode not in ACTIVE:
            continue
        b = r.tick // per
        n[b] += 1
        w[b] += 1 if r.pending else 0
    return [[round((b + 1) * per * tick_s, 6), round(w[b] / n[b], 6)] for b in sorted(n)]


def requests_per_episode(records: list[EventRecord]) -> dict[str, list[int]]:
    """Per robot, the demonstration requests it made in each episode, episode 0 first: the tail of
    training (how long each robot keeps asking after it first had a quiet episode)."""
    n = 1 + max((r.episode for r in records), default=-1)
    out: dict[str, list[int]] = {}
    for r in records:
        row = out.setdefault(r.robot, [0] * n)
        if r.kind == "request":
            row[r.episode] += 1
    return dict(sorted(out.items()))


def mode_changes(records: list[EventRecord]) -> dict[str, int]:
    """Per robot, how often its mode changed after it first took part (a staggered robot's join from
    "off" is not a change): the teacher's switches to autonomous, back to CBA, off or manual."""
    last: dict[str, str] = {}
    out: dict[str, int] = defaultdict(int)
    for r in sorted(records, key=lambda r: (r.tick, r.robot)):
        m = r.mode
        prev = last.get(r.robot)
        if prev is None:
            if m in ACTIVE:
                last[r.robot] = m
            continue
        if m != prev:
            out[r.robot] += 1
            last[r.robot] = m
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


# ---------------------------------------------------------------- interactive fleet learning (IFL) metrics
# Fleet-DAgger / the IFL benchmark (Hoque et al., CoRL 2022) report, beside success, the teachers' time,
# how long robots sit idle waiting for one, and hard resets; here from a run's records, the teachers'
# command logs (OUT/teacher-<id>.jsonl: one row per command with its duration "dur") and its episodes.
def teacher_time(commands: list[dict]) -> float:
    """Simulated seconds a teacher spent: the durations of its commands (a demonstration, a correction, a
    mode switch each take the teacher's time whether the LCI took the command or not)."""
    return sum(float(c.get("dur", 0.0)) for c in commands)


def teacher_accounts(commands: dict[str, list[dict]], session_s: float, kinds: dict[str, str] | None = None) -> dict:
    """Per teacher: busy time (its commands' durations), idle time (the rest of the ``session_s`` it was
    part of), its share busy, and what it gave: demonstrations, corrections, mode changes, and of them the
    ones the LCI refused (another teacher was first, the request was withdrawn). ``commands``: teacher ->
    its command log's rows; ``kinds``: teacher -> simulated | human."""
    out = {}
    for tid in sorted(commands):
        rows = commands[tid]
        busy = teacher_time(rows)
        given = {
            k: sum(1 for r in rows if r.get("kind") == k and r.get("ok", True))
            for k in ("demonstration", "correction", "mode")
        }
        out[tid] = {
            "kind": (kinds or {}).get(tid, "simulated"),
            "busy_s": round(busy, 6),
            "idle_s": round(max(0.0, session_s - busy), 6),
            "busy_share": round(busy / session_s, 6) if session_s > 0 else 0.0,
            "demonstrations": given["demonstration"],
            "corrections": given["correction"],
            "mode_changes": given["mode"],
            "refused": sum(1 for r in rows if not r.get("ok", True)),
        }
    return out


def robot_idle(records: list[EventRecord], tick_s: float) -> dict[str, float]:
    """Per robot, the simulated seconds it sat idle waiting for a teacher (its ticks in an active mode with
    a request pending: CBA's robot stops and waits, IFL's "robot idle time")."""
    out: dict[str, float] = defaultdict(float)
    for r in records:
        if r.mode in ACTIVE:
            out[r.robot] += tick_s if r.pending else 0.0
    return {k: round(v, 6) for k, v in sorted(out.items())}


def teacher_bound(episodes: list[dict], commands: dict[str, list[dict]], cap_s: float, share: float = 0.9) -> list[int]:
    """The episodes bound by their teachers: run into their cap (a hard reset) while the teachers were
    busy at least ``share`` of it (their commands' spans [time - dur, time] over the episode's, summed
    over the teachers and divided by their number): the teachers were the bottleneck, not the robots."""
    spans = [[(r["time"] - r.get("dur", 0.0), r["time"]) for r in rows if "time" in r] for rows in commands.values()]
    if not spans:
        return []
    out = []
    for e in episodes:
        if e.get("completed") or e.get("duration_s", 0.0) + 1e-9 < cap_s:
            continue
        end = e["end_time"]
        start = end - e["duration_s"]
        busy = sum(max(0.0, min(b, end) - max(a, start)) for rows in spans for a, b in rows)
        if busy / (len(spans) * e["duration_s"]) >= share:
            out.append(e["episode"])
    return out


def hard_resets(episodes: list[dict], cap_s: float) -> int:
    """Episodes that ran into their cap (``clock.max_episode_s``) unfinished: the fleet was reset by force,
    IFL's hard reset (a robot that needed help too long)."""
    return sum(1 for e in episodes if not e.get("completed") and e.get("duration_s", 0.0) + 1e-9 >= cap_s)


# the team figures that need the teachers' own command logs or the robots' demonstration logs, which a
# session recording does not hold (fleet.logs.reader.session_summary leaves them out)
FROM_TEACHER_LOGS = ("teachers", "labels_by_teacher", "teacher_bound_episodes")


def team_keys(teacher_ids: list[str], allocation: str | None) -> dict:
    """A summary's team: how many teachers, and the allocation rule (None: one teacher, no team)."""
    return {"teacher_count": len(teacher_ids), "allocation": allocation}


def waits_and_resets(records: list[EventRecord], episodes: list[dict], tick_s: float, cap_s: float) -> dict:
    """The IFL figures the LCIs' events and the episodes alone give (a session recording too): each robot's
    idle time waiting for a teacher, its total and mean, and the hard resets."""
    idle = robot_idle(records, tick_s)
    return {
        "robot_idle_s": idle,
        "robot_idle_total_s": round(sum(idle.values()), 6),
        "robot_idle_mean_s": round(sum(idle.values()) / len(idle), 6) if idle else 0.0,
        "hard_resets": hard_resets(episodes, cap_s),
    }


def final_counts(records: list[EventRecord]) -> tuple[dict[str, int], dict[str, int]]:
    """Demonstrations and corrections per robot (the cumulative counts of each robot's last record)."""
    last: dict[str, EventRecord] = {}
    for r in records:
        if r.robot not in last or r.tick >= last[r.robot].tick:
            last[r.robot] = r
    return ({k: v.demonstrations for k, v in sorted(last.items())}, {k: v.corrections for k, v in sorted(last.items())})


def training_time(episodes: list[dict], learned: bool, ticks: int, tick_s: float) -> float:
    """Start to learned: the end of the episode that made the run learned (the last of
    ``clock.clean_episodes`` clean ones in a row), else the whole run."""
    marked = any(ep.get("learned") for ep in episodes)  # episode lists written before the mark: the first clean
    for ep in episodes:
        if ep.get("learned") if marked else ep.get("clean"):
            return ep["end_time"]
    return ticks * tick_s


def summary(
    records: list[EventRecord],
    episodes: list[dict],
    learned: bool,
    ticks: int,
    tick_s: float,
    *,
    robots: list[str],
    policy: str,
    seed: int,
    window_s: float,
    teacher_busy_s: float | None = None,
) -> dict:
    demos, corrs = final_counts(records)
    demos = {r: demos.get(r, 0) for r in robots}
    corrs = {r: corrs.get(r, 0) for r in robots}
    train_s = training_time(episodes, learned, ticks, tick_s)
    completed = sum(1 for e in episodes if e.get("completed"))
    extra = {}
    if teacher_busy_s is not None:
        extra = {
            "teacher_time_s": round(teacher_busy_s, 6),
            "return_on_human_effort": round(return_on_human_effort(completed, teacher_busy_s), 6),
        }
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
