"""What a process trusts in a message it receives, as plain functions (no Zenoh here).

- **Who sent it, and that it is new.** A session started by ``flexmlfd run`` has a secret, the session
  token (``new_token``), which the launcher keeps. Each member gets only its own keyring
  (``Keyring``, in ``FLEXMLFD_KEYS``): its *role key* K_me = HKDF-SHA256(secret, "role/id"), from which
  it derives one *pair key* K_{me->r} = HMAC-SHA256(K_me, "to " + r) per member r of the session's
  roster, and the pair keys K_{s->me} of every member s, which only the launcher (holding the
  secret) can compute. Every put, query and reply carries, as its Zenoh attachment, a header (who
  sent it, its incarnation, its sequence number, its wall time, a query's nonce) and a MAC vector:
  for each member r, BLAKE2s-128 keyed with K_{s->r} over SHA-256(header, key, payload) (a reply
  has one MAC: for the querier). A receiver checks its own entry with K_{s->me}: it learns that the
  member named in the header sent exactly this, on this key, and no other member can have made that
  entry, since no other holds K_{s->me} (only me, who cannot forge for anyone else). Then
  ``owns``: the sender must be the role that owns the key (only the clock puts ``clock``, only
  robot2 puts ``robot/robot2/...``, only its LCI puts its robot's action, only teachers and the GUI
  send demonstrations, corrections, modes, undos and episode ends, only an LCI trains or asks its own
  policy). Then ``Freshness``: per (sender, key), a message is taken only if it is newer than the
  last one taken (a later incarnation, or the same one with a higher sequence number) and signed
  within ``FRESH_S`` of the receiver's wall time; a replayed, duplicated or older message is dropped.
  A reply is taken only if it is bound to the nonce of the query it answers. Zenoh's ``source_info``
  is no proof (the sender sets it). Without keys (a process started by hand, a compose service)
  nothing is signed or checked, and behind a router the ACL says who may write a key.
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
import itertools
import json
import math
import os
import secrets
import struct
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

TOKEN_ENV = "FLEXMLFD_SESSION_TOKEN"  # the session secret: the launcher's (and a person's who starts a role by hand)
KEYS_ENV = "FLEXMLFD_KEYS"  # a member's own keyring (Keyring.to_json), handed to it alone
KEYS_FIELD = "keys"  # the keyring's field in an external robot's OUT/external-<id>.json
ROSTER_ENV = "FLEXMLFD_ROSTER"  # with the secret only: the session's members, comma-separated role/id
POLICIES_ENV = "FLEXMLFD_POLICIES"  # with the secret, the launcher's: LCI id -> policy id, JSON
ROOT = "flexmlfd"  # fleet.bus.keys.ROOT (not imported: this module stays free of the key builders)

MAGIC = b"F2"
PUT, QUERY, REPLY = b"P", b"Q", b"R"
MAC_LEN = 16  # bytes of each MAC kept (128 bits)
NONCE_LEN = 16
FRESH_S = 60.0  # a message signed longer ago than this (by the receiver's wall clock) is a replay
_FIXED = struct.Struct(">QQQ")  # incarnation, sequence number, wall time (ns)
_COUNT = struct.Struct(">H")  # how many MACs follow
_ZERO_MAC = bytes(MAC_LEN)  # the place of a member that does not take the key (``audience``)
_SALT = b"flexmlfd session keys v2"
_blake2s = hashlib.blake2s  # keyed BLAKE2s (RFC 7693) is a MAC: 3.5x cheaper than an HMAC call here


def new_token() -> str:
    return secrets.token_hex(16)


def token_from_env(env: Mapping[str, str] | None = None) -> str | None:
    value = (os.environ if env is None else env).get(TOKEN_ENV, "").strip()
    return value or None


# ---------------------------------------------------------------- keys
def hkdf(secret: bytes, info: bytes, length: int = 32, salt: bytes = _SALT) -> bytes:
    """HKDF-SHA256 (RFC 5869), extract then expand."""
    prk = hmac.digest(salt, secret, "sha256")
    out, block = b"", b""
    for i in range(1, -(-length // 32) + 1):
        block = hmac.digest(prk, block + info + bytes([i]), "sha256")
        out += block
    return out[:length]


def role_key(secret: str, who: str) -> bytes:
    """K_who: the key member ``who`` ("role/id") signs with, derived from the session secret."""
    return hkdf(secret.encode(), b"flexmlfd role key " + who.encode())


def pair_key(sender_key: bytes, receiver: str) -> bytes:
    """K_{sender->receiver}: what the sender MACs for ``receiver`` with, from the sender's role key."""
    return hmac.digest(sender_key, b"to " + receiver.encode(), "sha256")


