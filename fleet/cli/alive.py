"""``flexmlfd alive CONFIG ROLE/ID``: exit 0 if that process's liveliness token is up (a healthcheck)."""

from __future__ import annotations

import time

from fleet.bus import zconfig
from fleet.cli.common import add_config, add_set
from fleet.config import ConfigError, load_config, parse_sets


def register(sub) -> None:
    al = sub.add_parser("alive", help="exit 0 if a process's liveliness token is up, else 1 (a healthcheck)")
    add_config(al)
    al.add_argument("who", metavar="ROLE/ID", help="e.g. robot/robot1, policy/service, clock/main")
    al.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the answer")
    add_set(al)
    zconfig.add_arguments(al)
    al.set_defaults(func=main)


def main(args) -> int:
    """Asked with a session of its own that declares no token (so it is no second copy of the process
    it checks)."""
    from fleet.bus.keys import Keys

    role, _, ident = args.who.partition("/")
    if not role or not ident:
        raise ConfigError(f"alive {args.who!r}: expected ROLE/ID, e.g. robot/robot1")
    cfg = load_config(args.config, parse_sets(args.set) or None)
    session = zconfig.open_session(zconfig.build_config(zconfig.from_args(args)), health=False)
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
