"""The log commands of ``flexmlfd``:

    flexmlfd record CONFIG --out FILE [--keys KE ...]          # the session recorder, on its own
    flexmlfd log info FILE...                                  # rosbag-style summary (session or demo logs)
    flexmlfd log cat FILE [--topics GLOB|KEYEXPR ...] [--start S] [--end S]    # JSON lines
    flexmlfd log summary SESSION.mcap                          # the run's summary.json, from the log alone
    flexmlfd log replay FILE [-r R] [-l] [--clock wall|sim] [--topics ...] [--start S] [--end S] [--remap FLEET] [--gui]
    flexmlfd policy fit LOGS... --policy individual|common [--classifier DOTTED] --out p.joblib
    flexmlfd evaluate CONFIG --robots N --from-logs DIR --policy common|individual --episodes 20 --seed S
"""
from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from fleet.bus import zconfig
from fleet.topology import SESSION_ID

log = logging.getLogger(__name__)


def register(sub) -> None:
    r = sub.add_parser("record", help="record every message of a fleet to one MCAP file")
    r.add_argument("config")
    r.add_argument("--out", required=True, help="the MCAP file to write")
    r.add_argument("--keys", nargs="+", metavar="KEYEXPR", help="key expressions (default: the fleet's prefix/**)")
    r.add_argument("--id", default=SESSION_ID, help="the recorder's liveliness id")
    r.add_argument("--until-stop", action="store_true", help="exit after the clock's stop tick")
    r.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    r.add_argument("--flush-s", type=float, default=0.5, help="close a chunk at least this often (s)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    zconfig.add_arguments(r)

    lg = sub.add_parser("log", help="inspect, print, summarise and replay MCAP logs")
    ls = lg.add_subparsers(dest="log_cmd", required=True)
    i = ls.add_parser("info", help="duration, counts per channel and kind, robots, episodes, demonstrations")
    i.add_argument("files", nargs="+")
    i.add_argument("--json", action="store_true")
    c = ls.add_parser("cat", help="print messages as JSON lines")
    c.add_argument("file")
    _selection(c)
    s = ls.add_parser("summary", help="recompute the run's summary.json from a session log")
    s.add_argument("file")
    p = ls.add_parser("replay", help="republish a log over Zenoh with its original timing scaled")
    p.add_argument("file")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="time scale, as ros2 bag play's; 0 = as fast as possible")
    p.add_argument("-l", "--loop", action="store_true", help="start again from the first message when done")
    p.add_argument("--remap", metavar="FLEET", help="publish under flexmlfd/FLEET/ instead of the recorded prefix")
    p.add_argument("--wait", type=float, default=2.0, help="wait up to this long for subscribers before starting (s)")
    p.add_argument("--gui", action="store_true", help="show the replay in the teacher's web page (watch only)")
    p.add_argument("--port", type=int, default=8080, help="with --gui: the page's port (0: any free port)")
    _selection(p, replay=True)
    zconfig.add_arguments(p)

    po = sub.add_parser("policy", help="policies from demonstration logs")
    ps = po.add_subparsers(dest="policy_cmd", required=True)
    f = ps.add_parser("fit", help="fit individual or common policies from LCI demonstration logs")
    f.add_argument("logs", nargs="+", help="OUT/logs/*.mcap files or directories of them")
    f.add_argument("--policy", choices=["individual", "common"], required=True)
    f.add_argument("--classifier", help="dotted path of a classifier with predict_proba (default: the logs' config)")
    f.add_argument("--params", help="classifier parameters as JSON (default: the config's, for its classifier)")
    f.add_argument("--first", type=int, help="only the first N demonstrations and corrections of each log")
    f.add_argument("--out", required=True, help="joblib file to write")

    e = sub.add_parser("evaluate", help="fresh episodes in autonomous mode with policies from logs, no teacher")
    e.add_argument("config")
    e.add_argument("--robots", type=int)
    src = e.add_mutually_exclusive_group(required=True)
    src.add_argument("--from-logs", nargs="+", metavar="DIR", help="demonstration logs (directories or files)")
    src.add_argument("--policy-file", help="a joblib file written by `flexmlfd policy fit`")
    e.add_argument("--policy", choices=["individual", "common"], help="how to use the logs (default: config)")
    e.add_argument("--classifier")
    e.add_argument("--first", type=int, help="with --from-logs: only the first N records of each log")
    e.add_argument("--episodes", type=int, default=20)
    e.add_argument("--seed", type=int, default=None, help="world seed (default: the config's + 1000)")
    e.add_argument("--max-episode-s", type=float, help="episode time limit (simulated s; default: the config's)")
    e.add_argument("--json", action="store_true")
    e.add_argument("--out", help="also write the report as JSON here")
    for p in (r, lg, po, e):
        p.set_defaults(func=dispatch)


