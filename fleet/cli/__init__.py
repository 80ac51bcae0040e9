"""The ``flexmlfd`` command: one module per command (or group of role commands), each registering
its parser and the function that runs it.

    flexmlfd run beacon_homing --robots 7 --policy individual --seed 1 --out runs/a   # fleet/cli/run.py
    flexmlfd robot|lci|policy-service|teacher|clock|gui CONFIG ...  # one role process (fleet/cli/roles.py)
    flexmlfd alive CONFIG ROLE/ID                                   # a healthcheck (fleet/cli/alive.py)
    flexmlfd record|log|policy|evaluate ...      # the logs (fleet/cli/record.py, log.py, policy.py, evaluate.py)
    flexmlfd experiment scalability --robots 1,3,5,7 --seeds 3 --out exp/scal   # fleet/cli/experiment.py
    flexmlfd router|credentials|compose ...                        # deployment (fleet/cli/deploy.py)
    flexmlfd domains | new-domain NAME --out DIR                   # plug-ins (fleet/cli/domains.py)
    flexmlfd schemas --out DIR                    # the wire messages' JSON Schemas (fleet/cli/schemas.py)
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from fleet.cli import alive, common, deploy, domains, evaluate, experiment, log, policy, record, roles, run, schemas
from fleet.config import ConfigError
from fleet.domains import CONTRACT_EXIT, ContractError

COMMANDS = (run, roles, alive, record, log, policy, evaluate, experiment, deploy, schemas, domains)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="flexmlfd", description="One person teaches a fleet of robots by demonstration.")
    ap.add_argument("--version", action="version", version=f"%(prog)s {common.version()}")
    ap.add_argument(
        "--log-level",
        default=os.environ.get("FLEXMLFD_LOG", "info"),
        type=str.lower,
        choices=common.LEVELS,
        help="debug, info, warning or error (default: $FLEXMLFD_LOG or info)",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    for module in COMMANDS:
        module.register(sub)
    return ap


def _stop_early(signum, _frame):
    raise SystemExit(0)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    common.setup_logging(args.log_level)
    if not getattr(args, "own_signals", False):
        # a role told to stop while it still imports or waits for its router exits cleanly (status 0);
        # once up, each role's own handler takes over (fleet.bus.node.Node.stop_on_signals)
        signal.signal(signal.SIGTERM, _stop_early)
    role_process = getattr(args, "bounded_exit", False) and argv is None  # a role process, not a call from Python
    try:
        rc = args.func(args)
    except SystemExit as exc:  # told to stop early (_stop_early): still no interpreter finalization
        if not role_process:
            raise
        if exc.code is not None and not isinstance(exc.code, int):
            print(exc.code, file=sys.stderr)  # sys.exit("why"): said, and status 1, as Python does
        rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except ConfigError as exc:
        print(f"flexmlfd: bad config:\n{exc}", file=sys.stderr)
        rc = 2
    except ContractError as exc:  # before RuntimeError: a restart would not change it (the supervisor knows)
        print(f"flexmlfd: {exc}", file=sys.stderr)
        rc = CONTRACT_EXIT
    except (RuntimeError, OSError) as exc:
        print(f"flexmlfd: {exc}", file=sys.stderr)
        rc = 3
    if role_process:
        common.bounded_exit(rc or 0)  # does not return
    return rc
