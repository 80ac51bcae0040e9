"""A Zenoh process that is not the fleet's and tries to steer it. Prints one JSON line.

``python tests/rogue_client.py FLEET ENDPOINT [USER PASSWORD]``: a client on another host (the compose
tests) that tries to teach robot1 and change its mode without being the teacher: whether its session
opened, what it received (and how much of other robots' private state), and what each attempt was
answered.

``python tests/rogue_client.py --lockstep FLEET ENDPOINT [--token TOKEN] [--after N]``: a peer on a
running ``flexmlfd run`` (the hostile-peer test). It waits for clock tick N, then sends, well-formed
but hostile, each message of issue 17's table and more: a robot's pose with x = NaN, a TrainRequest
with a NaN point, a ClockTick with stop for the current tick, a ClockTick with reset, a TeacherTick
for tick 10^18, an LCI event in robot1's name, a demonstration for robot1, and it answers policy
queries in the policy service's name. With ``--token`` (the session's own secret: a member gone
wrong) it signs what it sends and, as such a member could, also sends what only the plausibility
checks catch: a pose, a ClockTick with stop and a TeacherTick 1000 ticks ahead of the clock, and an
event naming another robot than its key. It reports the tick it saw before and after sending, so
the test can tell the attack came while the fleet ran.
"""

import argparse
import json
import sys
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
from fleet.bus.trust import Signer  # noqa: E402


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


def lockstep_attack(argv: list[str]) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("fleet")
    ap.add_argument("endpoint")
    ap.add_argument("--token", default=None)
    ap.add_argument("--after", type=int, default=20)
    ap.add_argument("--policy", default="common")
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args(argv)
    keys = Keys(a.fleet)
    signer = Signer(a.token)
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps([a.endpoint]))
    c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    c.insert_json5("scouting/multicast/enabled", "false")
    s = zenoh.open(c)
    latest: dict = {}

    def on_clock(sample) -> None:
        try:
            m = ClockTick.model_validate_json(sample.payload.to_bytes())
        except ValueError:
            return
        prev = latest.get("tick")
        if prev is None or prev <= m.tick <= prev + 2:  # not another rogue's tick far ahead
            latest["tick"], latest["msg"] = m.tick, m

    sub = s.declare_subscriber(keys.clock(), on_clock)
    deadline = time.monotonic() + a.timeout
    while latest.get("tick", -1) < a.after and time.monotonic() < deadline:
        time.sleep(0.02)
    out: dict = {"insider": bool(a.token), "sent": [], "replies": {}}
    if "msg" not in latest:
        out["error"] = "never heard the clock"
        print(json.dumps(out), flush=True)
        return
    clk: ClockTick = latest["msg"]
    t, far = clk.tick, clk.tick + 1000
    out["tick_before"] = t

    def put(key: str, payload: bytes, encoding: str, what: str) -> None:
        s.put(key, payload, encoding=zenoh.Encoding(encoding), attachment=signer.sign(key, payload))
        out["sent"].append(what)

    def get(key: str, payload: bytes, encoding: str, what: str) -> None:
        got = []
        for r in s.get(
            key,
            payload=payload,
            encoding=zenoh.Encoding(encoding),
            attachment=signer.sign(key, payload),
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
    put(keys.pose("robot1"), *raw("Pose", pose), "pose x=NaN")
    point = {"add": [{"id": "rogue:1", "x": [float("nan")] + [0.0] * 9, "label": "Stop"}], "remove": []}
    get(keys.policy_train(a.policy), *raw("TrainRequest", point), "TrainRequest NaN")
    put(keys.teacher_tick("sim"), *raw("TeacherTick", {"tick": 10**18, "teacher": "sim"}), "TeacherTick 1e18")
    stop = {**clk.model_dump(mode="json"), "stop": True}
    qbl = None
    if a.token:  # what a member of the session could still send wrong: only the plausibility checks catch it
        put(keys.pose("robot1"), *raw("Pose", {**pose, "x": 0.0, "tick": far}), "pose far ahead")
        put(keys.teacher_tick("sim"), *raw("TeacherTick", {"tick": far, "teacher": "sim"}), "TeacherTick far ahead")
        put(keys.clock(), *raw("ClockTick", {**stop, "tick": far, "time": far * 1.0}), "ClockTick stop far ahead")
        event = {
            "robot": "robot2",
            "tick": t,
            "time": clk.time,
            "episode": clk.episode,
            "mode": "cba",
            "kind": "autonomous",
            "action": "Stop",
            "autonomous": True,
        }
        put(keys.event("robot1"), *raw("LciEvent", event), "event naming robot2 on robot1's key")
    else:  # a foreign peer: a stop or a reset for now, events, commands, and answers in others' names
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
    out["tick_after"] = latest["tick"]
    sub.undeclare()
    s.close()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--lockstep"]:
        lockstep_attack(sys.argv[2:])
    else:
        client_attempts()