def session_roster(robot_ids: Sequence[str], teachers: Sequence[str] = ()) -> tuple[str, ...]:
    """Every member a ``flexmlfd run`` session can have, whether it is started or not (a GUI started
    later by hand, the session recorder, an external robot): the policy service, each robot and its
    LCI, the simulated teacher and a team's other teachers (``teachers``: Config.teacher_ids; a person
    of a team is teacher/<id> too), the GUI, the recorder, the clock (fleet.topology's ids)."""
    return (
        "policy/service",
        *(f"robot/{r}" for r in robot_ids),
        *(f"lci/{r}" for r in robot_ids),
        "teacher/sim",
        *(f"teacher/{t}" for t in teachers if t != "sim"),
        "gui/main",
        "recorder/session",
        "clock/main",
    )


@dataclass
class Keyring:
    """What one member holds: its role key, the roster (the order of every MAC vector), the pair keys
    it verifies with (sender -> K_{sender->me}), and which policy each LCI may train and ask."""

    me: str
    key: bytes
    roster: tuple[str, ...]
    verify: dict[str, bytes]
    policies: dict[str, str] = field(default_factory=dict)

    @classmethod
    def derive(cls, secret: str, roster: Sequence[str], me: str, policies: Mapping[str, str] | None = None) -> Keyring:
        """The keyring of member ``me`` (what only the holder of the secret can make)."""
        roster = tuple(roster)
        return cls(
            me,
            role_key(secret, me),
            roster,
            {s: pair_key(role_key(secret, s), me) for s in roster},
            dict(policies or {}),
        )

    def to_json(self) -> str:
        return json.dumps(
            {
                "v": 2,
                "me": self.me,
                "key": self.key.hex(),
                "roster": list(self.roster),
                "verify": {s: k.hex() for s, k in self.verify.items()},
                "policies": self.policies,
            },
            separators=(",", ":"),
        )

    @classmethod
    def from_json(cls, text: str) -> Keyring:
        d = json.loads(text)
        if d.get("v") != 2:
            raise ValueError(f"keyring version {d.get('v')!r}, expected 2")
        return cls(
            d["me"],
            bytes.fromhex(d["key"]),
            tuple(d["roster"]),
            {s: bytes.fromhex(k) for s, k in d["verify"].items()},
            dict(d.get("policies") or {}),
        )


def keyring_from_env(who: str, env: Mapping[str, str] | None = None) -> Keyring | None:
    """This member's keyring: ``FLEXMLFD_KEYS`` (the launcher's children), else derived from the secret
    and ``FLEXMLFD_ROSTER`` (a role a person starts by hand next to a running session); None without
    either (nothing signed or checked). ValueError for a keyring of another member."""
    env = os.environ if env is None else env
    text = env.get(KEYS_ENV, "").strip()
    if text:
        ring = Keyring.from_json(text)
        if ring.me != who:
            raise ValueError(f"{KEYS_ENV} holds the keys of {ring.me}, not of {who}")
        return ring
    secret, roster = token_from_env(env), env.get(ROSTER_ENV, "").strip()
    if secret and roster:
        return Keyring.derive(secret, [r for r in roster.split(",") if r], who)
    return None


