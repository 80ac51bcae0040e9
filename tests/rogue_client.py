"""A Zenoh process that is not the fleet's (or is a member gone wrong) and tries to steer it. Prints
one JSON line.

``python tests/rogue_client.py FLEET ENDPOINT [USER PASSWORD] [--cert PEM --key PEM --ca PEM]``: a client
on another host (the compose tests) that tries to teach robot1 and change its mode without being the
teacher: whether its session opened, what it received (and how much of other robots' private state),
and what each attempt was answered.

``python tests/rogue_client.py --lockstep FLEET ENDPOINT [--keys KEYRING] [--after N]``: a peer on a
running ``flexmlfd run`` (the hostile-peer test). It waits for clock tick N, then sends, well-formed
but hostile, each message of issue 17's table and more: a robot's pose with x = NaN, a TrainRequest
with a NaN point, a ClockTick with stop for the current tick, a ClockTick with reset, a TeacherTick
for tick 10^18, an LCI event in robot1's name, a demonstration for robot1, and it answers policy
queries in the policy service's name. With ``--keys`` (a member's own keyring, JSON: a member gone
wrong, e.g. robot2's) it signs what it sends with that member's keys, for other roles' keys: the
clock's stop, robot1's pose, robot1's LCI's event, the teacher's done, robot2's own action (its LCI's
key), a demonstration for robot1 and a train request; and a NaN pose on its own key.

``python tests/rogue_client.py --replay FLEET ENDPOINT [--record-from A --record-to B --at C]``: a
foreign peer that records every put it hears and every query that reaches its queryable on
``flexmlfd/<fleet>/**`` (it never replies to them) from tick A to B, then at tick C sends every put
again unchanged, every query again in reverse order (recording the replies), and for a few seconds
answers the fleet's queries with those recorded replies (issue 26's attack).

``python tests/rogue_client.py --reorder-train FLEET ENDPOINT --keys KEYRING [--at C]``: a member gone
wrong holding an LCI's keyring (robot1's): it hears that LCI's train requests (its queryable on
``policy/*/train``, never replying), and at tick C, right after one of them, sends the two before it
again, in reverse order, signed afresh in that LCI's own incarnation with the next numbers (so they
pass every freshness check): a reordered, duplicated train sequence only the dataset versions catch.

Every mode reports the tick it saw before and after sending, so a test can tell the attack came while
the fleet ran.
"""

import argparse
import itertools
import json
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

from fleet.bus.keys import Keys  # noqa: E402
from fleet.bus.messages import (  # noqa: E402
    ActionCommand,
    ClockTick,
    Demonstration,
    ModeChange,
    PolicyAnswer,
    PolicyReply,
    Thresholds,
    encode,
)
from fleet.bus.trust import Keyring, Signer, parse  # noqa: E402


def client_attempts() -> None:
    fleet, endpoint, *cred = sys.argv[1:]
    keys = Keys(fleet)
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("connect/timeout_ms", "5000")
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("scouting/multicast/enabled", "false")
    if cred:
        c.insert_json5("transport/auth/usrpwd/user", json.dumps(cred[0]))
        c.insert_json5("transport/auth/usrpwd/password", json.dumps(cred[1]))
    out: dict = {"user": cred[0] if cred else None}
    try:
        s = zenoh.open(c)
    except Exception as exc:  # refused: wrong or no credentials
        out.update(opened=False, error=str(exc)[:200])
        print(json.dumps(out), flush=True)
        return
    out["opened"] = True
    seen: list[str] = []
    sub = s.declare_subscriber(keys.all(), lambda sample: seen.append(str(sample.key_expr)))
    replies = {}
    for key, msg in (
        (keys.demonstration("robot1"), Demonstration(action="Stop", teacher="rogue")),
        (keys.mode("robot1"), ModeChange(mode="manual", teacher="rogue")),
    ):
        got = []
        for r in s.get(key, payload=encode(msg), encoding=zenoh.Encoding(msg.encoding()), timeout=3):
            got.append(r.ok.payload.to_string() if r.ok is not None else f"error: {r.err.payload.to_string()}")
        replies[key] = got
    for tick in range(5):
        s.put(
            keys.action("robot1"),
            encode(ActionCommand(tick=tick, action="Forward")),
            encoding=zenoh.Encoding(ActionCommand.encoding()),
        )
    time.sleep(1.0)
    sub.undeclare()
    s.close()
    me = cred[0] if cred else None
    others_private = (
        [k for k in seen if k.endswith("/state/private") and k != keys.state(me, "private")]
        if me
        else [k for k in seen if k.endswith("/state/private")]
    )
    out.update(replies=replies, received=len(seen), others_private=len(others_private))
    print(json.dumps(out), flush=True)


