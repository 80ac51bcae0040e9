"""``flexmlfd log``: inspect, print, summarise and replay MCAP logs (fleet/logs/).

flexmlfd log info FILE...                                  # rosbag-style summary (session or demo logs)
flexmlfd log cat FILE [--topics GLOB|KEYEXPR ...] [--start S] [--end S]    # JSON lines
flexmlfd log summary SESSION.mcap                          # the run's summary.json, from the log alone
flexmlfd log replay FILE [-r R] [-l] [--clock wall|sim] [--topics ...] [--start S] [--end S] [--remap FLEET] [--gui]
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from fleet.bus import zconfig
from fleet.cli.common import log_errors, warn_alone

log = logging.getLogger(__name__)


def register(sub) -> None:
    lg = sub.add_parser("log", help="inspect, print, summarise and replay MCAP logs")
    ls = lg.add_subparsers(dest="log_cmd", required=True)
    i = ls.add_parser("info", help="duration, counts per channel and kind, robots, episodes, demonstrations")
    i.add_argument("files", nargs="+", help="session recordings or demonstration logs")
    i.add_argument("--json", action="store_true", help="print JSON instead of text")
    c = ls.add_parser("cat", help="print messages as JSON lines")
    c.add_argument("file", help="an MCAP file")
    _selection(c)
    s = ls.add_parser("summary", help="recompute the run's summary.json from a session log")
    s.add_argument("file", help="a session recording (flexmlfd run --record, flexmlfd record)")
    p = ls.add_parser("replay", help="republish a log over Zenoh with its original timing scaled")
    p.add_argument("file", help="an MCAP file")
    p.add_argument(
        "-r", "--rate", type=float, default=1.0, help="time scale, as ros2 bag play's; 0 = as fast as possible"
    )
    p.add_argument("-l", "--loop", action="store_true", help="start again from the first message when done")
    p.add_argument("--remap", metavar="FLEET", help="publish under flexmlfd/FLEET/ instead of the recorded prefix")
    p.add_argument("--wait", type=float, default=2.0, help="wait up to this long for subscribers before starting (s)")
    p.add_argument("--gui", action="store_true", help="show the replay in the teacher's web page (watch only)")
    p.add_argument("--port", type=int, default=8080, help="with --gui: the page's port (0: any free port)")
    _selection(p, replay=True)
    zconfig.add_arguments(p)
    lg.set_defaults(func=main)


def _selection(p, replay: bool = False) -> None:
    p.add_argument(
        "--topics",
        nargs="+",
        metavar="GLOB|KEYEXPR",
        help="only these topics: globs (robot*/pose) or Zenoh key expressions (flexmlfd/*/lci/**)",
    )
    p.add_argument("--start", type=float, help="seconds from the first message")
    p.add_argument("--end", type=float, help="seconds from the first message")
    if replay:  # the same two clocks; replay also paces by the one chosen
        p.add_argument(
            "--clock",
            choices=["wall", "sim", "log", "publish"],
            default="wall",
            help="pace the replay and read --start/--end by the recorder's receipt time (wall, = log) "
            "or by the messages' simulated time (sim, = publish)",
        )
        return
    p.add_argument(
        "--clock",
        choices=["log", "publish", "wall", "sim"],
        default="log",
        help="--start/--end in receipt time (log, = wall) or simulated time (publish, = sim)",
    )


@log_errors
def main(args) -> int:
    from fleet.logs.info import format_info, info
    from fleet.logs.reader import as_json, read_mcap, select, session_summary

    if args.log_cmd == "info":
        infos = [info(read_mcap(f)) for f in args.files]
        print(
            json.dumps(infos if len(infos) > 1 else infos[0], indent=1)
            if args.json
            else "\n\n".join(format_info(i) for i in infos)
        )
    elif args.log_cmd == "cat":
        for m in select(read_mcap(args.file), args.topics, args.start, args.end, args.clock):
            sys.stdout.write(json.dumps(as_json(m)) + "\n")
    elif args.log_cmd == "summary":
        print(json.dumps(session_summary(read_mcap(args.file)), indent=1))
    else:
        replay_log(args)
    return 0


def replay_log(args) -> None:
    from fleet.logs.reader import read_mcap, select
    from fleet.logs.replay import remapped, replay, target_fleet

    c = read_mcap(args.file)
    if c.truncated:
        log.warning("%s is truncated (%s): replaying the %d messages recovered", args.file, c.error, len(c.messages))
    plan = remapped(select(c, args.topics, args.start, args.end, args.clock), target_fleet(args.remap))
    settings = zconfig.from_args(args)
    gui = _replay_gui(c, args, settings) if args.gui else None
    if gui is None:
        warn_alone(settings, "replay")
    try:
        n = replay(
            plan,
            settings,
            rate=args.rate,
            loop=args.loop,
            wait_s=args.wait,
            clock={"log": "wall", "publish": "sim"}.get(args.clock, args.clock),
        )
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


def _replay_gui(c, args, settings):
    """Serve the teacher's page for the replayed fleet: a GUI process that listens on a free loopback
    port the replay connects to. It shows, never commands (there are no LCIs to answer)."""
    import subprocess
    import tempfile
    import time

    from fleet.bus.zconfig import free_port
    from fleet.gui.server import bind
    from fleet.launch.processes import die_with_parent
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
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fleet.cli",
            "gui",
            str(tmp / "config.json"),
            "--out",
            str(tmp),
            "--fleet",
            fleet,
            "--port",
            str(args.port),
            "--stay",
            "--replay",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{zport}",
        ],
        preexec_fn=die_with_parent,
    )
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
