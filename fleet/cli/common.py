"""What the commands share: the config argument, ``--set``, the Zenoh options, logging, the version."""

from __future__ import annotations

import faulthandler
import logging
import os
import sys
import threading
import time

from fleet.bus import zconfig

LEVELS = ("debug", "info", "warning", "error")


def setup_logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _version

    try:
        return _version("flexmlfd")
    except PackageNotFoundError:
        return "(not installed)"


def add_config(p) -> None:
    p.add_argument(
        "config",
        help="the task config: a shipped one by name (beacon_homing, ball_sorting, playground, "
        "...) or a TOML/JSON file",
    )


def add_set(p, example: str = "robots.count=7") -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override a config value (dotted key, JSON or plain string value), e.g. {example}",
    )


def role_parser(sub, name: str, help_: str, needs_id: bool):
    """The arguments every role process takes (as ``flexmlfd run`` and the compose file start it)."""
    p = sub.add_parser(name, help=help_)
    add_config(p)
    if needs_id:
        p.add_argument("--id", required=True, help="which robot (robot1, ...) or which one of the role (sim, main)")
    p.add_argument("--out", default=".", help="the run's folder (logs, events, the page's address)")
    add_set(p)
    zconfig.add_arguments(p)
    return p


def log_errors(run):
    """A log command's errors as one line and exit status 2 (a bad file, a bad config); a closed pipe
    (`log cat ... | head`) is no error; Ctrl-C exits 130."""
    import functools

    @functools.wraps(run)
    def wrapped(args) -> int:
        from fleet.config import ConfigError
        from fleet.logs.reader import LogError

        try:
            return run(args)
        except (LogError, ConfigError) as exc:
            print(f"flexmlfd: {exc}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 0
        except KeyboardInterrupt:
            return 130

    return wrapped


def warn_alone(settings, what: str) -> None:
    """A peer with nothing to connect to and no scouting reaches only the peers that connect to it."""
    if settings.mode == "peer" and not settings.connect and not settings.multicast:
        logging.getLogger("fleet.cli").warning(
            "%s: no --zenoh-connect and multicast scouting off: only peers that connect to this process (it "
            "listens on %s) will be reached",
            what,
            settings.listen,
        )


EXIT_S = 8.0  # within the launcher's and compose's 15 s grace


def bounded_exit(rc: int, after_s: float = EXIT_S) -> None:
    """A role process ends here once its main has returned (its files and its Zenoh session closed): it
    waits at most ``after_s`` for its own threads that are not daemons, then leaves with ``os._exit(rc)``
    and so never enters the interpreter's finalization.

    Why: a recorder and a policy service each logged "closed" and then outlived the launcher's grace and
    were SIGKILLed (the recorder's file had no footer: stop 21's CI failure). A daemon-thread timer
    could not help there, because finalization stops daemon threads first; what is left in it is
    Zenoh's runtime, whose threads run Python callbacks and whose objects' drops wait for them, on an
    interpreter that no longer lets a thread take the GIL (the hang pyo3 + tokio libraries document).
    Nothing is lost by skipping it: the logs are flushed here and every file a role writes is closed by
    its main. A thread still running after ``after_s`` gets every thread's stack logged first; a C
    watchdog (faulthandler, no GIL needed) dumps the stacks and ends the process if even that stalls."""
    main = threading.main_thread()
    faulthandler.dump_traceback_later(after_s + 2.0, exit=True)
    deadline = time.monotonic() + after_s
    for t in threading.enumerate():
        if t is not main and not t.daemon:
            t.join(max(0.0, deadline - time.monotonic()))
    if any(t is not main and not t.daemon and t.is_alive() for t in threading.enumerate()):
        logging.getLogger("fleet.cli").error(
            "still running %.1f s after its main returned; every thread's stack follows, then it exits with status %d",
            after_s,
            rc,
        )
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    logging.shutdown()
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):
            pass
    os._exit(rc)