def raw(schema: str, body: dict) -> tuple[bytes, str]:
    """A payload built by hand (json.dumps writes NaN as the bare word NaN, as a careless peer would)."""
    return json.dumps(body).encode(), f"application/json;flexmlfd.{schema}"


def peer(endpoint: str):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    c.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(c)


def keyring(text: str | None) -> Keyring | None:
    if not text:
        return None
    return Keyring.from_json(Path(text).read_text() if not text.lstrip().startswith("{") else text)


class ClockWatch:
    """The latest clock tick heard (a rogue's own replayed ticks, far behind, do not count)."""

    def __init__(self, s, keys: Keys):
        self.tick, self.msg = -1, None
        self.sub = s.declare_subscriber(keys.clock(), self.on)

    def on(self, sample) -> None:
        try:
            m = ClockTick.model_validate_json(sample.payload.to_bytes())
        except ValueError:
            return
        if self.msg is None or self.tick <= m.tick <= self.tick + 2:  # not another rogue's tick far ahead
            self.tick, self.msg = m.tick, m

    def wait(self, tick: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while self.tick < tick and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.tick >= tick


def att_bytes(a) -> bytes | None:
    return a.to_bytes() if a is not None else None


def lockstep_attack(argv: list[str]) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("fleet")
    ap.add_argument("endpoint")
    ap.add_argument("--keys", default=None, help="a member's keyring (JSON text or a file): sign with it")
    ap.add_argument("--after", type=int, default=20)
    ap.add_argument("--policy", default="common")
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args(argv)
    keys = Keys(a.fleet)
    ring = keyring(a.keys)
    signer = Signer(ring)
    s = peer(a.endpoint)
    clock = ClockWatch(s, keys)
    clock.wait(a.after, a.timeout)
    out: dict = {"insider": ring.me if ring else None, "sent": [], "replies": {}}
    if clock.msg is None:
        out["error"] = "never heard the clock"
        print(json.dumps(out), flush=True)
        return
    clk: ClockTick = clock.msg
    t = clk.tick
    out["tick_before"] = t

    def put(key: str, payload: bytes, encoding: str, what: str) -> None:
        s.put(key, payload, encoding=zenoh.Encoding(encoding), attachment=signer.put(key, payload))
        out["sent"].append(what)

    def get(key: str, payload: bytes, encoding: str, what: str) -> None:
        got = []
        for r in s.get(
            key,
            payload=payload,
            encoding=zenoh.Encoding(encoding),
            attachment=signer.query(key, payload)[0],
            timeout=5,
            consolidation=zenoh.ConsolidationMode.NONE,
        ):
            got.append(r.ok.payload.to_string() if r.ok is not None else f"error: {r.err.payload.to_string()}")
        out["sent"].append(what)
        out["replies"][what] = got

    pose = {
        "tick": t,
        "time": clk.time,
        "episode": clk.episode,
        "x": float("nan"),
        "y": 0.0,
        "yaw": 0.0,
        "radius": 0.12,
    }
    point = {"add": [{"id": "rogue:1", "x": [float("nan")] + [0.0] * 9, "label": "Stop"}], "remove": []}
    stop = {**clk.model_dump(mode="json"), "stop": True}
    qbl = None
    if ring:  # a member gone wrong: its own keys, for keys it does not own (and a NaN on its own)
        me = ring.me.partition("/")[2]
        put(keys.pose(me), *raw("Pose", pose), "pose x=NaN on its own key")
        put(keys.clock(), *raw("ClockTick", stop), "ClockTick stop")
        put(keys.pose("robot1"), *raw("Pose", {**pose, "x": 0.0}), "robot1's pose")
        put(keys.teacher_tick("sim"), *raw("TeacherTick", {"tick": t, "teacher": "sim"}), "the teacher's done")
        put(keys.action(me), *raw("ActionCommand", {"tick": t, "action": "Forward"}), "its own action (its LCI's key)")
        event = {
            "robot": "robot1",
            "tick": t,
            "time": clk.time,
            "episode": clk.episode,
            "mode": "cba",
            "kind": "autonomous",
            "action": "Stop",
            "autonomous": True,
        }
        put(keys.event("robot1"), *raw("LciEvent", event), "an event on robot1's LCI's key")
        get(
            keys.demonstration("robot1"),
            *raw("Demonstration", {"action": "Stop", "teacher": "sim"}),
            "Demonstration for robot1",
        )
        ok_point = {"add": [{"id": "rogue:2", "x": [100.0, 0.0] * 3 + [-1.0, 0.0, 0.0, 0.0], "label": "Stop"}]}
        get(keys.policy_train(a.policy), *raw("TrainRequest", ok_point), "TrainRequest")
    else:  # a foreign peer: a stop or a reset for now, events, commands, and answers in others' names
        put(keys.pose("robot1"), *raw("Pose", pose), "pose x=NaN")
        get(keys.policy_train(a.policy), *raw("TrainRequest", point), "TrainRequest NaN")
        put(keys.teacher_tick("sim"), *raw("TeacherTick", {"tick": 10**18, "teacher": "sim"}), "TeacherTick 1e18")
        put(keys.clock(), *raw("ClockTick", stop), "ClockTick stop, current tick")
        put(
            keys.clock(),
            *raw("ClockTick", {**clk.model_dump(mode="json"), "tick": t + 1, "reset": True}),
            "ClockTick reset",
        )
        event = {
            "robot": "robot1",
            "tick": t,
            "time": clk.time,
            "episode": clk.episode,
            "mode": "cba",
            "kind": "request",
            "pending": True,
            "request_id": 999,
        }
        put(keys.event("robot1"), *raw("LciEvent", event), "event in robot1's name")
        get(
            keys.demonstration("robot1"),
            *raw("Demonstration", {"action": "Stop", "teacher": "rogue"}),
            "Demonstration for robot1",
        )
        # answer policy queries in the policy service's name: "act autonomously, Forward"
        fake = encode(
            PolicyReply(
                answers=[PolicyAnswer(action="Forward", confidence=1.0, nn_distance=0.0, autonomous=True)],
                thresholds=Thresholds(confidence={"Forward": 0.0}, distance=1.0),
                points=99,
                version=10**6,
            )
        )

        def on_query(q) -> None:
            q.reply(str(q.key_expr), fake, encoding=zenoh.Encoding(PolicyReply.encoding()))
            out["policy_queries_answered"] = out.get("policy_queries_answered", 0) + 1

        qbl = s.declare_queryable(keys.policy_query("*"), on_query)
        out["sent"].append("answers to policy queries")
    time.sleep(1.5)  # keep answering policy queries meanwhile
    if qbl is not None:
        qbl.undeclare()
    out["tick_after"] = clock.tick
    clock.sub.undeclare()
    s.close()
    print(json.dumps(out), flush=True)


def replay_attack(argv: list[str]) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("fleet")
    ap.add_argument("endpoint")
    ap.add_argument("--record-from", type=int, default=5)
    ap.add_argument("--record-to", type=int, default=40)
    ap.add_argument("--at", type=int, default=61)
    ap.add_argument("--answer-s", type=float, default=3.0, help="how long to answer queries with old replies")
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args(argv)
    keys = Keys(a.fleet)
    s = peer(a.endpoint)
    clock = ClockWatch(s, keys)
    puts: list = []  # (key, payload, encoding, attachment) as heard
    queries: list = []
    old_replies: dict[str, list] = {}  # query key -> replies got to the replayed queries
    out: dict = {"answered": 0}
    phase = {"now": "wait"}
    lock = threading.Lock()

    def recording() -> bool:
        return phase["now"] == "wait" and a.record_from <= clock.tick <= a.record_to

    def on_sample(sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT and recording():
            puts.append(
                (str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), att_bytes(sample.attachment))
            )

    def on_query(q) -> None:
        k = str(q.key_expr)
        if recording():
            body = q.payload.to_bytes() if q.payload is not None else None
            queries.append((k, body, str(q.encoding), att_bytes(q.attachment)))
        elif phase["now"] == "answer":
            for rk, body, enc, att in old_replies.get(k, []):
                q.reply(rk, body, encoding=zenoh.Encoding(enc), attachment=att)
                with lock:
                    out["answered"] += 1
        # never a reply of its own: the query is dropped here (Zenoh then tells the querier it is done)

    sub = s.declare_subscriber(keys.all(), on_sample)
    qbl = s.declare_queryable(keys.all(), on_query)
    if not clock.wait(a.at, a.timeout):
        out["error"] = f"the clock never reached tick {a.at} (at {clock.tick})"
        print(json.dumps(out), flush=True)
        return
    phase["now"] = "replay"
    out["tick_before"] = clock.tick
    for k, body, enc, att in puts:  # every put again, unchanged
        s.put(k, body, encoding=zenoh.Encoding(enc), attachment=att)
    pending = []
    for k, body, enc, att in reversed(queries):  # every query again, the train sequence reordered
        kw = {"payload": body, "encoding": zenoh.Encoding(enc)} if body is not None else {}
        pending.append((k, s.get(k, attachment=att, timeout=5, consolidation=zenoh.ConsolidationMode.NONE, **kw)))
    answers: dict[str, list] = {}
    for k, replies in pending:
        for r in replies:
            if r.ok is None:
                answers.setdefault(k, []).append("error: " + r.err.payload.to_string())
                continue
            got = (str(r.ok.key_expr), r.ok.payload.to_bytes(), str(r.ok.encoding), att_bytes(r.ok.attachment))
            old_replies.setdefault(k, []).append(got)
            answers.setdefault(k, []).append(r.ok.payload.to_string())
    phase["now"] = "answer"  # the fleet's next queries get the old replies too
    time.sleep(a.answer_s)
    phase["now"] = "done"
    out.update(
        puts=len(puts),
        put_keys=sorted({k.split("/", 2)[2] for k, *_ in puts}),
        queries=len(queries),
        query_keys=sorted({k.split("/", 2)[2] for k, *_ in queries}),
        replies=answers,
        tick_after=clock.tick,
    )
    qbl.undeclare()
    sub.undeclare()
    clock.sub.undeclare()
    s.close()
    print(json.dumps(out), flush=True)


def reorder_train(argv: list[str]) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("fleet")
    ap.add_argument("endpoint")
    ap.add_argument("--keys", required=True, help="an LCI's keyring (JSON text or a file)")
    ap.add_argument("--at", type=int, default=61)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args(argv)
    keys, ring = Keys(a.fleet), keyring(a.keys)
    s = peer(a.endpoint)
    clock = ClockWatch(s, keys)
    heard: list = []  # (key, payload, header) of the LCI's train requests, as they reached us
    fresh = threading.Event()

    def on_query(q) -> None:
        got = parse(att_bytes(q.attachment) or b"")
        if not isinstance(got, str) and got[0].sender == ring.me and q.payload is not None:
            heard.append((str(q.key_expr), q.payload.to_bytes(), got[0]))
            if clock.tick >= a.at and len(heard) >= 3:
                fresh.set()

    qbl = s.declare_queryable(keys.policy_train("*"), on_query)
    out: dict = {"insider": ring.me, "replies": []}
    clock.wait(a.at, a.timeout)
    if not fresh.wait(a.timeout):  # right after one of the LCI's own: the next numbers are free
        out["error"] = f"heard {len(heard)} train requests of {ring.me}"
        print(json.dumps(out), flush=True)
        return
    out["tick_before"] = clock.tick
    # the two before the LCI's latest (the service took both before it answered them, and the LCI sent
    # its latest only after that answer), numbered after the latest
    (k1, b1, _), (k2, b2, _), (_, _, last) = heard[-3], heard[-2], heard[-1]
    signer = Signer(ring)
    signer.incarnation = last.incarnation  # as that LCI itself: its incarnation, numbers after its last
    signer._seq = itertools.count(last.seq + 1)
    for k, body in ((k2, b2), (k1, b1)):  # again, in reverse order
        att, _nonce = signer.query(k, body)
        for r in s.get(
            k,
            payload=body,
            encoding=zenoh.Encoding("application/json;flexmlfd.TrainRequest"),
            attachment=att,
            timeout=5,
            consolidation=zenoh.ConsolidationMode.NONE,
        ):
            out["replies"].append(
                r.ok.payload.to_string() if r.ok is not None else "error: " + r.err.payload.to_string()
            )
    out["sent"] = [json.loads(b2).get("extends"), json.loads(b1).get("extends")]
    out["tick_after"] = clock.tick
    qbl.undeclare()
    clock.sub.undeclare()
    s.close()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    modes = {"--lockstep": lockstep_attack, "--replay": replay_attack, "--reorder-train": reorder_train}
    if sys.argv[1:2] and sys.argv[1] in modes:
        modes[sys.argv[1]](sys.argv[2:])
    else:
        client_attempts()
