"""A fleet that cannot form says so: who has not joined before tick 0, and why.

The clock waits for the topology's peers (``fleet.topology.clock_waits_for``) for at most
``form_timeout_s(cfg)``; if some are missing it writes OUT/formation.json (``{"missing": ["lci/robot7",
...], "waited_s": 120.3}``) and exits with ``FORMATION_FAILED``. The launcher, which knows the processes
and their logs, then ends the run with ``explain``'s text instead of restarting the clock:

    the fleet did not form: 2 of 5 processes never came up within 12 s (clock.form_timeout_s):
      lci/robot2: its process exited 1 (restarted 3 times), see proc/lci-robot2.log: ValueError: ...
      robot/robot7: process alive (pid 4242) but no liveliness token after 12 s; its log's last line: ...

Plain data and pure functions (``explain``, ``missing``, ``form_timeout_s``); the launcher's and the
clock's few lines of glue call them.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

FORMATION_FILE = "formation.json"
FORMATION_FAILED = 2  # the clock's exit status when the fleet did not form


def form_timeout_s(cfg, peers: int) -> float:
    """How long the clock waits for the fleet before tick 0: ``clock.form_timeout_s`` if set, else 6 x
    ``clock.peer_timeout_s`` plus 2 s per peer (start-up on a loaded 2-core machine grows with the fleet)."""
    t = getattr(cfg.clock, "form_timeout_s", 0.0)
    return t if t > 0 else 6 * cfg.clock.peer_timeout_s + 2.0 * peers


def missing(want: list[tuple[str, str]], seen: dict[str, set[str]]) -> list[str]:
    """The "role/id" of every wanted peer whose token was not seen, in ``want``'s order."""
    return [f"{role}/{ident}" for role, ident in want if ident not in seen.get(role, set())]


@dataclass(frozen=True)
class ProcState:
    """What the launcher knows of one process: ``exit_status`` None while it runs; ``restarts`` so far;
    ``log``: its log file as shown (relative to OUT); ``last_line``: the last non-empty line of it."""

    pid: int | None
    exit_status: int | None
    restarts: int
    log: str
    last_line: str
    logged_up: bool = False  # its log says it is up (so it declared its token)


def why(peer: str, state: ProcState | None, waited_s: float) -> str:
    """One line: why ``peer`` ("role/id") is not up."""
    if state is None:
        return f"{peer}: no process of this run is it (started elsewhere? it never announced itself)"
    again = f" (restarted {state.restarts} time{'s' if state.restarts != 1 else ''})" if state.restarts else ""
    if state.exit_status is not None:
        return (
            f"{peer} never came up: its process exited {state.exit_status}{again}, see {state.log}: {state.last_line}"
        )
    if state.logged_up:
        return (
            f"{peer}: process alive (pid {state.pid}){again} and up by {state.log}, but its liveliness token "
            f"did not reach the clock in {waited_s:.0f} s (Zenoh discovery); its last line: {state.last_line}"
        )
    return (
        f"{peer}: process alive (pid {state.pid}){again} but no liveliness token after {waited_s:.0f} s; "
        f"the last line of {state.log}: {state.last_line}"
    )


def explain(missing_peers: list[str], states: dict[str, ProcState], waited_s: float, total: int) -> str:
    """The run's failure text: every missing peer, one line each, with why."""
    head = (
        f"the fleet did not form: {len(missing_peers)} of {total} processes never came up within "
        f"{waited_s:.0f} s (clock.form_timeout_s):"
    )
    return "\n".join([head, *("  " + why(p, states.get(p), waited_s) for p in missing_peers)])


def last_line(path: Path, max_bytes: int = 16 * 1024) -> str:
    """The last non-empty line of a (possibly missing) log file."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - max_bytes))
            lines = [ln.strip() for ln in f.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    except OSError as exc:
        return f"(cannot read it: {exc})"
    return lines[-1] if lines else "(empty)"


UP = re.compile(r" up(?: \(|:| in )")  # a role's "... up (...)" or "... up: ..." log line


def logged_up(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return bool(UP.search(f.read(256 * 1024).decode("utf-8", "replace")))
    except OSError:
        return False


def write_failure(out: Path, missing_peers: list[str], waited_s: float, total: int) -> None:
    """The clock's record of a fleet that did not form (read by ``read_failure``)."""
    (out / FORMATION_FILE).write_text(
        json.dumps({"missing": missing_peers, "waited_s": round(waited_s, 1), "total": total})
    )


def read_failure(out: Path) -> dict | None:
    try:
        return json.loads((out / FORMATION_FILE).read_text())
    except (OSError, ValueError):
        return None


def explain_run(out: Path, procs) -> str | None:
    """The launcher's text for the clock's formation failure in OUT (None: there was none). ``procs``: the
    launcher's ``Proc``s (role, ident, popen, restarts, log_path)."""
    rec = read_failure(out)
    if rec is None:
        return None
    states = {}
    for p in procs:
        rc = p.popen.poll() if p.popen is not None else None
        try:
            shown = str(p.log_path.relative_to(out))
        except ValueError:
            shown = str(p.log_path)
        states[f"{p.role}/{p.ident}"] = ProcState(
            p.popen.pid if p.popen else None, rc, p.restarts, shown, last_line(p.log_path), logged_up(p.log_path)
        )
    return explain(rec["missing"], states, rec["waited_s"], rec.get("total", len(procs)))
