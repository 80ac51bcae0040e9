"""What a restarted clock takes back from what it wrote (plain data, no Zenoh).

The clock writes every LCI event of a tick to OUT/events.jsonl and then its decision about the tick to
OUT/clock.jsonl ({"tick": tick, "done": the task said the episode is done, "reset": the next tick starts an
episode, "stop": the next tick is the stop tick}), both flushed before it announces the next tick. A
clock restarted by the launcher (``flexmlfd clock --rejoin``) feeds those back through ``Episodes`` and
goes on with the tick after the last one it decided, announcing it as it was announced before.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from fleet.launch.formation import FORMATION_FILE
from fleet.metrics import EventRecord

STATE_FILE = "clock.jsonl"
FINISHED_FILE = "episodes.json"  # written once, when the clock ends its session
# what the clock writes in OUT (summary.json with `flexmlfd clock --summary`, as under compose)
CLOCK_FILES = ("events.jsonl", STATE_FILE, FINISHED_FILE, FORMATION_FILE, "summary.json")


def how_to_start(out: Path, rejoin: str) -> str:
    """How a clock started with ``--rejoin MODE`` takes up OUT: "rejoin" (go on from what it wrote),
    "fresh" (a new session), or "after" (a new session; OUT holds a finished one, whose records are to
    be kept first). ``rejoin``: "never" (a first start under ``flexmlfd run``), "always" (a restart
    by the launcher) or "unfinished" (a container that may be a restart or a new ``docker compose
    up`` on a volume that holds a session: go on with a session this clock did not finish, start
    another after one it finished)."""
    if rejoin not in ("never", "always", "unfinished"):
        raise ValueError(f"--rejoin {rejoin!r}: expected never, always or unfinished")
    if rejoin == "never":
        return "fresh"
    if rejoin == "always":
        return "rejoin"
    if (out / FINISHED_FILE).exists():
        return "after"
    return "rejoin" if (out / STATE_FILE).exists() else "fresh"


def read_lines(path: Path) -> list[dict]:
    """The JSON lines of ``path`` (none if it is missing); a last line cut short by a kill is dropped
    from the file too, so appending to it stays JSON lines."""
    if not path.exists():
        return []
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]
        with open(path, "r+b") as f:
            f.truncate(len(data))
    out = []
    for line in data.decode("utf-8", "replace").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue
    return out


def decision(tick: int, done: bool, reset: bool, stop: bool) -> str:
    return json.dumps({"tick": tick, "done": bool(done), "reset": bool(reset), "stop": bool(stop)}) + "\n"


@dataclass
class Resumed:
    tick: int  # the next tick to announce
    reset: bool  # it starts an episode
    stop: bool  # it is the stop tick
    records: list[EventRecord] = field(default_factory=list)  # events.jsonl's records of the decided ticks

    @property
    def events(self) -> list[dict]:
        """Those records as events.jsonl holds them (rewritten with only these)."""
        return [r.as_json() for r in self.records]


def rebuild(eps, events: list[dict], decisions: list[dict], tick_s: float) -> Resumed | None:
    """Feed the decided ticks' events through ``eps`` (a fresh ``fleet.lockstep.episodes.Episodes``) as the clock
    did; None if nothing was decided yet. Events of a tick the clock had not decided when it died are
    left out: they come again when that tick is announced again."""
    if not decisions:
        return None
    last = decisions[-1]["tick"]
    kept = [r for r in map(EventRecord.from_json, events) if r.tick <= last]
    by: dict[int, dict[str, EventRecord]] = {}
    for r in kept:
        by.setdefault(r.tick, {})[r.robot] = r
    for d in decisions:
        eps.on_tick(d["tick"], d["tick"] * tick_s, by.get(d["tick"], {}), d["done"])
    return Resumed(last + 1, decisions[-1]["reset"], decisions[-1]["stop"], kept)
