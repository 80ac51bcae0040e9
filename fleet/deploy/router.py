"""``flexmlfd router``: the fleet's Zenoh router, a zenoh-python session in router mode.

Authentication (``transport/auth/usrpwd``) and access control (``access_control``) live in Zenoh's
Rust core and are configured by the JSON5 config, so this process enforces them exactly as the
``zenohd`` binary would (tests/fleet/test_compose_acl.py checks it does). Its config comes from
``ZENOH_CONFIG`` (``flexmlfd credentials`` writes one with the fleet's ACL); ``--users`` names the
usrpwd dictionary (``user:password`` per line). It runs until SIGTERM/SIGINT.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
from pathlib import Path

import zenoh

from fleet.bus.zconfig import ENV, open_session

log = logging.getLogger(__name__)


class RouterError(ValueError):
    pass


def read_users(path: str | Path) -> dict[str, str]:
    """Parse a usrpwd dictionary file; a bad line is an error naming the file and the line."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise RouterError(f"usrpwd dictionary {str(p)!r}: {exc.strerror or exc}") from None
    users: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        user, sep, pw = line.partition(":")
        if not sep or not user or not pw or user != user.strip():
            raise RouterError(f"usrpwd dictionary {str(p)!r} line {n}: expected 'user:password', got {line!r}")
        if user in users:
            raise RouterError(f"usrpwd dictionary {str(p)!r} line {n}: user {user!r} listed twice")
        users[user] = pw
    if not users:
        raise RouterError(f"usrpwd dictionary {str(p)!r}: no users")
    return users


def load_router_config(config_file: str | None, users: str | None, listen: list[str]) -> tuple[zenoh.Config, dict]:
    """The router's zenoh.Config and a plain description of it (for the log and for checks)."""
    path = config_file or os.environ.get(ENV)
    acl: dict = {}
    if path:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise RouterError(f"{ENV}={path!r}: {exc.strerror or exc}") from None
        try:
            conf = zenoh.Config.from_json5(text)
        except Exception as exc:  # zenoh's ZError
            raise RouterError(f"{ENV}={path!r}: not a valid Zenoh config: {exc}") from None
        try:  # the ACL block, to check its subjects against the dictionary (JSON is valid JSON5)
            acl = json.loads(text).get("access_control", {}) or {}
        except json.JSONDecodeError:
            acl = {}
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("mode", '"router"')
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    known: dict[str, str] = {}
    if users:
        known = read_users(users)
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(Path(users).resolve())))
    if acl.get("enabled"):
        names = {u for s in acl.get("subjects", []) for u in s.get("usernames", [])}
        if users and names - set(known):
            raise RouterError(
                f"{ENV}={path!r}: access_control names users {sorted(names - set(known))} "
                f"that the usrpwd dictionary {users!r} does not have"
            )
    return conf, {"config": path, "users": sorted(known), "acl": bool(acl.get("enabled"))}


def main(config_file: str | None = None, users: str | None = None, listen: list[str] | None = None) -> int:
    conf, info = load_router_config(config_file, users, list(listen or []))
    if os.environ.get("RUST_LOG"):  # Zenoh's own log, e.g. its ACL denials (see docs/ARCHITECTURE.md)
        zenoh.init_log_from_env_or("warn")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(conf)
    try:
        log.info(
            "router %s up: config %s, %d users, access control %s",
            session.info.zid(),
            info["config"],
            len(info["users"]),
            "on" if info["acl"] else "OFF",
        )
        print(f"router {session.info.zid()} listening", flush=True)
        while not stop.wait(1.0):
            pass
        log.info("router: stopping")
    finally:
        session.close()
    return 0
