"""The live status line of ``flexmlfd run``: what the session has done so far, from the records the
clock writes anyway (OUT/events.jsonl, one LCI event per robot and tick, and OUT/clock.jsonl, one
decision per tick; the clock flushes both at every tick). The launcher only reads those files as they
grow, so the status costs the lockstep nothing: nobody waits for it.

``Progress`` folds records into figures and ``line`` says them (plain data, unit-tested); ``Follow``
reads a file's new complete lines; ``StatusLine`` shows the line: refreshed in place on a terminal
(tqdm), a plain line every ``every_s`` seconds otherwise.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from fleet.metrics import EventRecord


@dataclass
class Progress:
    """The session so far: the last decided tick, and each robot's latest LCI event."""

    tick: int | None = None  # the last tick the clock decided (clock.jsonl)
    stop: bool = False  # the clock has decided to stop
    robots: dict[str, EventRecord] = field(default_factory=dict)  # robot -> its latest events.jsonl record

    def take_event(self, rec: EventRecord) -> None:
        old = self.robots.get(rec.robot)
        if old is None or rec.tick >= old.tick:
            self.robots[rec.robot] = rec

    def take_decision(self, rec: dict) -> None:
        if self.tick is None or rec["tick"] >= self.tick:
            self.tick = rec["tick"]
        self.stop = self.stop or bool(rec.get("stop"))


def figures(p: Progress) -> dict:
    """The status's numbers. ``autonomy``: the share of the robots heard at the latest tick that acted
    autonomously at it (None before any event); ``pending``: robots with a request pending."""
    evs = list(p.robots.values())
    last = max((e.tick for e in evs), default=None)
    now = [e for e in evs if e.tick == last]
    return {
        "tick": p.tick,
        "time": max((e.time for e in now), default=None),
        "episode": max((e.episode for e in now), default=None),
        "demonstrations": sum(e.demonstrations for e in evs),
        "corrections": sum(e.corrections for e in evs),
        "pending": sum(1 for e in evs if e.pending),
        "autonomy": (sum(1 for e in now if e.kind == "autonomous") / len(now)) if now else None,
        "robots": len(evs),
    }


def rate(samples: list[tuple[float, int]]) -> float | None:
    """Ticks per second over (wall time, tick) samples, oldest first; None without two distinct times."""
    if len(samples) < 2 or samples[-1][0] <= samples[0][0]:
        return None
    return (samples[-1][1] - samples[0][1]) / (samples[-1][0] - samples[0][0])


def starting_line(up: int, total: int, waiting: list[str]) -> str:
    """While the fleet comes up: how many processes have joined, and which are still awaited."""
    more = "" if not waiting else ": waiting for " + ", ".join(waiting[:4]) + (", ..." if len(waiting) > 4 else "")
    return f"starting: {up}/{total} processes up{more}"


def line(f: dict, ticks_per_s: float | None = None) -> str:
    """One status line, e.g. ``tick 412  t 41.2 s  episode 3  demos 57  corrections 4  pending 2/7
    autonomy 71%  38 ticks/s``."""
    if f["tick"] is None:
        return "fleet up: waiting for tick 0"
    parts = [f"tick {f['tick']}"]
    if f["time"] is not None:
        parts.append(f"t {f['time']:.1f} s")
    if f["episode"] is not None:
        parts.append(f"episode {f['episode']}")
    parts += [
        f"demos {f['demonstrations']}",
        f"corrections {f['corrections']}",
        f"pending {f['pending']}/{f['robots']}",
    ]
    if f["autonomy"] is not None:
        parts.append(f"autonomy {100 * f['autonomy']:.0f}%")
    if ticks_per_s is not None:
        parts.append(f"{ticks_per_s:.1f} ticks/s")
    return "  ".join(parts)


