"""What a process trusts in a message it receives, as plain functions (no Zenoh here).

- **Who sent it.** A session started by ``flexmlfd run`` has a secret, the session token: the launcher
  makes one (``new_token``) and hands it to every child in the environment (``FLEXMLFD_SESSION_TOKEN``;
  the environment, not the command line, which every user of the machine can read). Every message a
  member puts, queries or replies carries HMAC-SHA256(token, key, payload) as its Zenoh attachment
  (``Signer``); a member drops whatever arrives without a valid one. So a receiver decides from the
  message alone whether it comes from this session: a stop, a reset, a teacher's done or a pose from
  a foreign peer is dropped, whatever it says. Zenoh's ``source_info`` is no proof (the sender sets it).
  Without a token (a process started by hand, a compose service) nothing is signed or checked, and
  behind a router the ACL is what says who may write a key.
- **What it says.** Every number is finite and in range: the schemas (``fleet.bus.messages``) check
  that on receipt and when a message is built, so no process can send or relay what others would
  reject. Values that have a declared range (features, policy inputs) are checked against it by the
  receiver that knows the config (``out_of_range``, ``vector_out_of_range``).
- **When it says it.** Lockstep inputs must be plausible for the receiver's own view of time
  (``tick_ahead``): no tick far ahead of the clock, no teacher's done for a tick not yet run.
- **What is said about it.** ``Rejections``: every rejection and refusal logged with its reason, the
  first few per key, then a count per key at most every 10 s, and the totals in the process's last
  log line.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import secrets
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence

TOKEN_ENV = "FLEXMLFD_SESSION_TOKEN"


def new_token() -> str:
    return secrets.token_hex(16)


def token_from_env(env: Mapping[str, str] | None = None) -> str | None:
    value = (os.environ if env is None else env).get(TOKEN_ENV, "").strip()
    return value or None


class Signer:
    """HMAC-SHA256 of (key, payload) under the session token; inactive (signs and checks nothing) without one."""

    def __init__(self, token: str | None):
        self._key = token.encode() if token else None

    @property
    def active(self) -> bool:
        return self._key is not None

    def sign(self, key: str, payload: bytes) -> bytes | None:
        if self._key is None:
            return None
        return hmac.new(self._key, str(key).encode() + b"\x00" + payload, hashlib.sha256).digest()

    def check(self, key: str, payload: bytes, attachment: bytes | None) -> str | None:
        """None if the message may be taken, else the reason it may not."""
        if self._key is None:
            return None
        if not attachment:
            return "not signed with this session's token (a foreign peer)"
        if not hmac.compare_digest(self.sign(key, payload), bytes(attachment)):
            return "bad session signature (a foreign peer, or altered on the way)"
        return None


# ---------------------------------------------------------------- values with a declared range
def out_of_range(values: Mapping[str, float], ranges: Mapping[str, tuple[float, float]]) -> str | None:
    """The first value outside its declared [min, max] (or not finite), as a reason; None if all are fine.
    Names without a declared range are not judged here (the receiver decides whether it needs them)."""
    for name, v in values.items():
        r = ranges.get(name)
        if not math.isfinite(v):
            return f"feature {name!r} is {v}, not a finite number"
        if r is not None and not (r[0] <= v <= r[1]):
            return f"feature {name!r} = {v} is outside its declared range [{r[0]}, {r[1]}]"
    return None


def vector_out_of_range(
    x: Sequence[float], lows: Sequence[float], highs: Sequence[float], what: str = "state"
) -> str | None:
    """The first element of a policy input vector outside the declared ranges, as a reason."""
    if len(x) != len(lows):
        return f"{what} has {len(x)} features, expected {len(lows)}"
    for i, (v, lo, hi) in enumerate(zip(x, lows, highs)):
        if not math.isfinite(v):
            return f"{what} element {i} is {v}, not a finite number"
        if not (lo <= v <= hi):
            return f"{what} element {i} = {v} is outside its declared range [{lo}, {hi}]"
    return None


# ---------------------------------------------------------------- lockstep plausibility
def tick_ahead(tick: int, latest: int | None, window: int) -> str | None:
    """A reason if ``tick`` is more than ``window`` ticks past ``latest``, the receiver's own view of the
    clock (None: the receiver has not seen the clock yet and cannot judge)."""
    if latest is None or tick <= latest + window:
        return None
    return f"tick {tick} is ahead of this process's clock (tick {latest})"


# ---------------------------------------------------------------- logging what is refused
class Rejections:
    """Rate-limited account of rejected messages and refused commands.

    ``note`` returns the lines to log now: the first ``first`` per key in full, then, per key, one line
    with the count since the last line once ``every_s`` has passed; ``flush`` gives those counts at the
    end. ``summary`` is for the process's last log line. Keys beyond ``max_keys`` are pooled, so a flood
    of odd keys cannot grow the table. Thread-safe (Zenoh callbacks and the process's thread both call it).
    """

    def __init__(
        self, first: int = 3, every_s: float = 10.0, max_keys: int = 256, clock: Callable[[], float] = time.monotonic
    ):
        self.first, self.every_s, self.max_keys, self.clock = first, every_s, max_keys, clock
        self.counts: dict[str, int] = {"rejected": 0, "refused": 0}
        self.per_key: dict[str, list] = {}  # key -> [total, unreported, last report time, last reason]
        self._lock = threading.Lock()

    def note(self, key: str, reason: str, kind: str = "rejected") -> list[str]:
        now = self.clock()
        with self._lock:
            self.counts[kind] = self.counts.get(kind, 0) + 1
            k = key if key in self.per_key or len(self.per_key) < self.max_keys else "(other keys)"
            rec = self.per_key.setdefault(k, [0, 0, now, ""])
            rec[0] += 1
            rec[3] = reason
            if rec[0] <= self.first:
                rec[2] = now
                more = (
                    f" (further ones on this key: a count every {self.every_s:.0f} s)" if rec[0] == self.first else ""
                )
                return [f"{kind} {key}: {reason}{more}"]
            rec[1] += 1
            if now - rec[2] >= self.every_s:
                n, rec[1], rec[2] = rec[1], 0, now
                return [f"{kind} {n} more on {k} in the last {self.every_s:.0f} s (latest: {reason})"]
            return []

    def flush(self) -> list[str]:
        with self._lock:
            out = [
                f"{n} more on {k} since the last report (latest: {why})"
                for k, (_t, n, _at, why) in self.per_key.items()
                if n
            ]
            for rec in self.per_key.values():
                rec[1] = 0
            return out

    def summary(self) -> str:
        with self._lock:
            keys = sorted(self.per_key.items(), key=lambda kv: -kv[1][0])[:5]
            top = ", ".join(f"{k}: {v[0]}" for k, v in keys)
            return (
                f"{self.counts.get('rejected', 0)} messages rejected, {self.counts.get('refused', 0)} commands "
                f"refused" + (f" (most on {top})" if top else "")
            )


def check_all(checks: Iterable[str | None]) -> str | None:
    """The first reason among ``checks`` (None if every check passed)."""
    for why in checks:
        if why:
            return why
    return None
