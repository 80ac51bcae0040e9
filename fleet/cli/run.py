"""``flexmlfd run CONFIG``: train a fleet, every component its own process (fleet/launch/launcher.py)."""

from __future__ import annotations

import json
import os
import sys

from fleet.cli.common import add_config, add_set
from fleet.config import parse_sets


def register(sub) -> None:
    r = sub.add_parser("run", help="train a fleet: every component its own process")
    add_config(r)
    r.add_argument("--robots", type=int, help="fleet size (robots.count; default: the config's)")
    r.add_argument(
        "--policy",
        choices=["individual", "common"],
        help="one policy per robot, or one for all (policy.mode; default: the config's)",
    )
    r.add_argument("--seed", type=int, help="world and teacher seed (fleet.seed; default: the config's)")
    r.add_argument(
        "--teacher",
        choices=["simulated", "human"],
        help="human: a person teaches from the web GUI; the clock runs in wall time",
    )
    r.add_argument(
        "--teachers",
        type=int,
        metavar="M",
        help="M teachers share the fleet, each its own process (teacher.count; with --teacher human: M "
        "people, each at a page of their own on gui.port, gui.port+1, ...)",
    )
    r.add_argument(
        "--allocation",
        help="who of the teachers serves which request or robot: shared (one queue, f(D)), partition (robots "
        "dealt among the teachers), priority (a wrong autonomous action first, then lowest confidence, largest "
        "d_NN, longest wait) or a dotted path (teacher.allocation)",
    )
    r.add_argument("--gui", action="store_true", help="serve the teacher's web page (always on with --teacher human)")
    r.add_argument("--host", help="the page's bind address (default gui.host, 127.0.0.1)")
    r.add_argument("--port", type=int, help="the page's port (default gui.port, 8080; 0: any free port)")
    r.add_argument(
        "--clock",
        choices=["lockstep", "sim", "wall"],
        help="clock.mode: lockstep (= sim: simulated time, as fast as the fleet, deterministic) or wall "
        "(real time x --speed; a person can watch); sim and wall as in `log cat/replay --clock`",
    )
    r.add_argument("--speed", type=float, help="wall clock: simulated seconds per wall second (clock.speed)")
    r.add_argument("--selection", help="f(D): fifo, random, round_robin, lowest_confidence, longest_wait, settle_most")
    r.add_argument("--out", default="runs/latest", help="the run's folder (default runs/latest)")
    r.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")
    r.add_argument("--resume", action="store_true", help="go on from the demonstration logs already in --out")
    r.add_argument("--record", metavar="FILE", help="also record the whole session to this MCAP file")
    r.add_argument(
        "--external-robot",
        action="append",
        default=[],
        metavar="ID",
        help="robot ID is run by a program outside flexmlfd (docs/robot-contract.md): no robot process is "
        "started for it; OUT/external-ID.json says what it needs (repeatable; robots.external)",
    )
    r.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no status line (default: one on stderr, refreshed in place on a terminal, else a plain line every 10 s)",
    )
    add_set(r, "policy.classifier=policy_service.classifiers.CoupledSVC")
    r.set_defaults(func=main, own_signals=True)


def main(args) -> int:
    from fleet.launch.launcher import Interrupted, overrides_from, run

    extra = parse_sets(args.set)
    if args.selection:
        extra["teacher.selection"] = args.selection
    clock = {"sim": "lockstep"}.get(args.clock, args.clock)
    if args.external_robot:
        extra["robots.external"] = list(args.external_robot)
    for key, val in (
        ("teacher.count", args.teachers),
        ("teacher.allocation", args.allocation),
        ("gui.host", args.host),
        ("gui.port", args.port),
        ("clock.speed", args.speed),
        ("clock.mode", clock),
    ):
        if val is not None:
            extra[key] = val
    try:
        s = run(
            args.config,
            args.out,
            overrides_from(args.robots, args.policy, args.seed, args.teacher, extra),
            resume=args.resume,
            gui=args.gui,
            record=args.record,
            progress=not args.quiet,
        )
    except Interrupted as stopped:  # SIGINT / SIGTERM: the session so far, and say so in the status
        if stopped.summary is not None:
            _print(stopped.summary, args)
        print(f"flexmlfd: interrupted by {stopped}; exit status {stopped.exit_status}", file=sys.stderr)
        return stopped.exit_status
    _print(s, args)
    return 0 if s["learned"] else 1


def _print(summary: dict, args) -> None:
    from fleet.launch.summary import table

    print(json.dumps(summary, indent=1) if args.json else table(summary))
    print(f"summary: {os.path.join(args.out, 'summary.json')}", file=sys.stderr)