class Follow:
    """New complete JSON lines of a file that grows (and may be replaced: a restarted clock rewrites
    events.jsonl, then it is read again from its start)."""

    def __init__(self, path: Path):
        self.path, self.pos, self.ino, self.rest = path, 0, None, b""

    def new(self) -> tuple[list[dict], bool]:
        """(records added since the last call, whether the file was replaced: start over)."""
        try:
            st = os.stat(self.path)
        except OSError:
            return [], False
        again = self.ino is not None and (st.st_ino != self.ino or st.st_size < self.pos)
        if again or self.ino is None:
            self.pos, self.rest, self.ino = 0, b"", st.st_ino
        try:
            with open(self.path, "rb") as f:
                f.seek(self.pos)
                data = f.read()
        except OSError:
            return [], False
        self.pos += len(data)
        *whole, self.rest = (self.rest + data).split(b"\n")
        out = []
        for ln in whole:
            try:
                out.append(json.loads(ln))
            except ValueError:
                continue
        return out, again


def width() -> int:
    """The terminal's width; 120 where it says 0 (a pseudo-terminal without a size, as under `script`)."""
    return shutil.get_terminal_size((120, 24)).columns


class StatusLine:
    """Shows the status on stderr. On a terminal: one line refreshed in place; else a plain line every
    ``every_s`` seconds (and the first at once)."""

    def __init__(self, out: Path, stream=None, tty: bool | None = None, every_s: float = 10.0, refresh_s: float = 0.5):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.every_s, self.refresh_s = every_s, refresh_s
        self.events, self.decisions = Follow(out / "events.jsonl"), Follow(out / "clock.jsonl")
        self.progress = Progress()
        self.samples: deque[tuple[float, int]] = deque()
        self.shown_at = -1e9
        self.last = ""
        self.bar = None
        self.text = "starting"
        self.counted = False  # a process count shown yet (the first is shown at once, the others when due)
        if self.tty:
            from tqdm import tqdm
            from tqdm.contrib.logging import logging_redirect_tqdm

            self.bar = tqdm(
                total=None,
                bar_format="{desc}",
                file=self.stream,
                ncols=width(),
                nrows=shutil.get_terminal_size((120, 24)).lines,
                leave=True,
            )  # tqdm shows nothing in 0 rows
            self._redirect = logging_redirect_tqdm()  # log lines go above the status line, not into it
            self._redirect.__enter__()

    def say(self, text: str, force: bool = False) -> None:
        self.text = text
        now = time.monotonic()
        due = self.refresh_s if self.tty else self.every_s
        if not force and (text == self.last or now - self.shown_at < due):
            return
        self.shown_at, self.last = now, text
        if self.bar is not None:
            self.bar.ncols = width()  # the terminal's, as it is now
            self.bar.set_description_str(text, refresh=True)
        else:
            print(text, file=self.stream, flush=True)

    def starting(self, up: int, total: int, waiting: list[str]) -> None:
        self.say(starting_line(up, total, waiting), force=not self.counted)  # the first count at once
        self.counted = True

    def read(self) -> None:
        """Take what the clock wrote since the last call."""
        evs, again = self.events.new()
        if again:
            self.progress.robots.clear()
        for rec in evs:
            self.progress.take_event(EventRecord.from_json(rec))
        for rec in self.decisions.new()[0]:
            self.progress.take_decision(rec)
        now = time.monotonic()
        if self.progress.tick is not None:
            self.samples.append((now, self.progress.tick))
            while len(self.samples) > 2 and self.samples[0][0] < now - 5.0:
                self.samples.popleft()

    def update(self) -> None:
        """Read what the clock wrote since the last call and show it (when due)."""
        self.read()
        self.say(line(figures(self.progress), rate(list(self.samples))))

    def close(self, keep: bool = True) -> None:
        """Done: the last state stays on screen (``keep``), or on a terminal the line is cleared (an
        error follows)."""
        if self.bar is not None:
            self.bar.leave = keep
            self.bar.close()
            self.bar = None
            self._redirect.__exit__(None, None, None)
        elif keep and self.text != self.last:
            print(self.text, file=self.stream, flush=True)  # the last state, once
