"""The role processes, one command each, as ``flexmlfd run`` and the compose file start them:

flexmlfd robot CONFIG --id robot1          # its PyBullet world, sensing and primitives (sim/robot_node.py)
flexmlfd lci CONFIG --id robot1 --out runs/a   # its Learning Control Interface (lci/node.py)
flexmlfd policy-service CONFIG             # the fleet's policies (policy_service/node.py)
flexmlfd teacher CONFIG --id sim --out runs/a  # the simulated teacher (fleet/teacher/process.py)
flexmlfd clock CONFIG --out runs/a         # the clock and episode manager (fleet/lockstep/clock.py)
flexmlfd gui CONFIG --out runs/a --port 8080   # the teacher's web page (fleet/gui/server.py)
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from fleet.bus import zconfig
from fleet.cli.common import role_parser
from fleet.config import ConfigError, load_config, parse_sets
from fleet.topology import MAIN_ID


def register(sub) -> None:
    for name, help_, needs_id in (
        ("robot", "one robot: its PyBullet world, sensing and primitives", True),
        ("lci", "one robot's Learning Control Interface", True),
        ("policy-service", "the fleet's policies", False),
        ("teacher", "the simulated teacher (Algorithm 1)", True),
    ):
        role_parser(sub, name, help_, needs_id).set_defaults(func=main, bounded_exit=True)
    ck = role_parser(sub, "clock", "the clock and episode manager", False)
    ck.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="ROLE/ID",
        help="another peer to wait for before tick 0, e.g. recorder/main (repeatable)",
    )
    ck.add_argument(
        "--rejoin",
        nargs="?",
        const="always",
        default="never",
        choices=("never", "always", "unfinished"),
        help="--rejoin (always): a restart, go on from OUT/events.jsonl and OUT/clock.jsonl instead of "
        "starting the session; --rejoin unfinished (compose's): go on only with a session this "
        "clock did not finish there, else keep a finished one's records in OUT/earlier/<n>/ and "
        "start a new one",
    )
    ck.add_argument(
        "--summary",
        action="store_true",
        help="write OUT/summary.json (and print its table) when the session ends, as `flexmlfd run` does "
        "(compose's: no launcher there to write it)",
    )
    ck.set_defaults(func=main, bounded_exit=True)
    g = role_parser(sub, "gui", "the teacher's web page (one more Zenoh node, no learning state)", False)
    g.add_argument("--id", default=MAIN_ID, help=f"the page's liveliness id (default {MAIN_ID})")
    g.add_argument("--host", help="the page's bind address (default gui.host)")
    g.add_argument("--port", type=int, help="the page's port (default gui.port; 0: any free port)")
    g.add_argument("--stay", action="store_true", help="keep serving after the run's clock stops")
    g.add_argument(
        "--as-teacher",
        action="store_true",
        help="the page of one person of a team (teacher.team / teacher.count): this process is teacher/<--id>",
    )
    g.add_argument(
        "--password-file",
        help="the page's password (HTTP Basic); needed when --host is not loopback (or FLEXMLFD_GUI_PASSWORD)",
    )
    g.add_argument("--fleet", help="watch this fleet name instead of the config's (e.g. a remapped replay)")
    g.add_argument(
        "--replay",
        action="store_true",
        help="watch a replayed log (`log replay --gui`): robots show as replay, commands are refused",
    )
    g.set_defaults(func=main, bounded_exit=True)


def main(args) -> int:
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
        from fleet.teacher.process import main as m

        return m(cfg, args.id, settings, args.out)
    if args.cmd == "clock":
        from fleet.lockstep.clock import main as m

        bad = [w for w in args.wait_for if "/" not in w or not all(w.partition("/")[::2])]
        if bad:
            raise ConfigError(f"--wait-for {bad[0]!r}: expected ROLE/ID, e.g. recorder/main")
        t0 = time.monotonic()
        status = m(cfg, settings, args.out, args.wait_for, rejoin=args.rejoin)
        if args.summary and status == 0 and (Path(args.out) / "episodes.json").exists():
            from fleet.launch.summary import table, write_summary

            print(table(write_summary(cfg, Path(args.out), time.monotonic() - t0)), file=sys.stderr)
        return status
    from fleet.gui.server import main as m

    return m(
        cfg,
        settings,
        args.out,
        args.host,
        args.port,
        args.id,
        exit_on_stop=not args.stay,
        password_file=args.password_file,
        replay=args.replay,
        as_teacher=args.as_teacher,
    )
