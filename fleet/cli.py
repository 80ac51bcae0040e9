"""The ``flexmlfd`` command.

    flexmlfd run configs/beacon_homing.toml --robots 7 --policy individual --seed 1 --out runs/a
    flexmlfd robot CONFIG --id robot1          # one role of a fleet, as `run` starts it
    flexmlfd lci CONFIG --id robot1 --out runs/a
    flexmlfd policy-service CONFIG
    flexmlfd teacher CONFIG --id sim --out runs/a
    flexmlfd clock CONFIG --out runs/a
    flexmlfd gui CONFIG --out runs/a --port 8080  # the teacher's web page
    flexmlfd experiment scalability --robots 1,3,5,7 --seeds 3 --out exp/scal   # see fleet/cli_experiment.py
    flexmlfd router                            # the Zenoh router (ZENOH_CONFIG, --users)
    flexmlfd credentials CONFIG --robots 7 --out secrets   # Zenoh users, ACL, per-service configs
    flexmlfd compose CONFIG --robots 7 > docker-compose.7.yml
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys

from . import cli_logs
from .bus import zconfig
from .config import ConfigError, load_config


def _setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("flexmlfd")
    except PackageNotFoundError:
        return "(not installed)"


def _role_parser(sub, name: str, help_: str, needs_id: bool):
    p = sub.add_parser(name, help=help_)
    p.add_argument("config", help="the task's TOML file, e.g. configs/beacon_homing.toml")
    if needs_id:
        p.add_argument("--id", required=True, help="which robot (robot1, ...) or which one of the role (sim, main)")
    p.add_argument("--out", default=".")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value (dotted key, JSON or plain string value), e.g. robots.count=7")
    zconfig.add_arguments(p)
    return p


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="flexmlfd", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    ap.add_argument("--log-level", default=os.environ.get("FLEXMLFD_LOG", "info"),
                    help="debug, info, warning or error (default: $FLEXMLFD_LOG or info)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train a fleet: every component its own process")
    r.add_argument("config", help="the task's TOML file, e.g. configs/beacon_homing.toml")
    r.add_argument("--robots", type=int, help="fleet size (robots.count; default: the config's)")
    r.add_argument("--policy", choices=["individual", "common"],
                   help="one policy per robot, or one for all (policy.mode; default: the config's)")
    r.add_argument("--seed", type=int, help="world and teacher seed (fleet.seed; default: the config's)")
    r.add_argument("--teacher", choices=["simulated", "human"],
                   help="human: a person teaches from the web GUI; the clock runs in wall time")
    r.add_argument("--gui", action="store_true", help="serve the teacher's web page (always on with --teacher human)")
    r.add_argument("--host", help="the page's bind address (default gui.host, 127.0.0.1)")
    r.add_argument("--port", type=int, help="the page's port (default gui.port, 8080; 0: any free port)")
    r.add_argument("--clock", choices=["lockstep", "wall"], help="clock.mode: lockstep (as fast as the fleet, "
                   "deterministic) or wall (real time x --speed; a person can watch)")
    r.add_argument("--speed", type=float, help="wall clock: simulated seconds per wall second (clock.speed)")
    r.add_argument("--selection", help="f(D): fifo, random, round_robin, lowest_confidence, longest_wait, settle_most")
    r.add_argument("--out", default="runs/latest")
    r.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")
    r.add_argument("--resume", action="store_true", help="go on from the demonstration logs already in --out")
    r.add_argument("--record", metavar="FILE", help="also record the whole session to this MCAP file")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value (dotted key, JSON or plain string value), e.g. "
                        "policy.classifier=policy_service.classifiers.CoupledSVC")
    _role_parser(sub, "robot", "one robot: its PyBullet world, sensing and primitives", True)
    _role_parser(sub, "lci", "one robot's Learning Control Interface", True)
    _role_parser(sub, "policy-service", "the fleet's policies", False)
    _role_parser(sub, "teacher", "the simulated teacher (Algorithm 1)", True)
    ck = _role_parser(sub, "clock", "the clock and episode manager", False)
    ck.add_argument("--wait-for", action="append", default=[], metavar="ROLE/ID",
                    help="another peer to wait for before tick 0, e.g. recorder/main (repeatable)")
    ck.add_argument("--rejoin", action="store_true",
                    help="a restart: go on from OUT/events.jsonl and OUT/clock.jsonl instead of starting the session")
    g = _role_parser(sub, "gui", "the teacher's web page (one more Zenoh node, no learning state)", False)
    g.add_argument("--id", default="main")
    g.add_argument("--host")
    g.add_argument("--port", type=int)
    g.add_argument("--stay", action="store_true", help="keep serving after the run's clock stops")
    g.add_argument("--password-file", help="the page's password (HTTP Basic); needed when --host is not loopback "
                                           "(or FLEXMLFD_GUI_PASSWORD)")
    g.add_argument("--fleet", help="watch this fleet name instead of the config's (e.g. a remapped replay)")
    g.add_argument("--replay", action="store_true",
                   help="watch a replayed log (`log replay --gui`): robots show as replay, commands are refused")
    al = sub.add_parser("alive", help="exit 0 if a process's liveliness token is up, else 1 (a healthcheck)")
    al.add_argument("config")
    al.add_argument("who", metavar="ROLE/ID", help="e.g. robot/robot1, policy/service, clock/main")
    al.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the answer")
    al.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    zconfig.add_arguments(al)
    cli_logs.register(sub)
    from . import cli_experiment
    cli_experiment.register(sub)
    from . import compose_cli
    compose_cli.add_parsers(sub)
    return ap


def _stop_early(signum, _frame):
    raise SystemExit(0)


def alive(args) -> int:
    """``flexmlfd alive CONFIG ROLE/ID``: whether that process's liveliness token is up, asked with a
    session of its own that declares no token (so it is no second copy of the process it checks)."""
    from .bus.keys import Keys

    role, _, ident = args.who.partition("/")
    if not role or not ident:
        raise ConfigError(f"alive {args.who!r}: expected ROLE/ID, e.g. robot/robot1")
    cfg = load_config(args.config, parse_sets(args.set) or None)
    import time

    session = zconfig.open_session(zconfig.build_config(zconfig.from_args(args)))
    try:
        key = Keys(cfg.fleet.name).alive(role, ident)
        deadline = time.monotonic() + args.timeout
        up = False
        while not up and time.monotonic() < deadline:  # a new session may not have its routes yet: ask again
            up = any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0))
            if not up:
                time.sleep(0.2)
    finally:
        session.close()
    print(f"{args.who}: {'up' if up else 'not up'}")
    return 0 if up else 1


def parse_sets(items: list[str]) -> dict:
    """--set KEY=VALUE pairs; the value is JSON if it parses (7, 0.5, true, "x"), else a plain string."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. robots.count=7")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _setup_logging(args.log_level)
    if args.cmd != "run":
        # a role told to stop while it still imports or waits for its router exits cleanly (status 0);
        # once up, each role's own handler takes over (fleet.bus.node.Node.stop_on_signals)
        signal.signal(signal.SIGTERM, _stop_early)
    try:
        if args.cmd == "experiment":
            from . import cli_experiment
            return cli_experiment.main(args)
        if args.cmd == "run":
            from .launcher import Interrupted, overrides_from, run, table

            extra = parse_sets(args.set)
            if args.selection:
                extra["teacher.selection"] = args.selection
            for key, val in (("gui.host", args.host), ("gui.port", args.port), ("clock.speed", args.speed),
                             ("clock.mode", args.clock)):
                if val is not None:
                    extra[key] = val
            try:
                s = run(args.config, args.out, overrides_from(args.robots, args.policy, args.seed, args.teacher,
                                                              extra), resume=args.resume, gui=args.gui,
                        record=args.record)
            except Interrupted as stopped:  # SIGINT / SIGTERM: the session so far, and say so in the status
                if stopped.summary is not None:
                    print(json.dumps(stopped.summary, indent=1) if args.json else table(stopped.summary))
                    print(f"summary: {os.path.join(args.out, 'summary.json')}", file=sys.stderr)
                print(f"flexmlfd: interrupted by {stopped}; exit status {stopped.exit_status}", file=sys.stderr)
                return stopped.exit_status
            print(json.dumps(s, indent=1) if args.json else table(s))
            print(f"summary: {os.path.join(args.out, 'summary.json')}", file=sys.stderr)
            return 0 if s["learned"] else 1
        if args.cmd in cli_logs.COMMANDS:
            return cli_logs.dispatch(args)
        if args.cmd == "alive":
            return alive(args)
        if args.cmd in ("router", "compose", "credentials"):
            from . import compose_cli
            return compose_cli.run(args)
        over = parse_sets(args.set)
        if getattr(args, "fleet", None):
            over["fleet.name"] = args.fleet
        cfg = load_config(args.config, over or None)
        os.makedirs(args.out, exist_ok=True)  # e.g. a fresh volume: whoever starts first makes it
        settings = zconfig.from_args(args)
        if args.cmd == "robot":
            from sim.robot_node import main as m
            return m(cfg, args.id, settings)
        if args.cmd == "lci":
            from lci.node import main as m
            return m(cfg, args.id, settings, args.out)
        if args.cmd == "policy-service":
            from policy_service.node import main as m
            return m(cfg, settings)
        if args.cmd == "teacher":
            from .teacher.simulated import main as m
            return m(cfg, args.id, settings, args.out)
        if args.cmd == "clock":
            from .clock import main as m
            bad = [w for w in args.wait_for if "/" not in w or not all(w.partition("/")[::2])]
            if bad:
                raise ConfigError(f"--wait-for {bad[0]!r}: expected ROLE/ID, e.g. recorder/main")
            return m(cfg, settings, args.out, args.wait_for, rejoin=args.rejoin)
        if args.cmd == "gui":
            from .gui.server import main as m
            return m(cfg, settings, args.out, args.host, args.port, args.id, exit_on_stop=not args.stay,
                     password_file=args.password_file, replay=args.replay)
    except ConfigError as exc:
        print(f"flexmlfd: bad config:\n{exc}", file=sys.stderr)
        return 2
    except (RuntimeError, OSError) as exc:
        print(f"flexmlfd: {exc}", file=sys.stderr)
        return 3
    return 1


if __name__ == "__main__":
    sys.exit(main())
