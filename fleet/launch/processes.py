"""The OS processes of ``flexmlfd run``: which are started (``plan``, from ``fleet.topology``), how one
is started (``Proc.start``: in its own session, SIGTERMed if the launcher dies), how they are stopped
(``stop_all``: SIGTERM, then SIGKILL after a grace), and how a failed one is reported (``failure``).
The supervision loop that uses them is ``fleet.launch.supervisor``.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from fleet import topology
from fleet.bus.trust import KEYS_ENV, KEYS_FIELD
from fleet.bus.trust import child_env as keyed_env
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
        env = keyed_env(env, f"{self.role}/{self.ident}")  # its own keys, not the session's secret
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
    """Whether the page gui/main runs: asked for, or the one person of a fleet without a team (the people
    of a team each have a page of their own, role teacher/<id>)."""
    return gui or (cfg.teacher.kind == "human" and not cfg.team)


def external_robots(cfg: Config) -> list[str]:
    """The robots run by a program outside flexmlfd (an entry's ``external = true``, or an id in
    ``robots.external``): ``run`` starts no robot process for them (docs/robot-contract.md). ValueError
    for an id that is not one of the fleet's robots."""
    ids = cfg.robot_ids
    unknown = [r for r in cfg.robots.external if r not in ids]
    if unknown:
        raise ValueError(f"robots.external = {unknown}: not a robot of this fleet; its robots are {ids}")
    return [e.id for e in cfg.robot_entries() if e.external or e.id in cfg.robots.external]


def write_external(cfg: Config, out: Path, settings: ZenohSettings, env: dict) -> list[Path]:
    """OUT/external-<id>.json for every external robot: what its program needs to join this session (the
    fleet name, its id, the Zenoh mode and endpoints, its own keyring to sign and check with, from the
    launcher's ``env``, the clock, its features with their declared ranges, its actions, the config's
    [world] and [task]); mode 600, since it holds its keys. Each is also said on stderr. Returns the
    files written."""
    ids, written = cfg.robot_ids, []
    for rid in external_robots(cfg):
        mine = cfg.for_robot(rid)
        info = {
            "contract": "docs/robot-contract.md",
            "fleet": cfg.fleet.name,
            "robot": rid,
            "index": ids.index(rid),
            "robots": ids,
            "seed": cfg.fleet.seed,
            "task": cfg.fleet.task,
            "zenoh": {
                "mode": settings.mode,
                "connect": list(settings.connect),
                "listen": [] if settings.mode == "client" else ["tcp/127.0.0.1:0"],
                "multicast": settings.multicast,
            },
            "keys_env": KEYS_ENV,
            KEYS_FIELD: keyring_of(env, f"robot/{rid}"),
            "clock": {"mode": cfg.clock.mode, "tick_s": cfg.clock.tick_s, "speed": cfg.clock.speed},
            "features": [f.model_dump() for f in mine.features],
            "actions": list(mine.actions),
            "world": dict(cfg.world),
            "task_params": dict(cfg.task),
        }
        path = out / f"external-{rid}.json"
        path.unlink(missing_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump(info, f, indent=1)
        written.append(path)
        print(
            f"external robot {rid}: not started here; start its program against {', '.join(settings.connect)} "
            f"(fleet {cfg.fleet.name!r}; endpoints and its keys in {path}). The clock waits for "
            f"alive/robot/{rid} before tick 0.",
            file=sys.stderr,
            flush=True,
        )
    return written


def keyring_of(env: dict, who: str) -> dict | None:
    """The keyring the launcher hands ``who`` (None: nothing is signed in this session)."""
    text = keyed_env(env, who).get(KEYS_ENV)
    return json.loads(text) if text else None


def plan(cfg: Config, cfg_path: Path, out: Path, settings: ZenohSettings, gui: bool = False) -> list[Proc]:
    py = [sys.executable, "-m", "fleet.cli"]
    zargs = settings.to_args()
    common = [str(cfg_path), "--out", str(out), *zargs]
    procs_dir = out / "proc"
    procs_dir.mkdir(parents=True, exist_ok=True)
    external = set(external_robots(cfg))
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
        if not (p.role == "robot" and p.ident in external)  # their own programs: the clock waits for them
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
