"""Builds every Zenoh session config of the project (one place, as in zenoh-python's examples/common).

Default: peer mode, listen on an ephemeral loopback port, multicast scouting off, gossip on, so
peers that connect to one rendezvous endpoint find each other and form a mesh. A ``ZENOH_CONFIG``
file (JSON5, Zenoh's own format) is the base when set; explicit settings are applied over it.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass, field

import zenoh

ENV = "ZENOH_CONFIG"


@dataclass
class ZenohSettings:
    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    multicast: bool = False
    config_file: str | None = None  # defaults to $ZENOH_CONFIG
    extra: dict = field(default_factory=dict)  # raw json5 paths -> values, e.g. {"transport/auth/...": ...}

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode {self.mode!r}: choose peer, client or router")
        for ep in [*self.connect, *self.listen]:
            if "/" not in ep:
                raise ValueError(f"zenoh endpoint {ep!r}: expected <proto>/<address>, e.g. tcp/127.0.0.1:7447")

    def to_args(self) -> list[str]:
        """Command-line flags that rebuild these settings in a child process."""
        args = ["--zenoh-mode", self.mode]
        for ep in self.connect:
            args += ["--zenoh-connect", ep]
        for ep in self.listen:
            args += ["--zenoh-listen", ep]
        if self.multicast:
            args.append("--zenoh-multicast")
        return args


def build_config(s: ZenohSettings) -> zenoh.Config:
    path = s.config_file or os.environ.get(ENV)
    if path:
        try:
            conf = zenoh.Config.from_file(path)
        except Exception as exc:  # zenoh raises its own ZError
            raise ValueError(f"{ENV}={path!r}: cannot load Zenoh config: {exc}") from exc
        explicit = bool(s.connect) or s.listen != ["tcp/127.0.0.1:0"]
    else:
        conf = zenoh.Config()
        explicit = True
    conf.insert_json5("mode", json.dumps(s.mode))
    if explicit or not path:
        conf.insert_json5("connect/endpoints", json.dumps(list(s.connect)))
        # a client listens on nothing: all its traffic goes through the router it connects to
        conf.insert_json5("listen/endpoints", json.dumps([] if s.mode == "client" else list(s.listen)))
    if not path:
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(s.multicast)))
    for k, v in s.extra.items():
        conf.insert_json5(k, json.dumps(v))
    return conf


# `flexmlfd run` with zenoh.mode = "auto" (the default): below this many processes every child is a peer
# (a full mesh on loopback: one hop per message); from it on, every child is a client of the launcher,
# which is then their router (links grow with the processes, not with their square). Picked by
# measurement: docs/results/bench.md, "Where 60 robots stall".
CLIENTS_FROM = 40


def fleet_mode(mode: str, processes: int) -> str:
    """The Zenoh mode of `flexmlfd run`'s children for ``processes`` of them: ``mode`` itself unless
    "auto", which is "peer" below ``CLIENTS_FROM`` processes and "client" from it on."""
    if mode != "auto":
        return mode
    return "client" if processes >= CLIENTS_FROM else "peer"


def rendezvous_mode(child_mode: str) -> str:
    """The launcher's own session's mode: a router for client children, else a peer of the mesh."""
    return "router" if child_mode == "client" else "peer"


def free_port(host: str = "127.0.0.1") -> int:
    """An unused TCP port on ``host`` (for the run's rendezvous endpoint)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def add_arguments(parser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--zenoh-mode",
        default="peer",
        choices=["peer", "client", "router"],
        help="peer (default: a mesh on loopback) or client (of a router, e.g. under compose)",
    )
    g.add_argument(
        "--zenoh-connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="an endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="an endpoint to listen on (default tcp/127.0.0.1:0: a free loopback port; repeatable)",
    )
    g.add_argument("--zenoh-multicast", action="store_true", help="enable multicast scouting (off by default)")


def from_args(args) -> ZenohSettings:
    return ZenohSettings(
        mode=args.zenoh_mode,
        connect=list(args.zenoh_connect),
        listen=list(args.zenoh_listen) or ["tcp/127.0.0.1:0"],
        multicast=bool(args.zenoh_multicast),
    )


class Stopped(SystemExit):
    """SIGTERM/SIGINT while the session was still waiting for its router: a clean exit (status 0)."""


def zenoh_reason(exc: Exception) -> str:
    """A Zenoh error's message without the Rust source location zenoh appends (" at /root/.cargo/...")."""
    return str(exc).split(" at /")[0].rstrip()


def open_session(conf: zenoh.Config, health: bool = True) -> zenoh.Session:
    """``zenoh.open`` that a SIGTERM or SIGINT can interrupt; with ``health`` the session keeps the
    container's health file fresh while it is linked (``fleet.bus.health``: only with its variable set)."""
    from fleet.bus import health as _health

    session = _open(conf)
    if health:
        _health.start(session, router=json.loads(conf.get_json("mode") or "null") == "router")
    return session


def _open(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open`` that a SIGTERM or SIGINT can interrupt. A client whose config says to wait for
    its router (``connect/timeout_ms: -1``) blocks in ``zenoh.open`` until the router is there; that
    wait runs on a helper thread so the process still stops cleanly if told to meanwhile."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return zenoh.open(conf)
    result: dict = {}

    def target() -> None:
        try:
            result["session"] = zenoh.open(conf)
        except BaseException as exc:  # reported in the caller's thread
            result["error"] = exc

    def stopped(signum, _frame):
        raise Stopped(0)

    old = {s: signal.signal(s, stopped) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        t = threading.Thread(target=target, name="zenoh-open", daemon=True)
        t.start()
        while t.is_alive():
            t.join(0.2)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if "error" in result:
        exc = result["error"]
        if isinstance(exc, zenoh.ZError):  # e.g. no router at the endpoint: said in one line, not a traceback
            raise RuntimeError(f"the Zenoh session did not open: {zenoh_reason(exc)}") from None
        raise exc
    return result["session"]