def child_env(env: Mapping[str, str], who: str) -> dict:
    """The environment of the launcher's child ``who``: without the session secret, with its own
    keyring (from the secret and the roster the launcher put in ``env``). Unchanged without a secret."""
    out = dict(env)
    secret = out.pop(TOKEN_ENV, None)
    roster = out.pop(ROSTER_ENV, None)
    policies = json.loads(out.pop(POLICIES_ENV, "{}") or "{}")
    if secret and roster:
        out[KEYS_ENV] = Keyring.derive(secret, roster.split(","), who, policies).to_json()
    return out


# ---------------------------------------------------------------- who owns a key
def owns(who: str, kind: bytes, key: str, policies: Mapping[str, str] | None = None) -> str | None:
    """None if member ``who`` ("role/id") may send a ``kind`` (PUT, QUERY, REPLY) on ``key``, else why not."""
    role, _, ident = who.partition("/")
    parts = str(key).split("/")
    rest = parts[2:] if len(parts) > 2 and parts[0] == ROOT else None
    ok = False
    if rest:
        head, n = rest[0], len(rest)
        if kind == PUT:
            if head == "clock":
                if n == 1:
                    ok = role == "clock"
                elif n == 3 and rest[1] == "teacher":
                    ok = role == "teacher" and ident == rest[2]
                elif n == 4 and rest[1] == "teacher" and rest[3] == "episode_end":
                    ok = role in ("teacher", "gui") and ident == rest[2]
            elif head == "robot" and n >= 3:
                ok = (role == "lci") if rest[2:] == ["action"] else (role == "robot")
                ok = ok and ident == rest[1]
            elif head == "lci" and n == 3 and rest[2] in ("request", "event"):
                ok = role == "lci" and ident == rest[1]
            elif head == "policy" and n == 3 and rest[2] == "model":
                ok = role == "policy"
        elif kind == QUERY:
            if head == "lci" and n == 3 and rest[2] in ("demonstration", "correction", "undo", "mode"):
                ok = role in ("teacher", "gui")
            elif head == "policy" and n == 3 and rest[2] in ("query", "train"):
                ok = role == "lci" and (policies or {}).get(ident, rest[1]) == rest[1]
            elif head == "robot" and n == 5 and rest[2:4] == ["state", "shared"]:
                ok = True  # a plain read of passive-shared values (a late joiner): any member
        elif kind == REPLY:
            if head == "policy":
                ok = role == "policy"
            elif head == "lci" and n >= 2:
                ok = role == "lci" and ident == rest[1]
            elif head == "robot" and n == 5 and rest[2:4] == ["state", "shared"]:
                ok = role == "robot" and ident == rest[1]
    if ok:
        return None
    what = {PUT: "put on", QUERY: "query", REPLY: "reply on"}.get(kind, "send on")
    return f"signed by {who}, which may not {what} {key} (another role's key)"


# ---------------------------------------------------------------- who takes a key
_EVERYONE = None
_WATCHERS = ("gui", "teacher", "recorder")  # the page, the teachers and the recorder read most of the fleet


def audience(kind: bytes, key: str) -> Callable[[str], bool] | None:
    """Which members take a ``kind`` message on ``key`` (None: everyone): a put or query carries a MAC
    for those only, and zeros for the others (the MAC vector's cost is the sender's, per MAC). Who
    subscribes to what is fleet.bus.keys' table (``flexmlfd schemas``'s index); the watchers (the
    GUI, the teachers, the recorder) are in every audience but the robots' private state's."""
    parts = str(key).split("/")
    rest = parts[2:] if len(parts) > 2 and parts[0] == ROOT else None
    if not rest:
        return _EVERYONE
    head, n = rest[0], len(rest)

    def roles(*names: str, own: str | None = None, rid: str | None = None) -> Callable[[str], bool]:
        """Members of these roles, and ``own`` ("role") with id ``rid`` only."""

        def takes(member: str) -> bool:
            role, _, ident = member.partition("/")
            return role in names or (role == own and ident == rid)

        return takes

    if kind == QUERY:
        if head == "policy":
            return roles("policy")
        if head == "lci" and n == 3:
            return roles(own="lci", rid=rest[1])
        if head == "robot" and n == 5 and rest[2:4] == ["state", "shared"]:
            return roles("robot")
        return _EVERYONE
    if kind != PUT or head == "clock" and n == 1:
        return _EVERYONE
    if head == "clock" and n >= 3 and rest[1] == "teacher":
        return roles("clock", "lci", *_WATCHERS) if n == 3 else roles("clock", *_WATCHERS)
    if head == "lci" and n == 3 and rest[2] in ("request", "event"):
        return roles("clock", *_WATCHERS)
    if head == "policy" and n == 3 and rest[2] == "model":  # a shared policy's model: its LCIs (and the recorder)
        return roles("lci", "recorder")
    if head == "robot" and n >= 3:
        rid, what = rest[1], rest[2:]
        if what in (["state", "private"], ["state", "calculated"]):
            return roles("recorder", own="lci", rid=rid)
        if what[:2] == ["state", "shared"]:
            return roles("robot", *_WATCHERS, own="lci", rid=rid)
        if what in (["pose"], ["status"]):
            return roles("clock", *_WATCHERS)
        if what == ["action"]:
            return roles(*_WATCHERS, own="robot", rid=rid)
        if what[0] == "handover":
            return roles("robot", "recorder")
    return _EVERYONE


