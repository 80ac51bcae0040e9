"""``flexmlfd run``: validate the config, make OUT ready, start every component as its own OS process,
supervise them (any that dies is restarted, within a budget per time window, and takes back what it owned:
docs/ARCHITECTURE.md, "Faults"), stop them cleanly (also on SIGINT / SIGTERM), and write
OUT/summary.json from the run's records. The processes are ``fleet.launch.processes``, the
supervision loop ``fleet.launch.supervisor``.

    flexmlfd run fleet/configs/beacon_homing.toml --robots 7 --policy common --seed 1 --out runs/b
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path

from fleet import topology
from fleet.bus.keys import Keys
from fleet.bus.trust import POLICIES_ENV, ROSTER_ENV, TOKEN_ENV, new_token, session_roster
from fleet.bus.zconfig import ZenohSettings, fleet_mode, free_port
from fleet.config import Config, ConfigError, load_config
from fleet.launch.processes import Proc, external_robots, failure, plan, wants_gui, write_external
from fleet.launch.session_files import SESSION_FILES, keep_earlier
from fleet.launch.summary import write_summary
from fleet.launch.supervision import RestartBudget
from fleet.launch.supervisor import supervise
from fleet.validate import validate

log = logging.getLogger(__name__)


def overrides_from(
    robots: int | None, policy: str | None, seed: int | None, teacher: str | None = None, extra: dict | None = None
) -> dict:
    o = dict(extra or {})
    if robots is not None:
        o["robots.count"] = robots
    if policy is not None:
        o["policy.mode"] = policy
    if seed is not None:
        o["fleet.seed"] = seed
    if teacher is not None:
        o["teacher.kind"] = teacher
        if teacher == "human":
            o["clock.mode"] = "wall"
    return o


def check_gui_port(cfg: Config, source: str) -> None:
    """The page's port must be free before anything starts."""
    from fleet.gui.server import bind

    try:
        bind(cfg.gui.host, cfg.gui.port).close()
    except OSError as exc:
        raise ConfigError(f"{source}: gui.host/gui.port = {cfg.gui.host}:{cfg.gui.port}: {exc}") from None


class Interrupted(KeyboardInterrupt):
    """``run`` was told to stop by SIGINT or SIGTERM. The session ended as the clock's stop ends it
    (every process stopped, the last tick's teaching in the logs) and ``summary`` is the summary of
    what happened so far (also in OUT/summary.json, with ``"interrupted": "SIGINT"`` or ``"SIGTERM"``),
    or None if the clock never reached tick 0. A KeyboardInterrupt, so callers that know nothing of
    it treat it as Ctrl-C."""

    def __init__(self, signum: int, summary: dict | None):
        super().__init__(signal.Signals(signum).name)
        self.signum, self.summary = signum, summary

    @property
    def exit_status(self) -> int:
        return 128 + self.signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM


def _catch_signals(got: list[int]) -> dict:
    """SIGINT and SIGTERM append their number to ``got`` (the supervision loop acts on it); returns the
    old handlers. Only the main thread can set handlers: elsewhere (a caller's worker thread) nothing."""
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum, _frame):
        got.append(signum)

    return {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}


def run(
    config: str,
    out: str,
    overrides: dict | None = None,
    on_started=None,
    resume: bool = False,
    gui: bool = False,
    record: str | None = None,
    progress: bool = False,
) -> dict:
    """Run one training session to the end; returns the summary (also in OUT/summary.json).
    With ``resume`` the LCIs rebuild their policies from the logs already in OUT and go on (the earlier
    session's records are kept in OUT/earlier/<n>/); with ``gui`` (always with a human teacher) the
    teacher's web page is served too. With ``record`` a session recorder (fleet/logs/recorder.py) writes every
    message to that MCAP file: it starts before the others and stops after them.

    A process that dies is restarted, at most ``supervision.max_restarts`` times in any
    ``supervision.restart_period_s`` seconds; one that dies more often ends the run (RuntimeError naming
    it and quoting its log). SIGINT or SIGTERM end the session as the clock's stop does and raise
    ``Interrupted`` carrying the summary so far. With ``progress`` a status line on stderr says what
    the session has done so far (fleet/launch/status.py)."""
    t_wall = time.monotonic()
    status = None
    if progress:
        from fleet.launch.status import StatusLine

        status = StatusLine(Path(out))
        status.say("starting: checking the config", force=True)
    try:
        return _run(config, out, overrides, on_started, resume, gui, record, status, t_wall)
    except BaseException:
        if status is not None:
            status.close(keep=False)
            status = None
        raise
    finally:
        if status is not None:
            status.close()


