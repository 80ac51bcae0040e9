"""``flexmlfd run``: validate the config, start every component as its own OS process, supervise
them (any that dies is restarted, within a budget per time window, and takes back what it owned:
docs/ARCHITECTURE.md, "Faults"), stop them cleanly (also on SIGINT / SIGTERM), and write
OUT/summary.json from the run's records.

    flexmlfd run fleet/configs/beacon_homing.toml --robots 7 --policy common --seed 1 --out runs/b
"""
from __future__ import annotations

import logging
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from fleet import topology
from fleet.bus.keys import Keys
from fleet.bus.node import Node
from fleet.bus.trust import TOKEN_ENV, new_token
from fleet.bus.zconfig import ZenohSettings, fleet_mode, free_port, rendezvous_mode
from fleet.config import Config, ConfigError, check_classifier, load_config
from fleet.launch import formation
from fleet.launch.session_files import SESSION_FILES, keep_earlier, recording_part
from fleet.launch.summary import write_summary
from fleet.launch.supervision import RestartBudget, cause, stop_announced, tail
from fleet.tasks import get_task

log = logging.getLogger(__name__)


def validate(cfg: Config, source: str) -> None:
    """Everything that can be checked before a process starts."""
    from sim.platforms import check_against_platform

    if cfg.teacher.kind == "human" and cfg.clock.mode != "wall":
        raise ConfigError(f"{source}: clock.mode = {cfg.clock.mode!r} with teacher.kind = 'human': a person cannot "
                          "keep a lockstep clock; use 'wall' (--teacher human sets it)")
    for check in (lambda: check_against_platform(cfg), lambda: get_task(cfg.fleet.task).check_config(cfg)):
        try:
            check()
        except ValueError as exc:
            raise ConfigError(f"{source}: {exc}") from None
    check_classifier(cfg, source)
    from fleet.teacher.selection import get_selection
    try:
        get_selection(cfg.teacher.selection)
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    from sim.world import world_kind
    try:
        world_kind(cfg.fleet.task).check(cfg)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: world: {exc}") from None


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
        self.popen = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=env,
                                      start_new_session=True, preexec_fn=die_with_parent)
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


def overrides_from(robots: int | None, policy: str | None, seed: int | None, teacher: str | None = None,
                   extra: dict | None = None) -> dict:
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
    return [Proc(p.role, p.ident, py + [p.command, *common, *p.id_args], procs_dir / log_name(p), restartable=True,
                 rejoin_args=("--rejoin",) if p.role == "clock" else ())
            for p in topology.processes(cfg, gui=wants_gui(cfg, gui))]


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


def run(config: str, out: str, overrides: dict | None = None, on_started=None, resume: bool = False,
        gui: bool = False, record: str | None = None, progress: bool = False) -> dict:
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


