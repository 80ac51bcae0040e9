"""Who may use the teacher's page (fleet/gui/server.py).

Only the page itself can send commands (``command_refusal``): a POST must say it is JSON, come from
the page's own origin when the browser names one, and carry the page token that this process made
at start and wrote into the page it serves; another site can make a browser POST but cannot read
the page, so it has no token. The WebSocket refuses another origin too (the fleet's state is not for
other sites to read). Bound to anything but loopback, the page asks for a password (HTTP Basic, any
user name) on every request and WebSocket: ``--password-file`` (``flexmlfd credentials`` writes
``gui-page.txt`` for a fleet with a GUI) or ``FLEXMLFD_GUI_PASSWORD``; without one it does not start.
"""

from __future__ import annotations

import base64
import binascii
import hmac
import ipaddress
import os
from pathlib import Path

from starlette.responses import Response

TOKEN_HEADER = "X-Flexmlfd-Token"
TOKEN_META = '<meta name="flexmlfd-token" content="{}">'


def foreign_origin(origin: str | None, scheme: str, host: str | None) -> bool:
    """An Origin header naming another site than the one the page is served from (absent: not a
    browser's cross-site request, which always names its origin)."""
    if origin is None:
        return False
    own = "https" if scheme in ("https", "wss") else "http"
    return origin != f"{own}://{host}"


def command_refusal(headers, scheme: str, token: str) -> tuple[int, str] | None:
    """Why a POST to /api/command is refused before it is read, as (HTTP status, reason); None if it
    may go on. ``headers``: a case-insensitive mapping (Starlette's)."""
    ctype = (headers.get("content-type") or "").split(";", 1)[0].strip().lower()
    if ctype != "application/json":
        return 415, f"commands must be sent as application/json, not {ctype or 'no content type'!r}"
    if foreign_origin(headers.get("origin"), scheme, headers.get("host")):
        return 403, f"commands are taken only from this page, not from {headers.get('origin')!r}"
    if not hmac.compare_digest((headers.get(TOKEN_HEADER) or "").encode(), token.encode()):
        return 403, f"commands need this page's token ({TOKEN_HEADER}); reload the page"
    return None


PASSWORD_ENV = "FLEXMLFD_GUI_PASSWORD"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # a host name: it may be reachable from anywhere
        return False


def password_ok(authorization: str | None, password: str) -> bool:
    """An HTTP Basic ``Authorization`` header with ``password`` (the user name is not checked)."""
    scheme, _, value = (authorization or "").partition(" ")
    if scheme.lower() != "basic":
        return False
    try:
        _user, _, given = base64.b64decode(value.strip(), validate=True).decode("utf-8").partition(":")
    except (binascii.Error, UnicodeDecodeError):
        return False
    return hmac.compare_digest(given.encode(), password.encode())


def page_password(host: str, password_file: str | None, env=None) -> str | None:
    """The page's password: from the file, else the environment; an error if the page would serve
    other hosts without one."""
    env = os.environ if env is None else env
    pw = None
    if password_file:
        try:
            pw = Path(password_file).read_text().strip()
        except OSError as exc:
            raise OSError(f"gui: --password-file {password_file}: {exc.strerror}") from None
        if not pw:
            raise OSError(f"gui: --password-file {password_file} is empty")
    pw = pw or (env.get(PASSWORD_ENV) or "").strip() or None
    if pw is None and not is_loopback(host):
        raise OSError(
            f"gui: the page would serve other hosts ({host}) to anyone: give it a password "
            f"(--password-file, e.g. the gui-page.txt `flexmlfd credentials` writes, or {PASSWORD_ENV})"
        )
    return pw


class PasswordGate:
    """ASGI middleware: every HTTP request and WebSocket needs the page's password (HTTP Basic)."""

    def __init__(self, app, password: str, on_refused=None):
        self.app, self.password, self.on_refused = app, password, on_refused

    async def __call__(self, scope, receive, send):
        if scope["type"] in ("http", "websocket"):
            auth = dict(scope.get("headers") or []).get(b"authorization", b"").decode("latin-1")
            if not password_ok(auth, self.password):
                if self.on_refused is not None:
                    client = scope.get("client") or ("?",)
                    self.on_refused(f"gui{scope.get('path', '')} from {client[0]}", "no or a wrong page password")
                if scope["type"] == "websocket":
                    await receive()  # websocket.connect
                    await send({"type": "websocket.close", "code": 1008})
                    return
                await Response(
                    "the teacher's page needs its password",
                    status_code=401,
                    headers={"WWW-Authenticate": 'Basic realm="flexmlfd teacher", charset="UTF-8"'},
                )(scope, receive, send)
                return
        await self.app(scope, receive, send)
