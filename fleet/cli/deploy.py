"""The ``router``, ``credentials`` and ``compose`` commands: a fleet on several hosts behind a Zenoh router."""

from __future__ import annotations

import sys

from fleet.config import ConfigError, load_config


def _fleet_args(p) -> None:
    p.add_argument("config", help="the task config: a shipped one by name or a file (the compose file carries it)")
    p.add_argument(
        "--robots",
        type=int,
        default=None,
        help="robots.count (default: the config's robots; not for a fleet listed robot by robot)",
    )
    p.add_argument(
        "--teacher",
        choices=["simulated", "human"],
        default="simulated",
        help="human: the GUI instead of the simulated teacher, on host port 8080, wall clock",
    )
    p.add_argument("--policy", choices=["individual", "common"], help="policy.mode (default: the config's)")
    p.add_argument("--seed", type=int, help="fleet.seed (default: the config's)")
    p.add_argument(
        "--no-record",
        dest="record",
        action="store_false",
        help="leave out the session recorder (default: it writes OUT/session.mcap on the runs volume)",
    )
    p.add_argument(
        "--secrets", default="./secrets", help="the folder `credentials` wrote (as the compose file names it)"
    )
    p.add_argument(
        "--external-robot",
        action="append",
        default=[],
        metavar="ID",
        help="a robot run by a program outside flexmlfd (robots.external, docs/robot-contract.md): no service "
        "for it; it joins with <secrets>/ID.json5 (repeatable)",
    )


def register(sub) -> None:
    r = sub.add_parser("router", help="the fleet's Zenoh router (authentication and ACL from ZENOH_CONFIG)")
    r.add_argument("--users", help="usrpwd dictionary file (user:password per line)")
    r.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="an endpoint the router listens on (repeatable; default: what ZENOH_CONFIG says, else Zenoh's)",
    )
    c = sub.add_parser("credentials", help="a Zenoh user per service, the router's ACL, per-service ZENOH_CONFIG files")
    _fleet_args(c)
    c.add_argument("--out", required=True, help="folder for users.txt, router.json5, <service>.json5")
    c.add_argument("--endpoint", default=None, help="the router endpoint clients connect to (default tcp/router:7447)")
    c.add_argument(
        "--tls",
        action="store_true",
        help="mutual TLS between the router and every client: a fresh CA, a router certificate for the "
        "endpoint's host and a client certificate per service; the router refuses a client without one "
        "(needs openssl)",
    )
    g = sub.add_parser(
        "compose", help="print a docker compose file for a fleet behind a Zenoh router (needs Docker Compose v2)"
    )
    _fleet_args(g)
    g.add_argument(
        "--router",
        metavar="ENDPOINT",
        help="the fleet's router runs elsewhere, at this endpoint "
        "(tcp/HOST:7447): no router service; the services' credentials must name it "
        "(`credentials --endpoint`)",
    )
    g.add_argument(
        "--only",
        metavar="SERVICES",
        help="comma-separated services this host runs, e.g. robot3,lci-robot3 (default: all; `router` is one of them)",
    )
    for p in (r, c, g):
        p.set_defaults(func=run)


def fleet_of(args):
    from fleet.deploy.compose import Fleet, overrides
    from fleet.validate import validate

    only = getattr(args, "only", None)
    f = Fleet(
        config=args.config,  # as named (the header); the file carries the config's text
        robots=args.robots,
        teacher=args.teacher,
        policy=args.policy,
        seed=args.seed,
        secrets_dir=args.secrets.rstrip("/") or ".",
        router=getattr(args, "router", None),
        only=None if only is None else tuple(n.strip() for n in only.split(",") if n.strip()),
        external=tuple(args.external_robot),
    )
    cfg = load_config(args.config, overrides(f))
    validate(cfg, args.config)
    return f, cfg


def run(args) -> int:
    from fleet.deploy.compose import (
        ROUTER_ENDPOINT,
        ComposeError,
        compose_file,
        credentials,
        dump,
        endpoint_problem,
        write_credentials,
    )
    from fleet.deploy.router import RouterError
    from fleet.deploy.tls import TlsError

    try:
        if args.cmd == "router":
            from fleet.deploy.router import main

            return main(None, args.users, args.zenoh_listen)
        f, cfg = fleet_of(args)
        if args.cmd == "compose":
            doc = compose_file(cfg, f, record=args.record)
            if f.router:
                for name in doc["services"]:
                    why = endpoint_problem(f.secrets_dir, name, f.router)
                    if why:
                        raise ComposeError(f"--router {f.router}: {why}")
            sys.stdout.write(dump(doc, f))
            why = installed_compose_problem()
            if why:
                print(f"flexmlfd compose: warning: {why}", file=sys.stderr)
            return 0
        files = credentials(cfg, f, endpoint=args.endpoint or ROUTER_ENDPOINT, record=args.record, tls=args.tls)
        for p in write_credentials(files, args.out):
            print(p, file=sys.stderr)
        return 0
    except (ComposeError, RouterError, TlsError) as exc:
        print(f"flexmlfd {args.cmd}: {exc}", file=sys.stderr)
        return 2
    except ConfigError:
        raise


def installed_compose_problem() -> str | None:
    """If this machine has Docker: why its Compose cannot run the generated file (Compose v1), or None.
    No Docker here: nothing to say (the file may be for another host)."""
    import shutil
    import subprocess

    from fleet.deploy.compose import compose_version_problem

    for argv in (["docker", "compose", "version"], ["docker-compose", "--version"]):
        if shutil.which(argv[0]) is None:
            continue
        try:
            r = subprocess.run(argv, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if r.returncode == 0:
            return compose_version_problem(r.stdout)
    return None
