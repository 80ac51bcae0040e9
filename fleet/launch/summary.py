"""A run's summary.json, from what its processes wrote: OUT/events.jsonl and episodes.json (the clock),
the simulated teacher's account, and the robots' demonstration logs (which have the last word on
counts); and the table ``flexmlfd run`` prints."""

from __future__ import annotations

import json
from pathlib import Path

from fleet import metrics
from fleet.config import Config


def read_records(out: Path) -> list[metrics.EventRecord]:
    return metrics.read_records(out / "events.jsonl")


def commands_of(out: Path, tid: str) -> list[dict] | None:
    """Teacher ``tid``'s command log (OUT/teacher-<id>.jsonl), None if it wrote none."""
    cmds = out / f"teacher-{tid}.jsonl"
    if not cmds.exists():
        return None
    rows = []
    with open(cmds) as f:
        for line in f:
            try:
                rows.append(json.loads(line))
            except ValueError:  # a line cut short by a kill
                continue
    return rows


def teacher_time(cfg: Config, out: Path, tid: str | None = None) -> float | None:
    """Simulated seconds the simulated teachers spent (each one's own account, else its command log);
    ``tid``: that teacher's alone. None: no simulated teacher (a person's time is not measured)."""
    if tid is None:
        times = [teacher_time(cfg, out, t) for t in cfg.simulated_teachers]
        return sum(t for t in times if t is not None) if any(t is not None for t in times) else None
    rep = out / f"teacher-{tid}.json"
    if rep.exists():
        return float(json.loads(rep.read_text())["busy_s"])
    rows = commands_of(out, tid)
    if rows is None:
        return None
    t = cfg.teacher_for(tid)
    default = {"demonstration": t.demo_response_s, "correction": t.correction_response_s}
    return sum(r.get("dur", default.get(r["kind"], 0.0)) for r in rows)


def team_figures(cfg: Config, out: Path, records, episodes: list[dict], s: dict) -> dict:
    """The interactive-fleet-learning figures beside the papers' (fleet.metrics): each teacher's busy and
    idle time and what it gave, robot idle time, hard resets (ROHE is ``return_on_human_effort``, from
    every teacher's time together: ``metrics.summary``); and the labels of each teacher as the
    robots' demonstration logs hold them (the last word)."""
    from lci.log import log_path, read_log

    session_s = s["ticks"] * cfg.clock.tick_s
    kinds = {e.id: e.kind for e in cfg.teacher_entries()}
    cmds = {t: commands_of(out, t) or [] for t in cfg.simulated_teachers}
    accounts = metrics.teacher_accounts(cmds, session_s, kinds)
    for t in cfg.simulated_teachers:  # a restarted teacher's own account covers all its incarnations
        busy = teacher_time(cfg, out, t)
        if busy is not None:
            accounts[t].update(busy_s=round(busy, 6), idle_s=round(max(0.0, session_s - busy), 6))
    labels: dict[str, dict[str, int]] = {}
    for rid in cfg.robot_ids:
        p = log_path(cfg, out, rid)
        if not p.exists():
            continue
        for _, r, _ in read_log(p).records:
            if r.kind in ("demonstration", "correction"):
                row = labels.setdefault(r.teacher, {"demonstration": 0, "correction": 0})
                row[r.kind] += 1
    return {
        **metrics.team_keys(cfg.teacher_ids, cfg.teacher.allocation if cfg.team else None),
        "teachers": accounts,
        "labels_by_teacher": dict(sorted(labels.items())),
        **metrics.waits_and_resets(records, episodes, cfg.clock.tick_s, cfg.clock.max_episode_s),
        "teacher_bound_episodes": metrics.teacher_bound(episodes, cmds, cfg.clock.max_episode_s),
    }


