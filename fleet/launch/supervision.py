"""Process supervision on plain data: how often a process may be restarted, and what to quote when it
may not be any more. Used by ``fleet.launch.launcher``; no processes here.

A restart budget is Erlang/OTP's restart intensity: at most ``intensity`` restarts in any window of
``period_s`` seconds. A process that dies now and then (a reboot, an OOM kill, a chaos test) is
restarted however long the run; one that keeps dying (a bug that kills it at start-up) exhausts the
budget within the window and ends the run, instead of being restarted forever.
"""

from __future__ import annotations

import json
import re
from collections import deque
from pathlib import Path


class RestartBudget:
    """At most ``intensity`` restarts within any ``period_s`` seconds (times are the caller's clock,
    e.g. ``time.monotonic()``: supervision, not task logic)."""

    def __init__(self, intensity: int = 5, period_s: float = 60.0):
        if intensity < 0 or period_s <= 0:
            raise ValueError(f"restart budget: intensity {intensity} must be >= 0 and period {period_s} > 0")
        self.intensity, self.period_s = intensity, period_s
        self.times: deque[float] = deque()
        self.total = 0

    def _forget(self, now: float) -> None:
        while self.times and self.times[0] <= now - self.period_s:
            self.times.popleft()

    def allow(self, now: float) -> bool:
        """Whether a restart now is within the budget; if it is, it is counted."""
        self._forget(now)
        if len(self.times) >= self.intensity:
            return False
        self.times.append(now)
        self.total += 1
        return True

    def recent(self, now: float) -> int:
        """Restarts counted in the window ending now."""
        self._forget(now)
        return len(self.times)


def tail(path: Path, lines: int = 12, max_bytes: int = 64 * 1024) -> str:
    """The last ``lines`` lines of a (possibly large, possibly missing) log file."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - max_bytes))
            data = f.read()
    except OSError as exc:
        return f"(cannot read {path}: {exc})"
    text = data.decode("utf-8", "replace").splitlines()
    return "\n".join(text[-lines:]) if text else "(empty)"


_RAISED = re.compile(r"^(?:[A-Za-z_][\w.]*\.)?[A-Z]\w*(?:Error|Exception|Exit|Interrupt|Warning)\b(?::.*)?$")
_LOGGED = re.compile(r"\b(?:ERROR|CRITICAL)\b")


def cause(text: str) -> str | None:
    """The one line of a process's log that says why it ended: the exception that ended a traceback
    (``ValueError: classifier ... has no predict_proba``), else the last line logged at ERROR or
    CRITICAL or said by the command line's own error (``flexmlfd: ...``); None if there is none."""
    lines = [ln.rstrip() for ln in text.splitlines()]
    for i in range(len(lines) - 1, -1, -1):
        if _RAISED.match(lines[i]) and any(ln.startswith("Traceback (most recent call last)") for ln in lines[:i]):
            return lines[i]
    for i in range(len(lines) - 1, -1, -1):
        if lines[i].startswith("flexmlfd: "):
            # "flexmlfd: bad config:" says what follows on the next line
            return lines[i] + (" " + lines[i + 1].strip() if lines[i].endswith(":") and i + 1 < len(lines) else "")
        if _LOGGED.search(lines[i]):
            return lines[i].strip()
    return None


def stop_announced(clock_decisions: Path) -> bool:
    """Whether the clock has decided to stop: the last decision in OUT/clock.jsonl (written before the
    stop tick goes out) says so. A process that exits 0 before then did not stop because the session
    ended (a forged stop, a SIGTERM of its own): it is restarted like one that died."""
    try:
        with open(clock_decisions, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            lines = f.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return False
    for line in reversed(lines):
        try:
            return bool(json.loads(line).get("stop"))
        except (ValueError, AttributeError):
            continue  # a line cut at the start of the window, or half written
    return False
