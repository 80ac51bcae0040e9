"""What the page says when a session ends: whether it learned and why, the summary, where the files are.

The GUI hears the clock's stop tick; the clock then writes OUT/episodes.json, and the summary is built
from the run's files exactly as ``flexmlfd run`` builds OUT/summary.json (``fleet.launch.summary``),
which the launcher writes only once every process, the GUI too, has stopped.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from fleet.config import Config


def verdict(learned: bool, ticks: int, tick_s: float, max_training_s: float, clean_needed: int) -> str:
    """Why training ended, in a sentence. Pure."""
    if learned:
        n = clean_needed
        return (
            f"learned: {n} whole episode{'s' * (n != 1)} in a row with no request and no correction "
            "(a robot off or in manual mode did not count)"
        )
    if ticks * tick_s + 1e-9 >= max_training_s:
        return f"not learned: the training cap (clock.max_training_s = {max_training_s:g} s simulated) was reached"
    return "not learned: the session was told to stop (Ctrl-C or SIGTERM) before the policies learned"


def rows(s: dict) -> list[list]:
    """The summary's figures as the page lists them: [label, value]."""
    out = [
        ["training time (simulated)", f"{s['training_time_s']:.1f} s"],
        ["episodes (completed)", f"{s['episodes']} ({s.get('episodes_completed', '?')})"],
        ["demonstrations", s["demonstrations_total"]],
        ["  per robot", " ".join(f"{k}:{v}" for k, v in s["demonstrations_per_robot"].items())],
        ["corrections", s["corrections_total"]],
        ["mode switches", s.get("mode_changes_total", 0)],
        ["longest request period", f"{s['longest_request_period_s']:.1f} s"],
        ["mean wait", f"{s['mean_wait_s']:.2f} s"],
    ]
    return out


def episodes_file(out: Path, stop_tick: int) -> dict | None:
    """OUT/episodes.json once the clock has written it for this stop (its ticks reach the stop tick)."""
    p = out / "episodes.json"
    try:
        eps = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return eps if eps.get("ticks", -1) >= stop_tick else None


def end_of(cfg: Config, out: str | Path, stop_tick: int, wait_s: float = 5.0) -> dict:
    """The page's end: {learned, why, rows, files, evaluate}; ``learned`` None (and no rows) if the
    clock's files are not in ``out`` within ``wait_s`` (a GUI started by hand beside another run)."""
    from fleet.launch.summary import summary_of

    out = Path(out).resolve()
    logs = Path(cfg.log.dir) if Path(cfg.log.dir).is_absolute() else out / cfg.log.dir
    files = {
        "folder": str(out),
        "summary": str(out / "summary.json"),
        "demonstration logs": str(logs),
        "events": str(out / "events.jsonl"),
    }
    deadline = time.monotonic() + wait_s
    eps = episodes_file(out, stop_tick)
    while eps is None and time.monotonic() < deadline:
        time.sleep(0.1)
        eps = episodes_file(out, stop_tick)
    resolved = out / "config.json"  # the run's config as `flexmlfd run` resolved it
    evaluate = f"flexmlfd evaluate {resolved if resolved.exists() else cfg.fleet.task} --from-logs {logs}"
    if eps is None:
        return {
            "learned": None,
            "why": f"the session has ended; its summary is not in {out} (see the run's own folder)",
            "rows": [],
            "files": files,
            "evaluate": evaluate,
        }
    why = verdict(eps["learned"], eps["ticks"], eps["tick_s"], cfg.clock.max_training_s, cfg.clock.clean_episodes)
    try:
        table = rows(summary_of(cfg, out, eps.get("wall_time_s", 0.0)))
    except Exception as exc:  # a file still being written, or a summary that cannot be built: the verdict stands
        table = [
            ["summary", f"not available here ({type(exc).__name__}: {exc}); see summary.json once the run has exited"]
        ]
    return {"learned": bool(eps["learned"]), "why": why, "rows": table, "files": files, "evaluate": evaluate}