def logged_counts(cfg: Config, out: Path, s: dict) -> None:
    """Demonstrations and corrections per robot as its demonstration log holds them. The events'
    cumulative counts miss what the teacher gave at the tick the clock stopped after (the LCIs put no
    event after the stop tick), so the logs, where every acknowledged command is, have the last word."""
    from lci.log import counts, log_path, read_log

    for rid in cfg.robot_ids:
        p = log_path(cfg, out, rid)
        if not p.exists():
            continue
        n = counts([r for _, r, _ in read_log(p).records])
        s["demonstrations_per_robot"][rid], s["corrections_per_robot"][rid] = n["demonstration"], n["correction"]
    s["demonstrations_total"] = sum(s["demonstrations_per_robot"].values())
    s["corrections_total"] = sum(s["corrections_per_robot"].values())


def write_summary(cfg: Config, out: Path, wall: float, interrupted: str | None = None) -> dict:
    s = summary_of(cfg, out, wall, interrupted)
    (out / "summary.json").write_text(json.dumps(s, indent=1))
    return s


def summary_of(cfg: Config, out: Path, wall: float, interrupted: str | None = None) -> dict:
    """The summary of the run in OUT, from its files, as ``write_summary`` writes it (the GUI shows it
    at the end, before the launcher writes it)."""
    records = read_records(out)
    eps = json.loads((out / "episodes.json").read_text())
    s = metrics.summary(
        records,
        eps["episodes"],
        eps["learned"],
        eps["ticks"],
        eps["tick_s"],
        robots=cfg.robot_ids,
        policy=cfg.policy_kind,
        seed=cfg.fleet.seed,
        window_s=cfg.clock.autonomy_window_s,
        teacher_busy_s=teacher_time(cfg, out),
    )
    s["policy_of"] = {r: cfg.policy_id(r) for r in cfg.robot_ids}  # each robot's policy (group)
    logged_counts(cfg, out, s)
    s.update(team_figures(cfg, out, records, eps["episodes"], s))
    s["wall_time_s"] = round(wall, 3)
    s["clock_wall_time_s"] = round(eps["wall_time_s"], 3)
    s["ticks_per_s"] = round(eps["ticks"] / max(eps["wall_time_s"], 1e-9), 1)
    if interrupted:
        s["interrupted"] = interrupted  # by this signal: the summary covers the run until then
    return s


def _rohe(s: dict) -> str:
    v = s.get("return_on_human_effort")
    return "" if v is None else f"{v:.3f} completed episodes per teacher-minute"


def _teachers(s: dict) -> str:
    """The teachers' line of the table: each one's busy share and labels (one teacher: its busy time)."""
    acc = s.get("teachers") or {}
    if not acc:
        return ""
    parts = [
        f"{t}:{a['busy_s']:.0f}s busy ({100 * a['busy_share']:.0f}%) {a['demonstrations']}d/{a['corrections']}c"
        for t, a in acc.items()
    ]
    alloc = f" [{s['allocation']}]" if s.get("allocation") else ""
    return f"{len(acc)}{alloc}  " + " ".join(parts)


def table(s: dict) -> str:
    rows = [
        ("robots", s["robots"]),
        ("policy", s["policy"]),
        ("seed", s["seed"]),
        ("learned", s["learned"]),
        ("episodes", s["episodes"]),
        ("demonstrations", s["demonstrations_total"]),
        ("  per robot", " ".join(f"{k}:{v}" for k, v in s["demonstrations_per_robot"].items())),
        ("corrections", s["corrections_total"]),
        ("mode switches", s.get("mode_changes_total", 0)),
        ("training time (sim)", f"{s['training_time_s']:.1f} s"),
        ("longest request period", f"{s['longest_request_period_s']:.1f} s"),
        ("mean wait", f"{s['mean_wait_s']:.2f} s"),
        ("teachers", _teachers(s)),
        ("robot idle (waiting)", f"{s.get('robot_idle_total_s', 0.0):.1f} robot-s"),
        ("hard resets", s.get("hard_resets", 0)),
        ("ROHE", _rohe(s)),
        ("wall time", f"{s['wall_time_s']:.1f} s"),
        ("ticks/s", s.get("ticks_per_s", "")),
    ]
    rows = [(k, v) for k, v in rows if v != ""]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