def _run(config: str, out: str, overrides: dict | None, on_started, resume: bool, gui: bool, record: str | None,
         status, t_wall: float) -> dict:
    cfg = load_config(config, overrides)
    validate(cfg, config)
    if wants_gui(cfg, gui):
        check_gui_port(cfg, config)
    outp = Path(out)
    bad = next((q for q in (outp, *outp.parents) if q.exists() and not q.is_dir()), None)
    if bad is not None:
        raise ConfigError(f"--out {out}: {bad} is a file, not a folder; choose a folder for the run's outputs")
    logs = Path(cfg.log.dir) if Path(cfg.log.dir).is_absolute() else outp / cfg.log.dir
    old, empty = demonstration_logs(logs)
    if old and not resume:
        raise ConfigError(f"--out {out}: {logs} already holds demonstration logs ({old[0].name}, ...); "
                          "pass --resume to go on training from them, or choose another --out")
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
    resolved = outp / "config.json"
    resolved.write_text(cfg.model_dump_json(indent=1))
    port = free_port()
    rendezvous = f"tcp/127.0.0.1:{port}"
    mode = fleet_mode(cfg.zenoh.mode, len(topology.processes(cfg, gui=wants_gui(cfg, gui))) + bool(record))
    child = ZenohSettings(mode=mode, connect=cfg.zenoh.connect or [rendezvous],
                          listen=cfg.zenoh.listen or ["tcp/127.0.0.1:0"], multicast=cfg.zenoh.multicast)
    procs = plan(cfg, resolved, outp, child, gui)
    recorder = None
    if record:
        recorder = Proc("recorder", topology.SESSION_ID, [sys.executable, "-m", "fleet.cli", "record", str(resolved), "--out",
                                                str(record), *child.to_args()], outp / "proc" / "recorder.log")
        recorder.budget = RestartBudget(cfg.supervision.max_restarts, cfg.supervision.restart_period_s)
    for p in procs:
        p.budget = RestartBudget(cfg.supervision.max_restarts, cfg.supervision.restart_period_s)
    env = dict(os.environ)
    env.setdefault(TOKEN_ENV, new_token())  # every child signs what it sends with it (fleet/bus/trust.py)
    env.setdefault("PYTHONUNBUFFERED", "1")
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")  # tiny matrices: BLAS threads only fight the other processes for 2 cores
    keys = Keys(cfg.fleet.name)
    signals: list[int] = []  # SIGINT / SIGTERM received, in order
    old_handlers = _catch_signals(signals)
    try:
        failed = supervise(cfg, keys, procs, recorder, env, outp, rendezvous, child, signals, gui, on_started,
                           status)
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


