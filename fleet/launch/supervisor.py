"""The launcher's supervision loop: start a session's processes (the session recorder first), restart
those that die within their budgets (``fleet.launch.supervision``: the rules, on plain data), pass
SIGINT / SIGTERM on to the clock, and stop everyone when the clock ends (docs/ARCHITECTURE.md,
"Faults"). ``supervise`` is what ``fleet.launch.launcher`` runs; the processes themselves are
``fleet.launch.processes``.
"""

from __future__ import annotations

import logging
import queue
import signal
import sys
import time
from pathlib import Path

from fleet import topology
from fleet.bus.keys import Keys
from fleet.bus.node import Node
from fleet.bus.zconfig import ZenohSettings, rendezvous_mode
from fleet.config import Config
from fleet.domains import CONTRACT_EXIT
from fleet.launch import formation
from fleet.launch.processes import Proc, external_robots, failure, stop_all, wants_gui
from fleet.launch.session_files import recording_part
from fleet.launch.supervision import stop_announced

log = logging.getLogger("fleet.launch.launcher")  # the launcher's own lines, as before the split


def supervise(
    cfg: Config,
    keys: Keys,
    procs: list[Proc],
    recorder: Proc | None,
    env: dict,
    outp: Path,
    rendezvous: str,
    child: ZenohSettings,
    signals: list[int],
    gui: bool,
    on_started,
    status=None,
) -> str | None:
    """Start the processes, restart those that die (within their budget), and stop them all when the
    clock ends or a signal says so; with ``status`` (fleet.launch.status.StatusLine) show progress.
    Returns why the run failed, or None."""
    with Node(
        keys,
        "launcher",
        topology.MAIN_ID,
        ZenohSettings(mode=rendezvous_mode(child.mode), listen=[rendezvous], connect=list(cfg.zenoh.connect)),
    ) as node:
        s = Supervisor(cfg, node, procs, recorder, env, outp, signals, status)
        if recorder:
            recorder.start(env)
            # as before the split: the ids seen, not their keys, take the place of the tokens seen so far
            s.up = node.wait_alive("recorder", {recorder.ident}, timeout=cfg.clock.peer_timeout_s * 3)
            if recorder.ident not in s.up:
                stop_all([recorder])
                return f"the session recorder did not come up; see {recorder.log_path}"
        if signals:  # told to stop before anything started
            stop_all([recorder] if recorder else [])
            return None
        for p in procs:
            p.start(env)
        if wants_gui(cfg, gui):
            announce_gui(outp, next(p for p in procs if p.role == "gui"), signals)
        for p in procs:  # a team's people: a page each
            if p.role == "teacher" and p.ident in cfg.people and cfg.team:
                announce_gui(outp, p, signals, p.ident)
        if on_started:
            on_started(procs, child)
        try:
            s.watch()
        finally:
            s.wind_down()
    return s.failed


