"""``flexmlfd run``: validate the config, start every component as its own OS process, supervise
them (an LCI that dies is restarted and rebuilds its policy from its log), stop them cleanly, and
write OUT/summary.json from the run's records.

    flexmlfd run configs/beacon_homing.toml --robots 7 --policy common --seed 1 --out runs/b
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

from . import metrics
from .bus.keys import Keys
from .bus.node import Node
from .bus.trust import TOKEN_ENV, new_token
from .bus.zconfig import ZenohSettings, free_port
from .config import Config, ConfigError, check_classifier, load_config
from .tasks import get_task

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

    def start(self, env) -> None:
        f = open(self.log_path, "ab")
        self.popen = subprocess.Popen(self.argv, stdout=f, stderr=subprocess.STDOUT, env=env,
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
    from .gui.server import bind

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
    procs = [Proc("policy", "service", py + ["policy-service", *common], procs_dir / "policy-service.log")]
    for rid in cfg.robot_ids:
        procs.append(Proc("robot", rid, py + ["robot", *common, "--id", rid], procs_dir / f"robot-{rid}.log"))
    for rid in cfg.robot_ids:
        procs.append(Proc("lci", rid, py + ["lci", *common, "--id", rid], procs_dir / f"lci-{rid}.log",
                          restartable=True))
    if cfg.teacher.kind == "simulated":
        procs.append(Proc("teacher", "sim", py + ["teacher", *common, "--id", "sim"], procs_dir / "teacher-sim.log"))
    if wants_gui(cfg, gui):
        procs.append(Proc("gui", "main", py + ["gui", *common], procs_dir / "gui-main.log"))
    procs.append(Proc("clock", "main", py + ["clock", *common], procs_dir / "clock.log"))
    return procs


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


def run(config: str, out: str, overrides: dict | None = None, on_started=None, resume: bool = False,
        gui: bool = False, record: str | None = None) -> dict:
    """Run one training session to the end; returns the summary (also in OUT/summary.json).
    With ``resume`` the LCIs rebuild their policies from the logs already in OUT and go on; with
    ``gui`` (always with a human teacher) the teacher's web page is served too. With ``record`` a
    session recorder (fleet/recorder.py) writes every message to that MCAP file: it starts before the
    others and stops after them."""
    t_wall = time.monotonic()
    cfg = load_config(config, overrides)
    validate(cfg, config)
    if wants_gui(cfg, gui):
        check_gui_port(cfg, config)
    outp = Path(out)
    logs = Path(cfg.log.dir) if Path(cfg.log.dir).is_absolute() else outp / cfg.log.dir
    old = sorted(logs.glob("*.mcap")) if logs.is_dir() else []
    if old and not resume:
        raise ConfigError(f"--out {out}: {logs} already holds demonstration logs ({old[0].name}, ...); "
                          "pass --resume to go on training from them, or choose another --out")
    if record and Path(record).exists():
        raise ConfigError(f"--record {record}: exists; choose another file")
    outp.mkdir(parents=True, exist_ok=True)
    for stale in ("events.jsonl", "episodes.json", "summary.json", "teacher-sim.jsonl", "teacher-sim.json",
                  "gui-main.url"):
        (outp / stale).unlink(missing_ok=True)
    resolved = outp / "config.json"
    resolved.write_text(cfg.model_dump_json(indent=1))
    port = free_port()
    rendezvous = f"tcp/127.0.0.1:{port}"
    child = ZenohSettings(mode=cfg.zenoh.mode, connect=cfg.zenoh.connect or [rendezvous],
                          listen=cfg.zenoh.listen or ["tcp/127.0.0.1:0"], multicast=cfg.zenoh.multicast)
    procs = plan(cfg, resolved, outp, child, gui)
    recorder = None
    if record:
        recorder = Proc("recorder", "session", [sys.executable, "-m", "fleet.cli", "record", str(resolved), "--out",
                                                str(record), *child.to_args()], outp / "proc" / "recorder.log")
    env = dict(os.environ)
    env.setdefault(TOKEN_ENV, new_token())  # every child signs what it sends with it (fleet/bus/trust.py)
    env.setdefault("PYTHONUNBUFFERED", "1")
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")  # tiny matrices: BLAS threads only fight the other processes for 2 cores
    keys = Keys(cfg.fleet.name)
    with Node(keys, "launcher", "main", ZenohSettings(listen=[rendezvous], connect=list(cfg.zenoh.connect))) as node:
        if recorder:
            recorder.start(env)
            up = node.wait_alive("recorder", {"session"}, timeout=cfg.clock.peer_timeout_s * 3)
            if "session" not in up:
                stop_all([recorder])
                raise RuntimeError(f"the session recorder did not come up; see {recorder.log_path}")
        for p in procs:
            p.start(env)
        if wants_gui(cfg, gui):
            announce_gui(outp, next(p for p in procs if p.role == "gui"))
        if on_started:
            on_started(procs, child)
        clock = next(p for p in procs if p.role == "clock")
        failed = None
        try:
            while clock.popen.poll() is None:
                time.sleep(0.2)
                for p in procs:
                    if p is clock or p.popen.poll() is None:
                        continue
                    if p.restartable and p.popen.returncode != 0 and p.restarts < 5:
                        p.restarts += 1
                        log.warning("%s %s exited (%s); restarting it (restart %d)", p.role, p.ident,
                                    p.popen.returncode, p.restarts)
                        p.start(env)
                    elif p.popen.returncode != 0:
                        failed = f"{p.role} {p.ident} exited with {p.popen.returncode}; see {p.log_path}"
                        break
                if recorder and not failed and recorder.popen.poll() is not None:
                    failed = f"the session recorder exited with {recorder.popen.returncode}; see {recorder.log_path}"
                if failed:
                    break
        except KeyboardInterrupt:  # Ctrl-C: end the session as the clock would, keep what was taught
            log.warning("interrupted: stopping the fleet; the summary covers the run so far")
            clock.popen.send_signal(signal.SIGTERM)
            try:
                clock.popen.wait(timeout=cfg.clock.peer_timeout_s)
            except subprocess.TimeoutExpired:
                failed = "interrupted, and the clock did not stop"
        finally:
            # the clock's stop tick ends everyone else; give them a moment, then SIGTERM
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and any(p.popen.poll() is None for p in procs) and not failed:
                time.sleep(0.1)
            stop_all(procs)
            if recorder:  # last: it has heard everything the others said
                time.sleep(0.3)
                stop_all([recorder], grace=30.0)  # it may still be writing a backlog
    if failed:
        raise RuntimeError(f"run failed: {failed}")
    if clock.popen.returncode != 0:
        raise RuntimeError(f"run failed: the clock exited with {clock.popen.returncode}; see {clock.log_path}")
    return write_summary(cfg, outp, time.monotonic() - t_wall)


def announce_gui(out: Path, proc: Proc, timeout: float = 30.0) -> None:
    """Print the page's address as soon as the GUI process serves it."""
    url_file = out / "gui-main.url"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.popen.poll() is None:
        if url_file.exists() and url_file.read_text().strip():
            print(f"teacher's page: {url_file.read_text().strip()}", file=sys.stderr, flush=True)
            return
        time.sleep(0.1)
    log.warning("the GUI did not come up; see %s", proc.log_path)