def _selection(p, replay: bool = False) -> None:
    p.add_argument("--topics", nargs="+", metavar="GLOB|KEYEXPR")
    p.add_argument("--start", type=float, help="seconds from the first message")
    p.add_argument("--end", type=float, help="seconds from the first message")
    if replay:  # the same two clocks; replay also paces by the one chosen
        p.add_argument("--clock", choices=["wall", "sim", "log", "publish"], default="wall",
                       help="pace the replay and read --start/--end by the recorder's receipt time (wall, = log) "
                            "or by the messages' simulated time (sim, = publish)")
        return
    p.add_argument("--clock", choices=["log", "publish", "wall", "sim"], default="log",
                   help="--start/--end in receipt time (log, = wall) or simulated time (publish, = sim)")


def dispatch(args) -> int:
    from fleet.config import ConfigError
    from fleet.logs.reader import LogError

    try:
        return _dispatch(args)
    except (LogError, ConfigError) as exc:
        print(f"flexmlfd: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `log cat ... | head`
        return 0
    except KeyboardInterrupt:
        return 130


def _warn_alone(settings, what: str) -> None:
    if settings.mode == "peer" and not settings.connect and not settings.multicast:
        log.warning("%s: no --zenoh-connect and multicast scouting off: only peers that connect to this "
                    "process (it listens on %s) will be reached", what, settings.listen)


def _dispatch(args) -> int:
    from fleet.config import load_config
    from fleet.logs.reader import LogError, as_json, format_info, info, read_mcap, select, session_summary

    if args.cmd == "record":
        from fleet.logs.recorder import check_key_exprs
        from fleet.logs.recorder import main as record

        out = Path(args.out)
        if out.exists() and not args.force:
            raise LogError(f"--out {out}: exists; pass --force to overwrite it")
        try:
            check_key_exprs(args.keys or [])
        except ValueError as exc:
            raise LogError(str(exc)) from None
        settings = zconfig.from_args(args)
        _warn_alone(settings, "record")
        from fleet.config import parse_sets

        return record(load_config(args.config, parse_sets(args.set) or None), settings, str(out), args.keys, args.id,
                      args.until_stop, args.flush_s)
    if args.cmd == "log":
        if args.log_cmd == "info":
            infos = [info(read_mcap(f)) for f in args.files]
            if args.json:
                print(json.dumps(infos if len(infos) > 1 else infos[0], indent=1))
            else:
                print("\n\n".join(format_info(i) for i in infos))
            return 0
        if args.log_cmd == "cat":
            for m in select(read_mcap(args.file), args.topics, args.start, args.end, args.clock):
                sys.stdout.write(json.dumps(as_json(m)) + "\n")
            return 0
        if args.log_cmd == "summary":
            print(json.dumps(session_summary(read_mcap(args.file)), indent=1))
            return 0
        if args.log_cmd == "replay":
            from fleet.logs.replay import remapped, replay, target_fleet

            c = read_mcap(args.file)
            if c.truncated:
                log.warning("%s is truncated (%s): replaying the %d messages recovered", args.file, c.error,
                            len(c.messages))
            plan = remapped(select(c, args.topics, args.start, args.end, args.clock), target_fleet(args.remap))
            settings = zconfig.from_args(args)
            gui = _replay_gui(c, args, settings) if args.gui else None
            if gui is None:
                _warn_alone(settings, "replay")
            try:
                n = replay(plan, settings, rate=args.rate, loop=args.loop, wait_s=args.wait,
                           clock={"log": "wall", "publish": "sim"}.get(args.clock, args.clock))
                print(f"replayed {n} messages", file=sys.stderr)
                if gui is not None:
                    print("the page keeps the replay's last state; Ctrl-C to stop", file=sys.stderr, flush=True)
                    gui.wait()
            except KeyboardInterrupt:
                pass
            finally:
                if gui is not None and gui.poll() is None:
                    gui.terminate()
                    gui.wait(timeout=10)
            return 0
    if args.cmd == "policy" and args.policy_cmd == "fit":
        from fleet.inproc.offline import fit_from_logs, save

        params = _params(args.params)
        b = fit_from_logs(args.logs, args.policy, args.classifier, params, args.first)
        save(b, args.out)
        for pid, c in b.counts.items():
            print(f"{pid}: {c['points']} points ({c['demonstrations']} demonstrations, {c['corrections']} corrections, "
                  f"{c['undone']} undone left out) from {', '.join(c['robots'])}")
        print(f"wrote {args.out} ({b.mode}, {b.classifier})", file=sys.stderr)
        return 0
    if args.cmd == "evaluate":
        from fleet.inproc.offline import evaluate, fit_from_logs, format_report, load
        from fleet.launch.launcher import overrides_from, validate

        extra = {"clock.max_episode_s": args.max_episode_s} if args.max_episode_s else {}
        cfg = load_config(args.config, overrides_from(args.robots, args.policy, None, None, extra))
        validate(cfg, args.config)
        if args.policy_file:
            b = load(args.policy_file)
            if args.policy and args.policy != b.mode:
                raise LogError(f"--policy {args.policy}: {args.policy_file} holds {b.mode} policies")
        else:
            b = fit_from_logs(args.from_logs, cfg.policy.mode, args.classifier, first=args.first)
        seed = args.seed if args.seed is not None else cfg.fleet.seed + 1000
        r = evaluate(cfg, b, args.episodes, seed)
        if args.out:
            Path(args.out).write_text(json.dumps(r, indent=1))
        print(json.dumps(r, indent=1) if args.json else format_report(r))
        return 0
    return 1


def _replay_gui(c, args, settings):
    """Serve the teacher's page for the replayed fleet: a GUI process that listens on a free loopback
    port the replay connects to. It shows, never commands (there are no LCIs to answer)."""
    import subprocess
    import tempfile
    import time

    from fleet.bus.zconfig import free_port
    from fleet.gui.server import bind
    from fleet.launch.launcher import die_with_parent
    from fleet.logs.reader import LogError, session_config
    from fleet.logs.replay import target_fleet

    cfg = session_config(c)
    try:
        bind(cfg.gui.host, args.port).close()
    except OSError as exc:
        raise LogError(f"--port {args.port}: {exc}") from None
    tmp = Path(tempfile.mkdtemp(prefix="flexmlfd-replay-gui-"))
    (tmp / "config.json").write_text(cfg.model_dump_json())
    zport = free_port()
    fleet = target_fleet(args.remap) or cfg.fleet.name
    proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", "gui", str(tmp / "config.json"), "--out", str(tmp),
                             "--fleet", fleet, "--port", str(args.port), "--stay", "--replay",
                             "--zenoh-listen", f"tcp/127.0.0.1:{zport}"], preexec_fn=die_with_parent)
    settings.connect.append(f"tcp/127.0.0.1:{zport}")
    deadline = time.monotonic() + 30
    url = tmp / "gui-main.url"
    while time.monotonic() < deadline and proc.poll() is None and not url.exists():
        time.sleep(0.1)
    if not url.exists():
        proc.kill()
        raise LogError(f"--gui: the GUI did not come up (exit {proc.poll()})")
    print(f"replay's page: {url.read_text().strip()}", file=sys.stderr, flush=True)
    return proc


def _params(text: str | None):
    from fleet.logs.reader import LogError

    if text is None:
        return None
    try:
        v = json.loads(text)
    except ValueError as exc:
        raise LogError(f"--params {text!r}: not JSON ({exc})") from None
    if not isinstance(v, dict):
        raise LogError(f"--params {text!r}: give a JSON object of parameters")
    return v
