"""A container's health, told by the process itself: with ``FLEXMLFD_HEALTH_FILE`` in its environment
(the generated compose file sets it) a process touches that file every second while its Zenoh session
has a link to a router or a peer (a router: while it runs), so while its liveliness token is in the
fleet (a client declares it to the router on every (re)connection). ``fleet.bus.zconfig.open_session``
starts it for every session a role opens.

The compose healthcheck only compares the file's age with the clock (``fleet.deploy.compose.healthcheck``):
a shell, no Python and no Zenoh session per check, so it can run every 2 s from the first seconds of a
session without taking the session's CPU (docs/ARCHITECTURE.md, "Under compose"). A link that goes, a
process that dies or hangs in Zenoh: the file is no longer touched and the container turns unhealthy.
"""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path

log = logging.getLogger(__name__)
ENV = "FLEXMLFD_HEALTH_FILE"
EVERY_S = 1.0


def linked(session) -> bool:
    """The session has a link to a router or a peer (its token is known beyond this process)."""
    info = session.info
    return bool(list(info.routers_zid()) or list(info.peers_zid()))


def start(session, router: bool = False, path: str | None = None) -> threading.Thread | None:
    """Touch ``path`` (default ``$FLEXMLFD_HEALTH_FILE``; neither: do nothing) every ``EVERY_S`` while
    the session is open and ``linked`` (a ``router``: while it is open); the thread ends with the session."""
    path = path if path is not None else os.environ.get(ENV)
    if not path:
        return None
    p = Path(path)

    def beat() -> None:
        warned = False
        while not session.is_closed():
            try:
                if router or linked(session):
                    p.touch()
            except Exception as exc:  # a session closing meanwhile, a read-only folder: say why once
                if not warned and not session.is_closed():
                    log.warning("health file %s: %s", p, exc)
                    warned = True
            threading.Event().wait(EVERY_S)

    t = threading.Thread(target=beat, name="health", daemon=True)
    t.start()
    return t