def read_records(out: Path) -> list[dict]:
    with open(out / "events.jsonl") as f:
        return [json.loads(line) for line in f if line.strip()]


def teacher_time(cfg: Config, out: Path) -> float | None:
    """Simulated seconds the simulated teacher spent (its own account, else its command log)."""
    if cfg.teacher.kind != "simulated":
        return None
    rep = out / "teacher-sim.json"
    if rep.exists():
        return float(json.loads(rep.read_text())["busy_s"])
    cmds = out / "teacher-sim.jsonl"
    if not cmds.exists():
        return None
    with open(cmds) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    default = {"demonstration": cfg.teacher.demo_response_s, "correction": cfg.teacher.correction_response_s}
    return sum(r.get("dur", default.get(r["kind"], 0.0)) for r in rows)


def write_summary(cfg: Config, out: Path, wall: float) -> dict:
    records = read_records(out)
    eps = json.loads((out / "episodes.json").read_text())
    s = metrics.summary(records, eps["episodes"], eps["learned"], eps["ticks"], eps["tick_s"], robots=cfg.robot_ids,
                        policy=cfg.policy_kind, seed=cfg.fleet.seed, window_s=cfg.clock.autonomy_window_s,
                        teacher_busy_s=teacher_time(cfg, out))
    s["policy_of"] = {r: cfg.policy_id(r) for r in cfg.robot_ids}  # each robot's policy (group)
    s["wall_time_s"] = round(wall, 3)
    s["clock_wall_time_s"] = round(eps["wall_time_s"], 3)
    s["ticks_per_s"] = round(eps["ticks"] / max(eps["wall_time_s"], 1e-9), 1)
    (out / "summary.json").write_text(json.dumps(s, indent=1))
    return s


def table(s: dict) -> str:
    rows = [
        ("robots", s["robots"]), ("policy", s["policy"]), ("seed", s["seed"]), ("learned", s["learned"]),
        ("episodes", s["episodes"]), ("demonstrations", s["demonstrations_total"]),
        ("  per robot", " ".join(f"{k}:{v}" for k, v in s["demonstrations_per_robot"].items())),
        ("corrections", s["corrections_total"]), ("mode switches", s.get("mode_changes_total", 0)),
        ("training time (sim)", f"{s['training_time_s']:.1f} s"),
        ("longest request period", f"{s['longest_request_period_s']:.1f} s"),
        ("mean wait", f"{s['mean_wait_s']:.2f} s"), ("wall time", f"{s['wall_time_s']:.1f} s"),
        ("ticks/s", s.get("ticks_per_s", "")),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
