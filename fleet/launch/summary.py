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


def teacher_time(cfg: Config, out: Path) -> float | None:
    """Simulated seconds the simulated teacher spent (its own account, else its command log)."""
    if cfg.teacher.kind != "simulated":
        return None
    rep = out / "teacher-sim.json"
    if rep.exists():
        return float(json.loads(rep.read_text())["busy_s"])
    cmds = out / "teacher-sim.jsonl"
    if not cmds.exists():
        return None
    with open(cmds) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    default = {"demonstration": cfg.teacher.demo_response_s, "correction": cfg.teacher.correction_response_s}
    return sum(r.get("dur", default.get(r["kind"], 0.0)) for r in rows)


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
    s["wall_time_s"] = round(wall, 3)
    s["clock_wall_time_s"] = round(eps["wall_time_s"], 3)
    s["ticks_per_s"] = round(eps["ticks"] / max(eps["wall_time_s"], 1e-9), 1)
    if interrupted:
        s["interrupted"] = interrupted  # by this signal: the summary covers the run until then
    return s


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
        ("wall time", f"{s['wall_time_s']:.1f} s"),
        ("ticks/s", s.get("ticks_per_s", "")),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
