"""The OS processes of ``flexmlfd run``: which are started (``plan``, from ``fleet.topology``), how one
is started (``Proc.start``: in its own session, SIGTERMed if the launcher dies), how they are stopped
(``stop_all``: SIGTERM, then SIGKILL after a grace), and how a failed one is reported (``failure``).
The supervision loop that uses them is ``fleet.launch.supervisor``.
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from fleet import topology
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.launch.supervision import RestartBudget, cause, tail

log = logging.getLogger("fleet.launch.launcher")  # the launcher's own lines, as before the split


@dataclass
class Proc:
    role: str
    ident: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen | None = None
    restarts: int = 0
    restartable: bool = False
    budget: RestartBudget | None = None
    rejoin_args: tuple[str, ...] = ()  # added when it is restarted

    def start(self, env) -> None:
        f = open(self.log_path, "ab")
        argv = self.argv + list(self.rejoin_args) if self.restarts else self.argv
        self.popen = subprocess.Popen(
            argv, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True, preexec_fn=die_with_parent
        )
        f.close()


def _load_prctl():
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()  # looked up before any fork: the child runs no import between fork and exec


def die_with_parent() -> None:
    """In the child: SIGTERM it when the launcher's thread that started it dies, so a killed launcher
    leaves no orphans (Linux's PR_SET_PDEATHSIG; elsewhere nothing)."""
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)


def wants_gui(cfg: Config, gui: bool) -> bool:
    return gui or cfg.teacher.kind == "human"


def plan(cfg: Config, cfg_path: Path, out: Path, settings: ZenohSettings, gui: bool = False) -> list[Proc]:
    py = [sys.executable, "-m", "fleet.cli"]
    zargs = settings.to_args()
    common = [str(cfg_path), "--out", str(out), *zargs]
    procs_dir = out / "proc"
    procs_dir.mkdir(parents=True, exist_ok=True)
    # every role is restarted when it dies (docs/ARCHITECTURE.md, "Faults": what each recovers and from
    # where); the session recorder too (in supervise), into a new file; the clock goes on from its records
    return [
        Proc(
            p.role,
            p.ident,
            py + [p.command, *common, *p.id_args],
            procs_dir / log_name(p),
            restartable=True,
            rejoin_args=("--rejoin",) if p.role == "clock" else (),
        )
        for p in topology.processes(cfg, gui=wants_gui(cfg, gui))
    ]


def log_name(p: topology.Process) -> str:
    """A process's log file in OUT/proc/."""
    return {"policy": "policy-service.log", "clock": "clock.log"}.get(p.role, f"{p.role}-{p.ident}.log")


def stop_all(procs: list[Proc], grace: float = 10.0) -> None:
    deadline = time.monotonic() + grace
    for p in procs:
        if p.popen and p.popen.poll() is None:
            try:
                p.popen.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
    for p in procs:
        if p.popen is None:
            continue
        try:
            p.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("%s %s did not stop on SIGTERM; killing it", p.role, p.ident)
            p.popen.kill()
            p.popen.wait()
        if p.popen.returncode != 0:
            log.warning("%s %s ended with exit status %s; see %s", p.role, p.ident, p.popen.returncode, p.log_path)


def failure(p: Proc, rc, why: str) -> str:
    """Why the run failed, as the launcher says it: the process's role, its exit status and the line of
    its log that says why (``cause``) first, then the last lines of that log."""
    because = cause(tail(p.log_path, 400))
    return (
        f"{p.role} {p.ident} exited with {rc}"
        + (f": {because}" if because else "")
        + f"\n{why}. The last lines of {p.log_path}:\n"
        + tail(p.log_path)
    )
