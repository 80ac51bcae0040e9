"""A session's own files in its output folder (plain file operations, no Zenoh): which they are, where
a restarted recorder goes on, and where an earlier session's records are kept when a session goes on
from the same folder (``flexmlfd run --resume``, or a clock started again under compose)."""

from __future__ import annotations

from pathlib import Path

from fleet.launch import formation

SESSION_FILES = (
    "events.jsonl",
    "episodes.json",
    "summary.json",
    "teacher-sim.jsonl",
    "teacher-sim.json",
    "clock.jsonl",
    formation.FORMATION_FILE,
)


def recording_part(first: Path, n: int) -> Path:
    """Where a session recorder restarted for the n-th time records: session.mcap -> session.<n>.mcap."""
    return first.with_name(f"{first.stem}.{n}{first.suffix}")


def free_part(first: Path) -> Path:
    """``first`` if it does not exist yet, else the first ``recording_part`` that does not: where a
    recorder started again on the same file (a container restarted under compose) goes on."""
    n = 0
    path = first
    while path.exists():
        n += 1
        path = recording_part(first, n)
    return path


def keep_earlier(out: Path, files: tuple[str, ...] = SESSION_FILES) -> Path | None:
    """Before a resumed session: move the earlier session's records (events, episodes, summary, the
    teacher's commands; or only ``files`` of them) into OUT/earlier/<n>/ (n = 1, 2, ...), so the
    history stays complete; the demonstration logs stay where they are and go on growing. Returns the
    folder, or None if there was nothing to keep."""
    there = [f for f in files if (out / f).exists()]
    if files is SESSION_FILES:  # a team's teachers: teacher-<id>.jsonl / .json each
        there += sorted(p.name for p in out.glob("teacher-*.json*") if p.name not in there)
    if not there:
        return None
    n = 1
    while (out / "earlier" / str(n)).exists():
        n += 1
    dest = out / "earlier" / str(n)
    dest.mkdir(parents=True)
    for f in there:
        (out / f).rename(dest / f)
    return dest