# ---------------------------------------------------------------- signing and checking
class Auth(NamedTuple):
    """A message's signed header, as checked: who sent it, when, and (queries, replies) its nonce."""

    sender: str
    kind: bytes
    incarnation: int
    seq: int
    ts: int
    nonce: bytes


def _header(kind: bytes, sender: bytes, inc: int, seq: int, ts: int, nonce: bytes) -> bytes:
    return MAGIC + kind + bytes([len(sender)]) + sender + _FIXED.pack(inc, seq, ts) + nonce


def _digest(header: bytes, key: str, payload: bytes) -> bytes:
    return hashlib.sha256(header + str(key).encode() + b"\x00" + payload).digest()


def parse(attachment: bytes) -> tuple[Auth, int, int] | str:
    """(the header, where it ends, how many MACs follow it) of an attachment, or why it is none of
    this session's. MAC i is ``attachment[end + 2 + 16 i : end + 2 + 16 (i + 1)]``."""
    a = attachment
    if len(a) < 4 or a[:2] != MAGIC or a[2:3] not in (PUT, QUERY, REPLY):
        return "not signed with this session's keys (a foreign peer, or an old member)"
    n = a[3]
    end = 4 + n + _FIXED.size + NONCE_LEN
    if len(a) < end + 2:
        return "a cut signature header"
    inc, seq, ts = _FIXED.unpack_from(a, 4 + n)
    (count,) = _COUNT.unpack_from(a, end)
    if len(a) != end + 2 + count * MAC_LEN:
        return "a cut MAC vector"
    auth = Auth(a[4 : 4 + n].decode(errors="replace"), a[2:3], inc, seq, ts, a[end - NONCE_LEN : end])
    return auth, end, count


class Freshness:
    """Per (sender, key): the (incarnation, sequence number) of the last message taken. A message is
    fresh if it is later than that: a new incarnation (the sender restarted), or a higher number in
    the same one. Thread-safe; at most ``max_entries`` pairs (the oldest forgotten first)."""

    def __init__(self, max_entries: int = 16384):
        self.last: OrderedDict[tuple[str, str], tuple[int, int]] = OrderedDict()
        self.max_entries = max_entries
        self._lock = threading.Lock()

    def take(self, sender: str, key: str, inc: int, seq: int) -> str | None:
        k = (sender, key)
        with self._lock:
            cur = self.last.get(k)
            if cur is None or inc > cur[0] or (inc == cur[0] and seq > cur[1]):
                self.last[k] = (inc, seq)
                if cur is None and len(self.last) > self.max_entries:
                    self.last.popitem(last=False)
                return None
        if inc < cur[0]:
            return f"from an earlier incarnation of {sender} than its latest on this key (a replay)"
        return f"seen or older than the latest from {sender} on this key (number {seq}, latest {cur[1]}): a replay"

    def latest(self, sender: str, key: str, inc: int) -> int | None:
        """The number of the last message taken from ``sender`` on ``key`` in incarnation ``inc``, or None
        (none taken, or that sender has a later incarnation there)."""
        with self._lock:
            cur = self.last.get((sender, key))
        return cur[1] if cur is not None and cur[0] == inc else None