class Supervisor:
    """One session's processes under watch: what the loop knows between two looks (every 0.2 s)."""

    def __init__(
        self,
        cfg: Config,
        node: Node,
        procs: list[Proc],
        recorder: Proc | None,
        env: dict,
        outp: Path,
        signals: list[int],
        status=None,
    ):
        self.cfg, self.node, self.procs, self.recorder, self.env, self.outp = cfg, node, procs, recorder, env, outp
        self.signals, self.status = signals, status
        self.clock = next(p for p in procs if p.role == "clock")
        self.first_recording = Path(recorder.argv[recorder.argv.index("--out") + 1]) if recorder else None
        self.failed: str | None = None
        self.ended = False  # the clock has announced its stop (then a process that exits 0 is done, not failed)
        self.told = 0  # stop requests sent to the clock (the first winds the session down, a second ends it at once)
        self.told_at = 0.0
        everyone = procs + ([recorder] if recorder else [])
        # robots run by their own programs first: the clock waits for them too, and only a person can start them
        self.expected = {
            node.keys.alive("robot", r): f"robot {r} (external: start its program)" for r in external_robots(cfg)
        }
        self.expected |= {node.keys.alive(p.role, p.ident): f"{p.role} {p.ident}" for p in everyone}
        self.up: set[str] = set()
        if status is not None:  # passive: liveliness tokens only, nobody waits for the launcher
            for role in dict.fromkeys([p.role for p in everyone] + ["robot"]):
                node.watch_alive(role)
            status.starting(0, len(self.expected), list(self.expected.values()))

    def show(self) -> None:
        """The status line: who is up while the fleet forms, then the session's progress."""
        status = self.status
        if status is None:
            return
        while True:
            try:
                item = self.node.inbox.get_nowait()
            except queue.Empty:
                break
            if item.tag == "alive" and item.key in self.expected:
                (self.up.add if item.msg else self.up.discard)(item.key)
        status.read()
        if status.progress.tick is None and len(self.up) < len(self.expected):
            status.starting(len(self.up), len(self.expected), [w for k, w in self.expected.items() if k not in self.up])
        else:
            status.update()

    def watch(self) -> None:
        """Until the clock ends (or, told to stop, has ended), or a process fails for good."""
        clock = self.clock
        while not (clock.popen.poll() is not None and (clock.popen.returncode == 0 or self.told)):
            time.sleep(0.2)
            self.show()
            now = time.monotonic()
            if self.pass_on_signals(now):
                break
            self.restart_roles(now)
            if not self.failed:
                self.restart_recorder(now)
            if self.failed:
                break

    def pass_on_signals(self, now: float) -> bool:
        """SIGINT / SIGTERM received: tell the clock (once to wind down, again if that is stuck). True: the
        clock did not stop after that either, stop everything."""
        cfg, told = self.cfg, self.told
        if self.signals and told < min(len(self.signals), 2):
            if not told:
                log.warning(
                    "%s: ending the session as the clock's stop does; the summary covers the run so far",
                    signal.Signals(self.signals[0]).name,
                )
            self.clock.popen.send_signal(signal.SIGTERM)
            self.told, self.told_at = told + 1, now
        elif told == 1 and now - self.told_at > 2 * cfg.clock.peer_timeout_s:
            self.clock.popen.send_signal(signal.SIGTERM)  # the wind-down is stuck: stop at once
            self.told, self.told_at = 2, now
        elif told == 2 and now - self.told_at > cfg.clock.peer_timeout_s:
            log.error("the clock did not stop; stopping everything")
            return True
        return False

    def restart_roles(self, now: float) -> None:
        """Restart every role that exited, within its budget; else set ``failed``."""
        for p in self.procs:
            if p.popen.poll() is None:
                continue
            if p.popen.returncode == 0:
                self.ended = self.ended or stop_announced(self.outp / "clock.jsonl")
                if self.told or self.ended or p.role == "clock":
                    continue  # it saw the session's stop
            if self.told:
                continue  # stopping anyway
            rc = p.popen.returncode
            if rc == 0:
                rc = "0 before the clock's stop"
                log.warning("%s %s exited with 0 before the clock's stop: treated as a failure", p.role, p.ident)
            if p.role == "clock":
                self.failed = formation.explain_run(self.outp, self.procs)
                if self.failed:
                    return  # the fleet did not form: no restart would change that
            if rc == CONTRACT_EXIT:  # a value outside its declared range: the next start would send it again
                self.failed = failure(p, rc, "it broke the robot contract; a restart would not change that")
                return
            if p.restartable and p.budget.allow(now):
                p.restarts += 1
                log.warning(
                    "%s %s exited (%s); restarting it (restart %d, %d in the last %.0f s)",
                    p.role,
                    p.ident,
                    rc,
                    p.restarts,
                    p.budget.recent(now),
                    p.budget.period_s,
                )
                p.start(self.env)
            else:
                why = (
                    f"it died {p.budget.recent(now) + 1} times in {p.budget.period_s:.0f} s (at most "
                    f"{p.budget.intensity} restarts allowed in that time)"
                    if p.restartable
                    else "it is not restarted"
                )
                self.failed = failure(p, rc, why)
                return

    def restart_recorder(self, now: float) -> None:
        """A session recorder that died goes on in a new file beside the first (whose complete chunks stay
        readable), within its budget; else, or if it exited 0 before the clock's stop, set ``failed``."""
        recorder = self.recorder
        if not recorder or self.failed or self.told or recorder.popen.poll() is None:
            return
        rc = recorder.popen.returncode
        if rc != 0 and recorder.budget.allow(now):
            recorder.restarts += 1
            at = recorder.argv.index("--out") + 1
            part = recording_part(self.first_recording, recorder.restarts)
            recorder.argv[at] = str(part)
            log.warning("the session recorder exited (%s); restarting it, recording to %s", rc, part)
            recorder.start(self.env)
        else:
            self.failed = failure(recorder, rc, "its restarts are used up" if rc != 0 else "before the clock's stop")

    def wind_down(self) -> None:
        """The clock's stop tick ends everyone else; give them a moment, then SIGTERM; the recorder last."""
        procs, recorder = self.procs, self.recorder
        if self.status is not None:
            self.status.update()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(p.popen.poll() is None for p in procs) and not self.failed:
            time.sleep(0.1)
        stop_all(procs)
        if recorder:  # last: it has heard everything the others said
            time.sleep(0.3)
            stop_all([recorder], grace=30.0)  # it may still be writing a backlog


def announce_gui(
    out: Path, proc: Proc, signals: list[int] | None = None, ident: str = "main", timeout: float = 30.0
) -> None:
    """Print the page's address as soon as the GUI process serves it (``ident``: a team's person's page)."""
    url_file = out / f"gui-{ident}.url"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.popen.poll() is None and not signals:
        if url_file.exists() and url_file.read_text().strip():
            who = "teacher's page" if ident == "main" else f"{ident}'s page"
            print(f"{who}: {url_file.read_text().strip()}", file=sys.stderr, flush=True)
            return
        time.sleep(0.1)
    log.warning("the GUI did not come up; see %s", proc.log_path)
