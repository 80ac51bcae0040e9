#!/usr/bin/env python3
"""A beacon-homing robot that joins a flexmlfd fleet from outside, written against
docs/robot-contract.md alone: plain zenoh-python, the standard library, and numpy for the start poses'
random numbers. It imports nothing of flexmlfd.

Its physics is its own and trivial: a kinematic unicycle in a square arena with walls, beacons it
cannot drive through, and teammates (where the clock says they were last tick) it slides around. It
senses what the wheeled platform declares: B<b>_d (mm) and B<b>_a (rad) of each beacon in its field of
view (4000 mm and 1.8 rad when not), noisy; myBeaconID (passive-shared: the beacon within r, else -1);
B<b>_nr and B<b>_full, calculated from its teammates' myBeaconID. It runs Forward, Left, Right,
Search and Stop.

    python examples/external_robot/robot.py --info runs/x/external-robot3.json
    python examples/external_robot/robot.py --fleet beacon --id robot3 --robots 3 \\
        --connect tcp/127.0.0.1:7447 --beacons "0,1.7;-1.6,-0.9;1.6,-0.9"     # its keys: $FLEXMLFD_KEYS
    python examples/external_robot/robot.py --fleet beacon --id robot3 --robots 3 \\
        --turn-rps 0.3 --zenoh-config secrets/robot3.json5 --connect tcp/127.0.0.1:7447   # via a router

Exit status: 0 at the session's stop tick (or on SIGTERM/SIGINT), 2 for bad arguments, 4 when one of
its own values is outside its declared range (an error at its source, as the contract asks; the shipped
robots exit with 4 too).
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import itertools
import json
import math
import os
import queue
import random
import secrets
import signal
import struct
import sys
import time

import numpy as np
import zenoh

KEYS_ENV = "FLEXMLFD_KEYS"  # this robot's keyring (JSON), as OUT/external-<id>.json's "keys"
ACTIONS = ("Forward", "Left", "Right", "Search", "Stop")
FAR_MM, FAR_RAD = 4000.0, 1.8  # a beacon not in view
MAX_COUNT = 10**9


def say(*parts) -> None:
    print("external robot:", *parts, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- signing (docs/robot-contract.md)
class Signing:
    """This robot's keyring: it signs every put, query and reply with a header (who, incarnation,
    number, wall time, nonce) and one MAC per member of the roster (keyed BLAKE2s-128 over SHA-256 of
    header, key and payload), and takes only what carries a valid MAC for it, from the key's owner,
    signed within 60 s and newer than the last message from that sender on that key."""

    FIXED = struct.Struct(">QQQ")

    def __init__(self, ring: dict | None):
        self.on = ring is not None
        if not self.on:
            return
        self.me, self.roster = ring["me"], list(ring["roster"])
        self.slot = self.roster.index(self.me)
        own = bytes.fromhex(ring["key"])  # K_me; K_{me->r} = HMAC-SHA256(K_me, "to " + r)
        self.to = {r: hmac.digest(own, b"to " + r.encode(), "sha256") for r in self.roster}
        self.verify = {s: bytes.fromhex(k) for s, k in ring["verify"].items()}  # K_{s->me}
        self.incarnation, self.numbers, self.last = time.time_ns(), itertools.count(1), {}

    def sign(self, kind: bytes, key: str, payload: bytes, nonce: bytes = bytes(16), to: list[str] | None = None):
        if not self.on:
            return None
        me = self.me.encode()
        head = b"F2" + kind + bytes([len(me)]) + me
        head += self.FIXED.pack(self.incarnation, next(self.numbers), time.time_ns()) + nonce
        d = hashlib.sha256(head + key.encode() + b"\x00" + payload).digest()
        keys = [self.to[r] for r in (to or self.roster)]
        return (
            head
            + struct.pack(">H", len(keys))
            + b"".join(hashlib.blake2s(d, key=k, digest_size=16).digest() for k in keys)
        )

    def check(self, kind: bytes, key: str, payload: bytes, attachment, owner, nonce: bytes | None = None):
        """(why not, the header's sender and nonce): ``owner(sender)`` says whether the sender may send it."""
        if not self.on:
            return None, None
        a = attachment.to_bytes() if attachment is not None else b""
        if len(a) < 4 or a[:3] != b"F2" + kind:
            return "not signed with this session's keys", None
        end = 4 + a[3] + self.FIXED.size + 16
        if len(a) < end + 2:
            return "a cut signature", None
        sender = a[4 : 4 + a[3]].decode(errors="replace")
        inc, num, ts = self.FIXED.unpack_from(a, 4 + a[3])
        got_nonce, (count,) = a[end - 16 : end], struct.unpack_from(">H", a, end)
        slot = 0 if kind == b"R" else self.slot
        k = self.verify.get(sender)
        if k is None or len(a) != end + 2 + 16 * count or slot >= count:
            return f"signed as {sender!r}: not a member, or not for this robot", None
        d = hashlib.sha256(a[:end] + key.encode() + b"\x00" + payload).digest()
        mac = a[end + 2 + 16 * slot : end + 2 + 16 * (slot + 1)]
        if not hmac.compare_digest(hashlib.blake2s(d, key=k, digest_size=16).digest(), mac):
            return f"bad signature for {sender}", None
        if not owner(sender):
            return f"signed by {sender}, which does not own {key}", None
        if abs(time.time_ns() - ts) > 60e9:
            return f"signed too long ago by {sender} (a replay)", None
        if kind == b"R":
            return (None, (sender, got_nonce)) if got_nonce == nonce else ("a reply to another query", None)
        last = self.last.get((sender, key))
        if last is not None and (inc, num) <= last:
            return f"not newer than the last from {sender} on this key (a replay)", None
        self.last[(sender, key)] = (inc, num)
        return None, (sender, got_nonce)


def owned_by(role: str, ident: str | None = None):
    """The owner test of a key: the role, and the id if given (e.g. only lci/robot3 puts robot3's action)."""
    return lambda sender: sender.partition("/")[0] == role and (ident is None or sender.partition("/")[2] == ident)


# ---------------------------------------------------------------- the world (its own physics)
class World:
    """The beacon homing arena as this robot models it (defaults: the contract's appendix)."""

    def __init__(self, p: dict, n_robots: int, capacity: int, seed: int, noise: bool, noise_id: str = ""):
        self.half = float(p.get("half_size", 1.9))
        self.beacons = [tuple(map(float, b)) for b in p.get("beacons", ((0.0, 1.7), (-1.6, -0.9), (1.6, -0.9)))]
        self.beacon_r = float(p.get("beacon_radius", 0.1))
        self.r = float(p.get("robot_radius", 0.12))
        self.at_beacon = float(p.get("at_beacon_m") or 0.35 + 0.25 * capacity)
        self.forward = float(p.get("forward_mps", 0.35))
        self.turn = float(p.get("turn_rps", 0.6))
        self.search = float(p.get("search_rps", 1.2))
        self.join_crowd = bool(p.get("join_crowd", True))
        self.half_fov = float(p.get("sensor.half_fov", 0.8))
        self.max_range = float(p.get("sensor.max_range_mm", 3800.0))
        self.sigma_d_frac = float(p.get("sensor.sigma_d_frac", 0.02))
        self.sigma_d_mm = float(p.get("sensor.sigma_d_mm", 10.0))
        self.sigma_a = float(p.get("sensor.sigma_a", 0.02))
        self.camera_h, self.marker_h = float(p.get("camera_height", 0.2)), float(p.get("beacon_height", 0.5)) - 0.05
        self.n, self.capacity, self.seed = n_robots, capacity, seed
        self.noise = random.Random(f"{seed}/{noise_id}") if noise else None
        self.x = self.y = self.yaw = 0.0

    def start_pose(self, index: int, episode: int) -> tuple[float, float, float]:
        """The shipped robots' start poses: a ring of 0.35 m around the centre, from numpy's
        default_rng([seed, episode, n]) (the contract's appendix), so this robot starts beside them."""
        rng = np.random.default_rng([self.seed, episode, self.n])
        offset = rng.uniform(0, 2 * math.pi)
        ring = 0.35 if self.n > 1 else 0.0
        per_ring = max(1, int(2 * math.pi * ring / 0.32)) if ring else 1
        out = None
        for i in range(self.n):
            k, rad = i % per_ring, ring * (1 + i // per_ring)
            th = offset + 2 * math.pi * k / min(self.n, per_ring)
            yaw = float(rng.uniform(-math.pi, math.pi))
            if i == index:
                out = (rad * math.cos(th), rad * math.sin(th), yaw)
        return out

    def step(self, action: str | None, dt: float, mates: list[tuple[float, float]]) -> None:
        v, w = {"Forward": (self.forward, 0.0), "Left": (0.0, self.turn), "Right": (0.0, -self.turn)}.get(
            action, (0.0, self.search if action == "Search" else 0.0)
        )
        n = 10
        for _ in range(n):
            self.yaw = wrap(self.yaw + w * dt / n)
            self.x += v * math.cos(self.yaw) * dt / n
            self.y += v * math.sin(self.yaw) * dt / n
            for cx, cy, keep in [(bx, by, self.beacon_r + self.r) for bx, by in self.beacons] + [
                (mx, my, 2 * self.r) for mx, my in mates
            ]:
                dx, dy = self.x - cx, self.y - cy
                d = math.hypot(dx, dy)
                if 1e-9 < d < keep:  # slide around it: only the part of the move towards it is undone
                    self.x, self.y = cx + dx * keep / d, cy + dy * keep / d
            lim = self.half - self.r
            self.x, self.y = min(max(self.x, -lim), lim), min(max(self.y, -lim), lim)

    def visible(self, b: tuple[float, float], mates: list[tuple[float, float]]) -> bool:
        """Line of sight from the camera (on the rim, 0.2 m up) to the marker near the beacon's top: hidden
        by a teammate's body (a sphere of the robot's radius) or another beacon on the way."""
        d = math.hypot(b[0] - self.x, b[1] - self.y) or 1e-9
        ux, uy = (b[0] - self.x) / d, (b[1] - self.y) / d
        p0 = (self.x + ux * (self.r + 0.01), self.y + uy * (self.r + 0.01), self.camera_h)
        p1 = (b[0], b[1], self.marker_h)
        for mx, my in mates:
            if seg_point(p0, p1, (mx, my, self.r)) < self.r:
                return False
        for o in self.beacons:
            if o != b and seg_point(p0[:2], p1[:2], o) < self.beacon_r:
                return False
        return True

    def sense(
        self, bodies: list[tuple[float, float]], mates: list[tuple[float, float, int]], mate_beacons: list[int]
    ) -> dict[str, float]:
        """Every feature of the wheeled platform. ``bodies``: where teammates stand (they may hide a
        beacon); ``mates``: teammates' (x, y, myBeaconID) of t-1; ``mate_beacons``: their myBeaconID of t-1."""
        out: dict[str, float] = {}
        for i, b in enumerate(self.beacons):
            d = 1000.0 * math.hypot(b[0] - self.x, b[1] - self.y)
            a = wrap(math.atan2(b[1] - self.y, b[0] - self.x) - self.yaw)
            seen = abs(a) <= self.half_fov and d <= self.max_range and self.visible(b, bodies)
            if not seen:
                d, a = FAR_MM, FAR_RAD
            else:
                if self.noise is not None:
                    d += self.noise.gauss(0.0, self.sigma_d_mm + self.sigma_d_frac * d)
                    a += self.noise.gauss(0.0, self.sigma_a)
                d, a = min(max(d, 0.0), FAR_MM - 1.0), min(max(a, -self.half_fov), self.half_fov)
            out[f"B{i + 1}_d"], out[f"B{i + 1}_a"] = d, a
        out["myBeaconID"] = float(self.my_beacon(mates))
        for i in range(len(self.beacons)):
            c = sum(1 for m in mate_beacons if m == i + 1)
            out[f"B{i + 1}_nr"], out[f"B{i + 1}_full"] = float(c), float(c >= self.capacity)
        return out

    def my_beacon(self, mates: list[tuple[float, float, int]]) -> int:
        """The beacon within r (1-based), else, touching a teammate that is at a beacon and within a crowd's
        reach of it, that beacon; else -1."""
        near = [(math.hypot(bx - self.x, by - self.y), i + 1) for i, (bx, by) in enumerate(self.beacons)]
        inside = [x for x in near if x[0] <= self.at_beacon]
        if inside:
            return min(inside)[1]
        if self.join_crowd:
            touch = 2 * self.r + 0.04
            reach = self.at_beacon + max(0, self.capacity - 1) * touch
            crowd = [
                near[mb - 1]
                for mx, my, mb in mates
                if 1 <= mb <= len(self.beacons) and math.hypot(mx - self.x, my - self.y) <= touch
            ]
            crowd = [x for x in crowd if x[0] <= reach]
            if crowd:
                return min(crowd)[1]
        return -1


def kind_of(name: str) -> str:
    """The wheeled platform's kind of each feature it offers."""
    if name == "myBeaconID":
        return "shared"
    return "private" if name.endswith(("_d", "_a")) else "calculated"


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def seg_point(p0, p1, c) -> float:
    """Distance from point ``c`` to the segment p0-p1 (2-D or 3-D)."""
    d = [b - a for a, b in zip(p0, p1)]
    dd = sum(x * x for x in d) or 1e-12
    t = min(1.0, max(0.0, sum((ci - a) * x for ci, a, x in zip(c, p0, d)) / dd))
    return math.dist(c, [a + t * x for a, x in zip(p0, d)])


# ---------------------------------------------------------------- the wire (docs/robot-contract.md)
def not_a_number(word: str):
    raise ValueError(f"{word} is not a number JSON allows")


def count(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= MAX_COUNT


def num(x, lo: float = -1e9, hi: float = 1e9) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and lo <= x <= hi


def problem(schema: str, m) -> str | None:
    """What is wrong with a received message of ``schema`` in the fields this robot reads (None: fine)."""
    if not isinstance(m, dict) or not count(m.get("tick")):
        return "no tick in [0, 10^9]"
    if schema == "ClockTick":
        if not (num(m.get("time"), 0.0) and count(m.get("episode"))):
            return "time or episode missing or out of range"
        poses = m.get("poses", {})
        if not isinstance(poses, dict):
            return "poses is not an object"
        for r, p in poses.items():
            ok = isinstance(p, dict) and count(p.get("tick")) and count(p.get("episode"))
            ok = ok and all(num(p.get(c), -1e4, 1e4) for c in ("x", "y", "yaw"))
            if not (ok and count(p.get("shared_version", 0)) and count(p.get("handovers", 0))):
                return f"the pose of {r!r}"
    elif schema == "ActionCommand":
        if not (m.get("action") is None or isinstance(m.get("action"), str)):
            return "action is neither a string nor null"
    elif schema == "SharedFeature":
        if not (num(m.get("value"), -math.inf, math.inf) and count(m.get("version")) and m["version"] >= 1):
            return "value or version"
    elif schema == "Handover":
        if not (isinstance(m.get("to"), str) and count(m.get("seq"))):
            return "to or seq"
    return None


class Wire:
    """One Zenoh session: signed JSON puts with the schema in the encoding, checked receipts."""

    def __init__(self, args, inbox: queue.SimpleQueue):
        self.prefix = f"flexmlfd/{args.fleet}"
        self.me = args.id
        self.signing = Signing(args.keys)
        self.inbox = inbox
        self.dropped = 0
        if args.zenoh_config:  # a Zenoh config file (a compose fleet's <secrets>/<id>.json5: its router user)
            conf = zenoh.Config.from_file(args.zenoh_config)
            if args.connect:  # e.g. the router's published port on this host instead of tcp/router:7447
                conf.insert_json5("connect/endpoints", json.dumps(args.connect))
        else:
            conf = zenoh.Config()
            conf.insert_json5("mode", json.dumps(args.mode))
            conf.insert_json5("connect/endpoints", json.dumps(args.connect))
            conf.insert_json5("listen/endpoints", json.dumps([] if args.mode == "client" else args.listen))
            conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.pubs: dict[str, zenoh.Publisher] = {}
        self.decls = []

    def k(self, *chunks: str) -> str:
        return "/".join((self.prefix, *chunks))

    def owner(self, key: str):
        """Who may put ``key`` (its chunks after the fleet): the clock the clock, a robot's LCI its
        action, robot <rid> the rest of robot/<rid>/..."""
        chunks = key[len(self.prefix) + 1 :].split("/")
        if chunks[0] == "clock":
            return owned_by("clock")
        if chunks[2:] == ["action"]:
            return owned_by("lci", chunks[1])
        return owned_by("robot", chunks[1])

    def put(self, key: str, schema: str, msg: dict) -> None:
        pub = self.pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                encoding=zenoh.Encoding(f"application/json;flexmlfd.{schema}"),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            self.pubs[key] = pub
        payload = json.dumps(msg, separators=(",", ":")).encode()
        pub.put(payload, attachment=self.signing.sign(b"P", key, payload))

    def take(self, tag: str, schema: str, key: str, payload: bytes, encoding, attachment, nonce=None) -> None:
        """Check a received message (its signature, its sender, its schema name, JSON) and queue it;
        ``nonce``: a reply to our query with it."""
        why, _ = self.signing.check(b"P" if nonce is None else b"R", key, payload, attachment, self.owner(key), nonce)
        if why:
            self.drop(key, why)
            return
        if str(encoding).split(";", 1)[-1] != f"flexmlfd.{schema}":
            self.drop(key, f"encoding {encoding} is not flexmlfd.{schema}")
            return
        try:
            msg = json.loads(payload, parse_constant=not_a_number)
        except ValueError as exc:
            self.drop(key, f"not JSON: {exc}")
            return
        why = problem(schema, msg)
        if why:
            self.drop(key, f"malformed {schema}: {why}")
            return
        self.inbox.put((tag, key, msg))

    def drop(self, key: str, why: str) -> None:
        self.dropped += 1
        if self.dropped <= 10:
            say(f"dropped a message on {key}: {why}")

    def subscribe(self, key: str, tag: str, schema: str, remote_only: bool = False) -> None:
        def cb(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                self.take(
                    tag, schema, str(sample.key_expr), sample.payload.to_bytes(), sample.encoding, sample.attachment
                )

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self.decls.append(self.session.declare_subscriber(key, cb, allowed_origin=origin))

    def queryable(self, key: str, answer) -> None:
        """A plain read (a late joiner's get of this robot's passive-shared values): answered at once with
        (key, message) pairs from ``answer()``, each reply signed with its own key."""

        def cb(query: zenoh.Query) -> None:
            k = str(query.key_expr)
            why, auth = self.signing.check(b"Q", k, b"", query.attachment, lambda sender: True)  # any member reads
            if why:
                self.drop(k, f"read {why}")
                return
            for k, msg in answer():
                body = json.dumps(msg, separators=(",", ":")).encode()
                att = None if auth is None else self.signing.sign(b"R", k, body, auth[1], [auth[0]])
                query.reply(k, body, encoding=zenoh.Encoding("application/json;flexmlfd.SharedFeature"), attachment=att)

        self.decls.append(self.session.declare_queryable(key, cb))

    def get(self, key: str, tag: str, schema: str) -> None:
        nonce = secrets.token_bytes(16)  # its replies must carry it
        att = self.signing.sign(b"Q", key, b"", nonce)
        for reply in self.session.get(key, timeout=2.0, consolidation=zenoh.ConsolidationMode.NONE, attachment=att):
            s = reply.ok
            if s is not None:
                self.take(tag, schema, str(s.key_expr), s.payload.to_bytes(), s.encoding, s.attachment, nonce)

    def watch_alive(self, role: str, tag: str) -> None:
        def cb(sample: zenoh.Sample) -> None:
            self.inbox.put((tag, str(sample.key_expr).rsplit("/", 1)[-1], sample.kind == zenoh.SampleKind.PUT))

        self.decls.append(self.session.liveliness().declare_subscriber(self.k("alive", role, "*"), cb, history=True))

    def close(self) -> None:
        for d in [*self.decls, *self.pubs.values()]:
            try:
                d.undeclare()
            except Exception:
                pass
        self.session.close()


# ---------------------------------------------------------------- the robot: one tick at a time
class Robot:
    def __init__(self, args, wire: Wire, world: World, inbox: queue.SimpleQueue):
        self.args, self.wire, self.world, self.inbox = args, wire, world, inbox
        self.me, self.lockstep = args.id, args.clock == "lockstep"
        self.index = args.robots.index(args.id)
        self.mates_ids = [r for r in args.robots if r != args.id]
        self.ranges = {f["name"]: (f["min"], f["max"], f["kind"]) for f in args.features}
        self.kinds = {kind: [n for n, r in self.ranges.items() if r[2] == kind] for kind in ("private", "calculated")}
        self.clock: dict[int, dict] = {}
        self.actions: dict[int, str | None] = {}
        self.shared: dict[str, dict[str, list[tuple[int, float]]]] = {r: {} for r in self.mates_ids}
        self.versions = {r: 0 for r in self.mates_ids}  # teammates' passive-shared versions heard
        self.handovers = {r: 0 for r in self.mates_ids}  # teammates' handover counts heard (nothing changes hands here)
        self.gone: set[str] = set()
        self.lci_gone = False
        self.shared_now: dict[str, tuple[float, int, int]] = {}  # feature -> (value, tick, version)
        self.version = 0
        self.sent: tuple[int, list] = (-1, [])  # the last tick's puts, put again if the clock says it again
        self.ran: str | None = None  # the primitive run during the tick
        self.episode: int | None = None  # the episode of the last tick run
        self.new_episode = False
        self.stop = False

    # ------------------------------------------------------------ the inbox
    def take(self, item) -> None:
        tag, key, msg = item
        if tag == "clock":
            t = msg["tick"]
            if t == self.sent[0]:  # the clock says the tick just done again: put its messages again
                for k, schema, m in self.sent[1]:
                    self.wire.put(k, schema, m)
                return
            self.clock[t] = msg
        elif tag == "action":
            a = msg.get("action")
            if a is not None and a not in ACTIONS:
                self.wire.drop(key, f"unknown primitive {a!r}; holding still instead")
                a = None
            self.actions[msg["tick"]] = a
        elif tag == "shared":
            r, name = key.split("/")[3], key.rsplit("/", 1)[-1]
            v, ver = msg.get("value"), msg.get("version")
            if r in self.shared and isinstance(v, (int, float)) and math.isfinite(v) and isinstance(ver, int):
                self.versions[r] = max(self.versions[r], ver)
                self.shared[r].setdefault(name, []).append((msg["tick"], float(v)))
        elif tag == "handover":
            r = key.split("/")[3]
            if r in self.handovers and isinstance(msg.get("seq"), int):
                self.handovers[r] = max(self.handovers[r], msg["seq"])
                if msg.get("to") == self.me:
                    say(f"{r} handed over {msg.get('item')!r}; beacon homing has nothing to hand over: ignored")
        elif tag == "alive_robot":
            (self.gone.discard if msg else self.gone.add)(key)
        elif tag == "alive_lci" and key == self.me:
            self.lci_gone = not msg
        elif tag == "stop":
            self.stop = True

    def wait(self, ready, what: str, give_up_s: float = 20.0) -> bool:
        deadline = time.monotonic() + give_up_s
        while not ready():
            if self.stop:
                return False
            left = deadline - time.monotonic()
            if left <= 0:
                say(f"gave up waiting for {what} after {give_up_s:.0f} s; going on")
                return False
            try:
                self.take(self.inbox.get(timeout=min(0.5, left)))
            except queue.Empty:
                pass
        return True

    # ------------------------------------------------------------ what a tick waits for (lockstep)
    def heard(self, clk: dict, handovers: bool) -> bool:
        """Every teammate's passive-shared puts (and handovers) that its pose of t-1, relayed by the clock's
        tick t, announces. A teammate gone, or relayed at an older pose (restarting), is not waited for."""
        for r, p in clk.get("poses", {}).items():
            if r == self.me or r not in self.versions or r in self.gone or p["tick"] != clk["tick"] - 1:
                continue
            if self.versions[r] < p.get("shared_version", 0) or (
                handovers and self.handovers[r] < p.get("handovers", 0)
            ):
                return False
        return True

    def shared_at(self, r: str, tick: int) -> dict[str, float]:
        out = {}
        for name, hist in self.shared.get(r, {}).items():
            for t, v in hist:
                if t <= tick:
                    out[name] = v
        return out

    # ------------------------------------------------------------ the tick loop
    def run(self) -> int:
        while not self.clock and not self.stop:
            self.wait(lambda: bool(self.clock) or self.stop, "the clock's first tick", give_up_s=3600)
        if self.stop:
            return 0
        tick = first = min(self.clock)
        if tick > 0:
            self.rejoin(self.clock[tick])
        say(f"{self.me} joined fleet {self.args.fleet} at tick {tick} ({self.args.clock})")
        while not self.stop:
            ok = self.wait(
                lambda tick=tick: tick in self.clock or (not self.lockstep and any(t > tick for t in self.clock)),
                f"clock tick {tick}",
                give_up_s=3600,
            )
            if not ok:
                continue
            if tick not in self.clock:  # wall clock: ticks this robot never heard are gone
                tick = min(t for t in self.clock if t > tick)
            clk = self.clock[tick]
            if clk.get("stop"):
                say(f"stop at tick {tick}")
                return 0
            # the first tick of an episode: a reset, the session's first tick, or (wall clock, a reset missed)
            # a tick of another episode than the last one run
            self.new_episode = (
                clk.get("reset") or tick == 0 or (self.episode is not None and clk["episode"] != self.episode)
            )
            self.physics(clk, tick, first)
            values = self.sense(clk, tick)
            self.publish(clk, tick, values)
            self.episode = clk["episode"]
            for d in (self.clock, self.actions):
                for t in [t for t in d if t < tick - 2 and t != max(d)]:  # the latest action stays (wall clock)
                    del d[t]
            for per in self.shared.values():  # each feature's history: the value before tick - 2 and newer ones
                for name, hist in per.items():
                    if len(hist) > 8:
                        per[name] = [h for h in hist if h[0] < tick - 2][-1:] + [h for h in hist if h[0] >= tick - 2]
            tick += 1
        return 0

    def rejoin(self, clk: dict) -> None:
        """Joined a running fleet: the teammates' current passive-shared values (a get), and, if the clock
        relays a pose of this robot's (a restart), back there with its counters."""
        self.wire.get(self.wire.k("robot", "*", "state", "shared", "*"), "shared", "SharedFeature")
        while True:
            try:
                self.take(self.inbox.get_nowait())
            except queue.Empty:
                break
        own = clk.get("poses", {}).get(self.me)
        if own is not None and own["episode"] == clk["episode"] and not clk.get("reset"):
            self.world.x, self.world.y, self.world.yaw = own["x"], own["y"], own["yaw"]
            self.version = own.get("shared_version", 0)
        else:
            self.world.x, self.world.y, self.world.yaw = self.world.start_pose(self.index, clk["episode"])

    def mates(self, clk: dict) -> list[tuple[str, float, float]]:
        """Teammates where the clock's tick says they were (their poses of t-1), in this episode."""
        return [
            (r, p["x"], p["y"])
            for r, p in clk.get("poses", {}).items()
            if r != self.me and r not in self.gone and p["episode"] == clk["episode"]
        ]

    def physics(self, clk: dict, tick: int, first: int) -> None:
        self.ran = None
        if self.new_episode:
            self.world.x, self.world.y, self.world.yaw = self.world.start_pose(self.index, clk["episode"])
            return
        if self.lockstep:
            self.wait(
                lambda: (self.lci_gone or tick == first or (tick - 1) in self.actions) and self.heard(clk, True),
                f"the action and teammates' puts of tick {tick - 1}",
            )
            action = self.actions.get(tick - 1)
        else:
            action = self.actions[max(self.actions)] if self.actions else None
        prev = self.clock.get(tick - 1)
        dt = clk["time"] - prev["time"] if prev else clk["time"] / tick  # time = tick x tick_s
        self.ran = None if self.lci_gone else action
        self.world.step(self.ran, dt, [(x, y) for _, x, y in self.mates(clk)])

    def sense(self, clk: dict, tick: int) -> dict[str, float]:
        """With what teammates put at t-1, of this episode only. At an episode's first tick that is nothing
        (what they put at t-1 belongs to the episode that ended): their bodies stand at their start poses,
        and none is at a beacon yet."""
        if self.new_episode:
            bodies = [
                self.world.start_pose(j, clk["episode"])[:2]
                for j, r in enumerate(self.args.robots)
                if r != self.me and r not in self.gone
            ]
            return self.world.sense(bodies, [], [])
        poses = clk.get("poses", {})
        mine = {
            r: self.shared_at(r, tick - 1)
            for r in self.mates_ids
            if r not in self.gone and (r not in poses or poses[r]["episode"] == clk["episode"])
        }
        here = self.mates(clk)
        crowd = [(x, y, int(mine.get(r, {}).get("myBeaconID", -1))) for r, x, y in here]
        return self.world.sense(
            [(x, y) for _, x, y in here], crowd, [int(v.get("myBeaconID", -1)) for v in mine.values()]
        )

    def check(self, values: dict[str, float]) -> None:
        """A value outside its declared range is an error here, at its source: said, and exit 4."""
        for name, v in values.items():
            r = self.ranges.get(name)
            if not math.isfinite(v):
                say(f"{self.me}: feature {name!r} = {v} is not a finite number")
                raise SystemExit(4)
            if r is not None and not r[0] <= v <= r[1]:
                say(f"{self.me}: feature {name!r} = {v} is outside its declared range [{r[0]}, {r[1]}]")
                raise SystemExit(4)

    def publish(self, clk: dict, tick: int, values: dict[str, float]) -> None:
        """Passive-shared features that changed (each put a new version), then pose, private state,
        calculated state and status, all tagged with the tick."""
        self.check(values)
        w, me = self.wire, self.me
        for name in ("myBeaconID",):
            if name not in self.shared_now or self.shared_now[name][0] != values[name]:
                self.version += 1
                self.shared_now[name] = (values[name], tick, self.version)
                w.put(w.k("robot", me, "state", "shared", name), "SharedFeature", self.shared_msg(name))
        last = self.ran  # the primitive run during this tick (None: held still)
        base = {"tick": tick, "time": clk["time"]}
        out = [
            (
                w.k("robot", me, "pose"),
                "Pose",
                {
                    **base,
                    "episode": clk["episode"],
                    "x": self.world.x,
                    "y": self.world.y,
                    "yaw": self.world.yaw,
                    "radius": self.world.r,
                    "shared_version": self.version,
                    "handovers": 0,
                },
            )
        ]
        for kind in ("private", "calculated"):
            # the features of this kind its fleet's config names (--info), else every one the platform offers
            names = self.kinds[kind] or [n for n in values if kind_of(n) == kind]
            if names:
                vals = {n: values[n] for n in names}
                out.append(
                    (
                        w.k("robot", me, "state", kind),
                        "FeatureValues",
                        {**base, "values": vals, "shared_version": self.version},
                    )
                )
        status = {"tick": tick, "status": "executing" if last else "idle", "action": last, "world": {}}
        out.append((w.k("robot", me, "status"), "RobotStatus", status))
        for k, schema, m in out:
            w.put(k, schema, m)
        self.sent = (tick, out)

    def shared_msg(self, name: str) -> dict:
        v, t, ver = self.shared_now[name]
        return {"tick": t, "value": v, "version": ver}


# ---------------------------------------------------------------- arguments
def arguments(argv: list[str] | None = None):
    ap = argparse.ArgumentParser(description="A beacon-homing robot for a flexmlfd fleet (docs/robot-contract.md).")
    ap.add_argument("--info", help="the launcher's OUT/external-<id>.json: every value below, the keys too")
    ap.add_argument("--fleet", help="the fleet's name (fleet.name in its config)")
    ap.add_argument("--id", help="this robot's id (as in the fleet's config)")
    ap.add_argument("--robots", help="the fleet's robot ids, comma-separated, or their number (robot1..robotN)")
    ap.add_argument("--connect", action="append", default=[], help="a Zenoh endpoint to connect to (repeatable)")
    ap.add_argument(
        "--listen", action="append", default=[], help="a Zenoh endpoint to listen on (default tcp/127.0.0.1:0)"
    )
    ap.add_argument("--mode", choices=["peer", "client"], help="Zenoh mode (default peer)")
    ap.add_argument(
        "--zenoh-config",
        default=os.environ.get("ZENOH_CONFIG"),
        help="a Zenoh config file instead of --mode (default $ZENOH_CONFIG): a compose fleet's "
        "<secrets>/<id>.json5, with this robot's user at the router; --connect replaces its endpoints",
    )
    ap.add_argument("--keys", help=f"this robot's keyring, a JSON file (default ${KEYS_ENV}; none: nothing signed)")
    ap.add_argument("--clock", choices=["lockstep", "wall"], help="the fleet's clock.mode (default lockstep)")
    ap.add_argument("--seed", type=int, help="fleet.seed: the start poses (default 1)")
    ap.add_argument("--beacons", help='beacon positions in metres, "x,y;x,y;..." (default the shipped three)')
    ap.add_argument("--turn-rps", type=float, help="Left/Right turn rate, rad/s (world.turn_rps; default 0.6)")
    ap.add_argument("--capacity", type=int, help="robots per beacon (task.capacity; default ceil(N / 3))")
    ap.add_argument("--no-noise", action="store_true", help="exact distances and angles")
    a = ap.parse_args(argv)
    info = json.loads(open(a.info).read()) if a.info else {}
    z = info.get("zenoh", {})
    a.fleet = a.fleet or info.get("fleet")
    a.id = a.id or info.get("robot")
    robots = a.robots or info.get("robots")
    if not (a.fleet and a.id and robots):
        ap.error("give --info, or --fleet, --id and --robots")
    if isinstance(robots, str):
        robots = [f"robot{i + 1}" for i in range(int(robots))] if robots.isdigit() else robots.split(",")
    a.robots = list(robots)
    if a.id not in a.robots:
        ap.error(f"--id {a.id!r} is not one of the fleet's robots {a.robots}")
    a.connect = a.connect or z.get("connect", [])
    a.mode = a.mode or z.get("mode", "peer")
    a.listen = a.listen or z.get("listen") or ["tcp/127.0.0.1:0"]
    if a.keys:
        a.keys = json.loads(open(a.keys).read())
    elif os.environ.get(KEYS_ENV):
        a.keys = json.loads(os.environ[KEYS_ENV])
    else:
        a.keys = info.get("keys")
    if a.keys is not None and a.keys.get("me") != f"robot/{a.id}":
        ap.error(f"the keyring is {a.keys.get('me')}'s, not robot/{a.id}'s")
    a.clock = a.clock or info.get("clock", {}).get("mode", "lockstep")
    a.seed = a.seed if a.seed is not None else info.get("seed", 1)
    a.features = info.get("features", [])
    a.world = dict(info.get("world", {}))
    if a.beacons:
        a.world["beacons"] = [tuple(map(float, b.split(","))) for b in a.beacons.split(";")]
    if a.turn_rps is not None:
        a.world["turn_rps"] = a.turn_rps
    cap = a.capacity or info.get("task_params", {}).get("capacity")
    a.capacity = int(cap) if cap else -(-len(a.robots) // 3)
    return a


def main(argv: list[str] | None = None) -> int:
    args = arguments(argv)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    world = World(args.world, len(args.robots), args.capacity, args.seed, not args.no_noise, args.id)
    wire = Wire(args, inbox)
    robot = Robot(args, wire, world, inbox)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: inbox.put(("stop", "", True)))
    me, k = args.id, wire.k
    try:
        # what it listens to first, its liveliness token last: when the clock sees the token, it hears
        wire.subscribe(k("clock"), "clock", "ClockTick")
        wire.subscribe(k("robot", me, "action"), "action", "ActionCommand")
        wire.subscribe(k("robot", "*", "state", "shared", "*"), "shared", "SharedFeature", remote_only=True)
        wire.subscribe(k("robot", "*", "handover", "*"), "handover", "Handover", remote_only=True)
        wire.queryable(
            k("robot", me, "state", "shared", "*"),
            lambda: [(k("robot", me, "state", "shared", n), robot.shared_msg(n)) for n in list(robot.shared_now)],
        )
        wire.watch_alive("robot", "alive_robot")
        wire.watch_alive("lci", "alive_lci")
        token = wire.session.liveliness().declare_token(k("alive", "robot", me))
        say(
            f"{me} up: fleet {args.fleet}, {len(args.robots)} robots, {args.mode} to {args.connect}, "
            f"{'signed' if args.keys else 'unsigned'}, {args.clock} clock"
        )
        rc = robot.run()
        token.undeclare()
        return rc
    finally:
        if wire.dropped:
            say(f"{wire.dropped} messages dropped")
        wire.close()


if __name__ == "__main__":
    sys.exit(main())