def supervise(cfg: Config, keys: Keys, procs: list[Proc], recorder: Proc | None, env: dict, outp: Path,
              rendezvous: str, child: ZenohSettings, signals: list[int], gui: bool, on_started,
              status=None) -> str | None:
    """Start the processes, restart those that die (within their budget), and stop them all when the
    clock ends or a signal says so; with ``status`` (fleet.launch.status.StatusLine) show progress.
    Returns why the run failed, or None."""
    clock = next(p for p in procs if p.role == "clock")
    failed = None
    first_recording = Path(recorder.argv[recorder.argv.index("--out") + 1]) if recorder else None
    with Node(keys, "launcher", topology.MAIN_ID, ZenohSettings(mode=rendezvous_mode(child.mode), listen=[rendezvous],
                                                                    connect=list(cfg.zenoh.connect))) as node:
        everyone = procs + ([recorder] if recorder else [])
        expected = {keys.alive(p.role, p.ident): f"{p.role} {p.ident}" for p in everyone}
        up: set[str] = set()
        if status is not None:  # passive: liveliness tokens only, nobody waits for the launcher
            for role in dict.fromkeys(p.role for p in everyone):
                node.watch_alive(role)
            status.starting(0, len(expected), list(expected.values()))

        def show() -> None:
            if status is None:
                return
            while True:
                try:
                    item = node.inbox.get_nowait()
                except queue.Empty:
                    break
                if item.tag == "alive" and item.key in expected:
                    (up.add if item.msg else up.discard)(item.key)
            status.read()
            if status.progress.tick is None and len(up) < len(expected):
                status.starting(len(up), len(expected), [w for k, w in expected.items() if k not in up])
            else:
                status.update()

        if recorder:
            recorder.start(env)
            up = node.wait_alive("recorder", {recorder.ident}, timeout=cfg.clock.peer_timeout_s * 3)
            if recorder.ident not in up:
                stop_all([recorder])
                return f"the session recorder did not come up; see {recorder.log_path}"
        if signals:  # told to stop before anything started
            stop_all([recorder] if recorder else [])
            return None
        for p in procs:
            p.start(env)
        if wants_gui(cfg, gui):
            announce_gui(outp, next(p for p in procs if p.role == "gui"), signals)
        if on_started:
            on_started(procs, child)
        ended = False  # the clock has announced its stop (then a process that exits 0 is done, not failed)
        told = 0  # stop requests sent to the clock (the first winds the session down, a second ends it at once)
        told_at = 0.0
        try:
            while not (clock.popen.poll() is not None and (clock.popen.returncode == 0 or told)):
                time.sleep(0.2)
                show()
                now = time.monotonic()
                if signals and told < min(len(signals), 2):
                    if not told:
                        log.warning("%s: ending the session as the clock's stop does; the summary covers the "
                                    "run so far", signal.Signals(signals[0]).name)
                    clock.popen.send_signal(signal.SIGTERM)
                    told, told_at = told + 1, now
                elif told == 1 and now - told_at > 2 * cfg.clock.peer_timeout_s:
                    clock.popen.send_signal(signal.SIGTERM)  # the wind-down is stuck: stop at once
                    told, told_at = 2, now
                elif told == 2 and now - told_at > cfg.clock.peer_timeout_s:
                    log.error("the clock did not stop; stopping everything")
                    break
                for p in procs:
                    if p.popen.poll() is None:
                        continue
                    if p.popen.returncode == 0:
                        ended = ended or stop_announced(outp / "clock.jsonl")
                        if told or ended or p.role == "clock":
                            continue  # it saw the session's stop
                    if told:
                        continue  # stopping anyway
                    rc = p.popen.returncode
                    if rc == 0:
                        rc = "0 before the clock's stop"
                        log.warning("%s %s exited with 0 before the clock's stop: treated as a failure", p.role,
                                    p.ident)
                    if p.role == "clock" and (failed := formation.explain_run(outp, procs)):
                        break  # the fleet did not form: no restart would change that
                    if p.restartable and p.budget.allow(now):
                        p.restarts += 1
                        log.warning("%s %s exited (%s); restarting it (restart %d, %d in the last %.0f s)", p.role,
                                    p.ident, rc, p.restarts, p.budget.recent(now), p.budget.period_s)
                        p.start(env)
                    else:
                        why = (f"it died {p.budget.recent(now) + 1} times in {p.budget.period_s:.0f} s (at most "
                               f"{p.budget.intensity} restarts allowed in that time)" if p.restartable
                               else "it is not restarted")
                        failed = failure(p, rc, why)
                        break
                if recorder and not failed and not told and recorder.popen.poll() is not None:
                    rc = recorder.popen.returncode
                    if rc != 0 and recorder.budget.allow(now):
                        # it goes on in a new file beside the first (whose complete chunks stay readable)
                        recorder.restarts += 1
                        at = recorder.argv.index("--out") + 1
                        part = recording_part(first_recording, recorder.restarts)
                        recorder.argv[at] = str(part)
                        log.warning("the session recorder exited (%s); restarting it, recording to %s", rc, part)
                        recorder.start(env)
                    else:
                        failed = failure(recorder, rc, "its restarts are used up" if rc != 0 else
                                         "before the clock's stop")
                if failed:
                    break
        finally:
            if status is not None:
                status.update()
            # the clock's stop tick ends everyone else; give them a moment, then SIGTERM
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and any(p.popen.poll() is None for p in procs) and not failed:
                time.sleep(0.1)
            stop_all(procs)
            if recorder:  # last: it has heard everything the others said
                time.sleep(0.3)
                stop_all([recorder], grace=30.0)  # it may still be writing a backlog
    return failed


def failure(p: Proc, rc, why: str) -> str:
    """Why the run failed, as the launcher says it: the process's role, its exit status and the line of
    its log that says why (``cause``) first, then the last lines of that log."""
    because = cause(tail(p.log_path, 400))
    return (f"{p.role} {p.ident} exited with {rc}" + (f": {because}" if because else "") +
            f"\n{why}. The last lines of {p.log_path}:\n" + tail(p.log_path))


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


def announce_gui(out: Path, proc: Proc, signals: list[int] | None = None, timeout: float = 30.0) -> None:
    """Print the page's address as soon as the GUI process serves it."""
    url_file = out / "gui-main.url"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.popen.poll() is None and not signals:
        if url_file.exists() and url_file.read_text().strip():
            print(f"teacher's page: {url_file.read_text().strip()}", file=sys.stderr, flush=True)
            return
        time.sleep(0.1)
    log.warning("the GUI did not come up; see %s", proc.log_path)