def _run(
    config: str,
    out: str,
    overrides: dict | None,
    on_started,
    resume: bool,
    gui: bool,
    record: str | None,
    status,
    t_wall: float,
) -> dict:
    cfg = load_config(config, overrides)
    validate(cfg, config)
    try:
        external_robots(cfg)  # robots run by programs outside flexmlfd (docs/robot-contract.md)
    except ValueError as exc:
        raise ConfigError(f"{config}: {exc}") from None
    if wants_gui(cfg, gui):
        check_gui_port(cfg, config)
    outp = prepare_out(cfg, out, resume, record)
    resolved = outp / "config.json"
    resolved.write_text(cfg.model_dump_json(indent=1))
    port = free_port()
    rendezvous = f"tcp/127.0.0.1:{port}"
    mode = fleet_mode(cfg.zenoh.mode, len(topology.processes(cfg, gui=wants_gui(cfg, gui))) + bool(record))
    child = ZenohSettings(
        mode=mode,
        connect=cfg.zenoh.connect or [rendezvous],
        listen=cfg.zenoh.listen or ["tcp/127.0.0.1:0"],
        multicast=cfg.zenoh.multicast,
    )
    procs = plan(cfg, resolved, outp, child, gui)
    recorder = None
    if record:
        recorder = Proc(
            "recorder",
            topology.SESSION_ID,
            [sys.executable, "-m", "fleet.cli", "record", str(resolved), "--out", str(record), *child.to_args()],
            outp / "proc" / "recorder.log",
        )
        recorder.budget = RestartBudget(cfg.supervision.max_restarts, cfg.supervision.restart_period_s)
    for p in procs:
        p.budget = RestartBudget(cfg.supervision.max_restarts, cfg.supervision.restart_period_s)
    env = child_env(cfg)
    write_external(cfg, outp, child, env)  # OUT/external-<id>.json: what their programs need
    keys = Keys(cfg.fleet.name)
    signals: list[int] = []  # SIGINT / SIGTERM received, in order
    old_handlers = _catch_signals(signals)
    try:
        failed = supervise(cfg, keys, procs, recorder, env, outp, rendezvous, child, signals, gui, on_started, status)
    finally:
        for s, h in old_handlers.items():
            signal.signal(s, h)
    clock = next(p for p in procs if p.role == "clock")
    if failed:
        raise RuntimeError(f"run failed: {failed}")
    if signals:
        summary = None
        if clock.popen is not None and clock.popen.returncode == 0 and (outp / "episodes.json").exists():
            summary = write_summary(cfg, outp, time.monotonic() - t_wall, interrupted=signal.Signals(signals[0]).name)
        raise Interrupted(signals[0], summary)
    if clock.popen.returncode != 0:
        raise RuntimeError("run failed: " + failure(clock, clock.popen.returncode, "the session cannot go on"))
    return write_summary(cfg, outp, time.monotonic() - t_wall)


def prepare_out(cfg: Config, out: str, resume: bool, record: str | None) -> Path:
    """The run's folder OUT, checked and made ready: refused if it is a file or already holds
    demonstration logs (without ``resume``), or if the recording exists; then made, cleared of logs
    without records (from a failed start) and of the last session's files (with ``resume`` those are
    kept in OUT/earlier/<n>/ first)."""
    outp = Path(out)
    bad = next((q for q in (outp, *outp.parents) if q.exists() and not q.is_dir()), None)
    if bad is not None:
        raise ConfigError(f"--out {out}: {bad} is a file, not a folder; choose a folder for the run's outputs")
    logs = Path(cfg.log.dir) if Path(cfg.log.dir).is_absolute() else outp / cfg.log.dir
    old, empty = demonstration_logs(logs)
    if old and not resume:
        raise ConfigError(
            f"--out {out}: {logs} already holds demonstration logs ({old[0].name}, ...); "
            "pass --resume to go on training from them, or choose another --out"
        )
    if record and Path(record).exists():
        raise ConfigError(f"--record {record}: exists; choose another file")
    outp.mkdir(parents=True, exist_ok=True)
    if not resume:
        for p in empty:  # left by a start that failed before any demonstration
            log.info("removing %s: a demonstration log without records (from a failed start)", p)
            p.unlink()
    if resume:
        keep_earlier(outp)
    for stale in SESSION_FILES + ("gui-main.url",):
        (outp / stale).unlink(missing_ok=True)
    return outp


def child_env(cfg: Config | None = None) -> dict:
    """The environment the children start from: this one's, plus the session's secret and roster, from
    which each child is handed its own keyring instead (``Proc.start``: fleet.bus.trust.child_env)."""
    env = dict(os.environ)
    env.setdefault(TOKEN_ENV, new_token())  # the launcher's alone: each child gets its own keys from it
    if cfg is not None:
        env[ROSTER_ENV] = ",".join(session_roster(cfg.robot_ids, cfg.teacher_ids))  # every member's MAC vector
        env[POLICIES_ENV] = json.dumps({r: cfg.policy_id(r) for r in cfg.robot_ids})  # who trains which
    env.setdefault("PYTHONUNBUFFERED", "1")
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")  # tiny matrices: BLAS threads only fight the other processes for 2 cores
    return env


def demonstration_logs(logs: Path) -> tuple[list[Path], list[Path]]:
    """The MCAP files in a log folder as (logs with records, logs without any): an LCI that started and
    died before its first demonstration leaves a log with a header and no record, which holds nothing
    to protect."""
    from lci.log import read_log

    full, empty = [], []
    for p in sorted(logs.glob("*.mcap")) if logs.is_dir() else []:
        try:
            got = read_log(p)
        except OSError:
            got = None
        # no record, but a log's start read (a file that is not MCAP at all is not ours to remove)
        (empty if got is not None and not got.records and got.bytes_read > 0 else full).append(p)
    return full, empty