class Signer:
    """One member's signing and checking (``Keyring``); inactive (signs and checks nothing) without one.

    ``put``/``query``/``reply`` give the attachment to send; ``check`` says why a received put or query
    may not be taken (its MAC, its sender's right to the key, its age), ``fresh`` whether it is newer
    than the last taken from that sender on that key (and takes it), ``check_reply`` the same for a
    reply to a query of ours (bound to its nonce). ``now``: the wall clock, in ns."""

    def __init__(self, ring: Keyring | None, now: Callable[[], int] = time.time_ns):
        self.ring, self.now = ring, now
        self.incarnation = now()  # a restarted member is a later incarnation
        self._seq = itertools.count(1)
        self.freshness = Freshness()
        self._owners: dict[tuple[str, bytes, str], str | None] = {}
        if ring is None:
            return
        self._me = ring.me.encode()
        if len(self._me) > 255:
            raise ValueError(f"member name {ring.me!r} is too long")
        # keyed BLAKE2s states, copied for each MAC (cheaper than keying one anew): K_{me->r} in roster
        # order, and K_{s->me} by sender
        self._out = [_blake2s(key=pair_key(ring.key, r), digest_size=MAC_LEN) for r in ring.roster]
        self._in = {s: _blake2s(key=k, digest_size=MAC_LEN) for s, k in ring.verify.items()}
        self._count = _COUNT.pack(len(ring.roster))
        self._vectors: dict[tuple[bytes, str], list] = {}  # (kind, key) -> a state per member, None: not it
        self._slot = {s: i for i, s in enumerate(ring.roster)}.get(ring.me)  # my MAC in others' vectors
        self._pair: dict[str, bytes] = {}

    @property
    def active(self) -> bool:
        return self.ring is not None

    @property
    def me(self) -> str | None:
        return self.ring.me if self.ring else None

    # -------------------------------------------------------- sending
    def _sign(self, kind: bytes, key: str, payload: bytes, nonce: bytes, to: list) -> bytes:
        head = _header(kind, self._me, self.incarnation, next(self._seq), self.now(), nonce)
        d = _digest(head, key, payload)
        out = [head, self._count if len(to) == len(self._out) else _COUNT.pack(len(to))]
        for state in to:
            if state is None:
                out.append(_ZERO_MAC)
                continue
            h = state.copy()
            h.update(d)
            out.append(h.digest())
        return b"".join(out)

    def _vector(self, kind: bytes, key: str) -> list:
        """The states to MAC a ``kind`` message on ``key`` with: the key's audience's, None elsewhere."""
        k = (kind, str(key))
        v = self._vectors.get(k)
        if v is None:
            takes = audience(kind, key)
            v = self._out if takes is None else [st if takes(r) else None for st, r in zip(self._out, self.ring.roster)]
            if len(self._vectors) < 4096:
                self._vectors[k] = v
        return v

    def skip_past(self, seq: int) -> None:
        """Number the next message after ``seq``: a receiver took ``seq`` from this member (in this
        incarnation) on a key this member had not sent it on, so someone else holding its keys did."""
        nxt = next(self._seq)
        self._seq = itertools.count(max(nxt, seq + 1))

    def put(self, key: str, payload: bytes) -> bytes | None:
        if self.ring is None:
            return None
        return self._sign(PUT, key, payload, bytes(NONCE_LEN), self._vector(PUT, key))

    sign = put  # the old name

    def query(self, key: str, payload: bytes) -> tuple[bytes | None, bytes | None]:
        """(the attachment, the query's nonce: what its replies must be bound to)."""
        if self.ring is None:
            return None, None
        nonce = secrets.token_bytes(NONCE_LEN)
        return self._sign(QUERY, key, payload, nonce, self._vector(QUERY, key)), nonce

    def reply(self, key: str, payload: bytes, to: Auth | None) -> bytes | None:
        """A reply to the query whose header is ``to``: one MAC, for the querier, bound to its nonce."""
        if self.ring is None or to is None or to.sender not in self.ring.verify:
            return None
        k = self._pair.get(to.sender)
        if k is None:
            k = self._pair[to.sender] = _blake2s(key=pair_key(self.ring.key, to.sender), digest_size=MAC_LEN)
        return self._sign(REPLY, key, payload, to.nonce, [k])

    # -------------------------------------------------------- receiving
    def owner(self, who: str, kind: bytes, key: str) -> str | None:
        k = (who, kind, key)
        try:
            return self._owners[k]
        except KeyError:
            why = owns(who, kind, key, self.ring.policies if self.ring else None)
            if len(self._owners) < 8192:
                self._owners[k] = why
            return why

    def verify(self, kind: bytes, key: str, payload: bytes, attachment: bytes | None) -> tuple[str | None, Auth | None]:
        """(why not, the header): the MAC of this member for a ``kind`` message, its sender's right to
        ``key``, its age. The header comes back even when the check fails, if it could be read (an
        error reply is still addressed to its querier)."""
        if not attachment:
            return "not signed with this session's keys (a foreign peer)", None
        got = parse(attachment)
        if isinstance(got, str):
            return got, None
        auth, end, count = got
        if auth.kind != kind:
            return f"a {auth.kind.decode()} header on a {kind.decode()}", None
        state = self._in.get(auth.sender)
        if state is None:
            return f"signed as {auth.sender!r}, not a member of this session", auth
        if kind == REPLY:
            slot = 0
        else:
            if count != len(self.ring.roster):
                return f"a MAC vector of {count}, this session has {len(self.ring.roster)} members", auth
            slot = self._slot
            if slot is None:
                return f"{self.ring.me} is not in this session's roster", auth
        h = state.copy()
        h.update(_digest(attachment[:end], key, payload))
        at = end + 2 + slot * MAC_LEN
        mac = attachment[at : at + MAC_LEN]
        if slot >= count or not hmac.compare_digest(h.digest(), mac):
            if mac == _ZERO_MAC:
                return f"not addressed to {self.ring.me} ({auth.sender} MACs this key for its audience)", auth
            return f"bad signature for {auth.sender} (a foreign peer, or altered on the way)", auth
        why = self.owner(auth.sender, kind, key)
        if why:
            return why, auth
        age = (self.now() - auth.ts) / 1e9
        if age > FRESH_S:
            return f"signed {age:.0f} s ago by {auth.sender} (a replay)", auth
        if age < -FRESH_S:
            return f"signed {-age:.0f} s in the future by {auth.sender}", auth
        return None, auth

    def fresh(self, key: str, auth: Auth) -> str | None:
        """None if this is the newest message from its sender on ``key`` (it is then taken), else why not."""
        return self.freshness.take(auth.sender, key, auth.incarnation, auth.seq)

    def check(self, key: str, payload: bytes, attachment: bytes | None, kind: bytes = PUT) -> str | None:
        """``verify`` and ``fresh`` in one (the message is taken if None comes back)."""
        if self.ring is None:
            return None
        why, auth = self.verify(kind, key, payload, attachment)
        return why or self.fresh(key, auth)

    def check_reply(
        self, key: str, payload: bytes, attachment: bytes | None, nonce: bytes | None, seen: set
    ) -> str | None:
        """Why a reply to our query with ``nonce`` may not be taken; ``seen``: the (sender, number)
        pairs already taken for this query (a reply comes once)."""
        if self.ring is None:
            return None
        why, auth = self.verify(REPLY, key, payload, attachment)
        if why:
            return why
        if nonce is None or not hmac.compare_digest(auth.nonce, nonce):
            return f"a reply by {auth.sender} bound to another query (an old reply, replayed)"
        if (auth.sender, auth.seq) in seen:
            return f"a reply by {auth.sender} seen already for this query"
        seen.add((auth.sender, auth.seq))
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
