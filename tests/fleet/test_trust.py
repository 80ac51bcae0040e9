"""What a process trusts in a message (fleet/bus/trust.py, fleet/bus/plausible.py, the schemas): plain logic."""

import json
import math

import pytest

from fleet.bus import plausible
from fleet.bus.messages import (
    SCHEMAS,
    ClockTick,
    FeatureValues,
    MessageError,
    PolicyQuery,
    Pose,
    TeacherTick,
    TrainPoint,
    TrainRequest,
    decode,
    encode,
)
from fleet.bus.trust import (
    KEYS_ENV,
    POLICIES_ENV,
    PUT,
    QUERY,
    REPLY,
    ROSTER_ENV,
    TOKEN_ENV,
    Keyring,
    Rejections,
    Signer,
    hkdf,
    keyring_from_env,
    out_of_range,
    owns,
    session_roster,
    tick_ahead,
    vector_out_of_range,
)
from fleet.bus.trust import child_env as trust_child_env
from policy_service.node import PolicyService

ROSTER = session_roster(["robot1", "robot2"])
POLICIES = {"robot1": "robot1", "robot2": "robot2"}


def ring(who: str, secret: str = "secret") -> Keyring:
    return Keyring.derive(secret, ROSTER, who, POLICIES)


def test_hkdf_is_rfc5869():
    # RFC 5869 test case 1 (the extract step's salt and the expand step's info as given there)
    ikm, salt, info = (
        bytes.fromhex("0b" * 22),
        bytes.fromhex("000102030405060708090a0b0c"),
        bytes.fromhex("f0f1f2f3f4f5f6f7f8f9"),
    )
    okm = "3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf34007208d5b887185865"
    assert hkdf(ikm, info, 42, salt=salt).hex() == okm


def test_a_signature_binds_sender_key_payload_and_receiver():
    robot, lci, other = Signer(ring("robot/robot1")), Signer(ring("lci/robot1")), Signer(ring("robot/robot2"))
    k = "flexmlfd/beacon/robot/robot1/state/shared/myBeaconID"
    att = robot.put(k, b"{}")
    assert lci.check(k, b"{}", att) is None and other.check(k, b"{}", att) is None  # each checks its own MAC
    assert "not signed" in lci.check(k, b"{}", None)
    assert "bad signature" in lci.check(k.replace("myBeaconID", "x"), b"{}", robot.put(k, b"{}"))  # another key
    assert "bad signature" in lci.check(k, b"{ }", robot.put(k, b"{}"))  # altered
    forged = bytearray(robot.put(k, b"{}"))
    forged[-32:-16] = b"x" * 16  # the recorder's MAC spoilt (the last but one; the clock's, last, is zeros)
    assert lci.check(k, b"{}", bytes(forged)) is None
    assert "bad signature" in Signer(ring("recorder/session")).check(k, b"{}", bytes(forged))
    assert "bad signature" in Signer(ring("lci/robot1", "another session")).check(k, b"{}", robot.put(k, b"{}"))
    # a MAC for its audience only: robot1's private state for its LCI (and the recorder), nobody else
    private = "flexmlfd/beacon/robot/robot1/state/private"
    att = robot.put(private, b"{}")
    assert (
        lci.check(private, b"{}", att) is None and Signer(ring("recorder/session")).check(private, b"{}", att) is None
    )
    assert "not addressed to lci/robot2" in Signer(ring("lci/robot2")).check(private, b"{}", att)
    assert "not addressed to clock/main" in Signer(ring("clock/main")).check(private, b"{}", att)
    off = Signer(None)  # no keys: nothing signed, nothing checked
    assert not off.active and off.put(k, b"{}") is None and off.check(k, b"{}", None) is None


def test_a_member_cannot_sign_for_another_role():
    rec = Signer(ring("recorder/session"))  # the recorder takes every put
    # robot2 holds its own keys only: whatever it puts on keys it does not own is dropped
    robot2 = Signer(ring("robot/robot2"))
    p = "flexmlfd/beacon/"
    for key in ("clock", "robot/robot1/pose", "robot/robot2/action", "lci/robot1/event", "clock/teacher/sim"):
        assert "may not put on" in rec.check(p + key, b"{}", robot2.put(p + key, b"{}")), key
    for key in ("lci/robot1/demonstration", "policy/robot1/train", "policy/robot2/query"):
        att, _ = robot2.query(p + key, b"{}")
        who = Signer(ring("policy/service" if key.startswith("policy") else "lci/robot1"))  # its queryable
        assert "may not query" in who.verify(QUERY, p + key, b"{}", att)[0], key
    assert rec.check(p + "robot/robot2/pose", b"{}", robot2.put(p + "robot/robot2/pose", b"{}")) is None
    # an LCI trains and asks its own policy only; teachers and the GUI teach
    assert owns("lci/robot1", QUERY, p + "policy/robot1/train", POLICIES) is None
    assert "may not query" in owns("lci/robot1", QUERY, p + "policy/robot2/train", POLICIES)
    assert owns("lci/robot1", QUERY, p + "policy/common/train", {"robot1": "common"}) is None
    assert owns("gui/main", QUERY, p + "lci/robot1/correction") is None
    assert owns("teacher/sim", QUERY, p + "lci/robot1/demonstration") is None
    assert owns("gui/main", PUT, p + "clock/teacher/main/episode_end") is None
    assert "may not put" in owns("gui/main", PUT, p + "clock/teacher/sim/episode_end")
    assert owns("robot/robot1", REPLY, p + "robot/robot1/state/shared/myBeaconID") is None
    assert "may not reply" in owns("robot/robot2", REPLY, p + "robot/robot1/state/shared/myBeaconID")
    assert "may not reply" in owns("lci/robot1", REPLY, p + "policy/robot1/query")
    assert owns("lci/robot2", QUERY, p + "robot/*/state/shared/*") is None  # a plain read: any member
    # a name not in the roster has no key anyone checks with
    stranger = Signer(Keyring.derive("secret", ROSTER + ("gui/rogue",), "gui/rogue"))
    assert "not a member" in rec.check(p + "robot/robot1/pose", b"{}", stranger.put(p + "robot/robot1/pose", b"{}"))


def test_a_replayed_or_older_message_is_dropped_and_a_restarted_sender_is_taken():
    now = [10**18]
    k = "flexmlfd/beacon/robot/robot1/pose"
    lci = Signer(ring("clock/main"), now=lambda: now[0])  # the clock takes every pose
    robot = Signer(ring("robot/robot1"), now=lambda: now[0])
    first, second = robot.put(k, b"1"), robot.put(k, b"2")
    assert lci.check(k, b"2", second) is None
    assert "a replay" in lci.check(k, b"2", second)  # the same again
    assert "a replay" in lci.check(k, b"1", first)  # an older one
    other = "flexmlfd/beacon/robot/robot1/status"  # numbers are per sender, windows per key
    assert lci.check(other, b"1", robot.put(other, b"1")) is None
    now[0] += 1
    restarted = Signer(ring("robot/robot1"), now=lambda: now[0])  # a later incarnation, numbering from 1
    assert lci.check(k, b"3", restarted.put(k, b"3")) is None
    assert "earlier incarnation" in lci.check(k, b"9", robot.put(k, b"9"))  # the one before the restart
    late = Signer(ring("clock/main"), now=lambda: now[0])  # a receiver that (re)started meanwhile
    now[0] += int(61e9)
    assert "s ago" in late.check(k, b"2", second)  # too old for anyone, whatever its numbers


def test_a_reply_is_bound_to_its_query():
    p = "flexmlfd/beacon/policy/robot1/"
    lci, svc = Signer(ring("lci/robot1")), Signer(ring("policy/service"))
    att, nonce = lci.query(p + "train", b"{}")
    why, auth = svc.verify(QUERY, p + "train", b"{}", att)
    assert why is None and auth.sender == "lci/robot1" and auth.nonce == nonce
    reply = svc.reply(p + "train", b"ok", auth)
    seen: set = set()
    assert lci.check_reply(p + "train", b"ok", reply, nonce, seen) is None
    assert "seen already" in lci.check_reply(p + "train", b"ok", reply, nonce, seen)
    _, nonce2 = lci.query(p + "train", b"{}")
    assert "bound to another query" in lci.check_reply(p + "train", b"ok", reply, nonce2, set())
    assert "bad signature" in Signer(ring("lci/robot2")).check_reply(p + "train", b"ok", reply, nonce, set())
    # a reply on a key its sender does not serve
    fake = Signer(ring("robot/robot1")).reply(p + "train", b"ok", auth)
    assert "may not reply" in lci.check_reply(p + "train", b"ok", fake, nonce, set())


def test_the_launcher_hands_each_child_its_own_keys_and_never_the_secret():
    env = {TOKEN_ENV: "secret", ROSTER_ENV: ",".join(ROSTER), POLICIES_ENV: '{"robot1": "robot1"}', "X": "1"}
    child = trust_child_env(env, "robot/robot2")
    assert TOKEN_ENV not in child and ROSTER_ENV not in child and child["X"] == "1"
    got = keyring_from_env("robot/robot2", child)
    assert got.me == "robot/robot2"
    assert got.key == ring("robot/robot2").key and "secret" not in child[KEYS_ENV]
    assert got.verify == ring("robot/robot2").verify and got.policies == {"robot1": "robot1"}
    with pytest.raises(ValueError, match="holds the keys of robot/robot2"):
        keyring_from_env("clock/main", child)
    assert trust_child_env({"X": "1"}, "robot/robot2") == {"X": "1"}  # no secret: nothing signed


def test_rejections_are_rate_limited_per_key_and_counted():
    now = [0.0]
    r = Rejections(first=3, every_s=10.0, max_keys=2, clock=lambda: now[0])
    lines = [r.note("k1", f"why {i}") for i in range(100)]
    assert [len(x) for x in lines[:3]] == [1, 1, 1] and not any(lines[3:])
    assert "why 0" in lines[0][0] and "a count every 10 s" in lines[2][0]
    now[0] = 10.5
    (line,) = r.note("k1", "later")
    assert "98 more on k1" in line and "later" in line
    assert r.note("k2", "x") and r.note("k3", "y") == ["rejected k3: y"]  # pooled, still logged
    assert "(other keys)" in r.per_key
    r.note("k1", "again")
    assert r.flush() == ["1 more on k1 since the last report (latest: again)"] and r.flush() == []
    r.note("k9", "nope", "refused")
    assert r.summary().startswith("104 messages rejected, 1 commands refused")


def test_ranges_and_ticks():
    ranges = {"d": (0.0, 4000.0), "a": (-1.8, 1.8)}
    assert out_of_range({"d": 4000.0, "a": -1.8, "unknown": 9.0}, ranges) is None
    assert "outside its declared range" in out_of_range({"d": 4000.5}, ranges)
    assert "not a finite number" in out_of_range({"a": math.nan}, ranges)
    assert vector_out_of_range([1.0, 2.0], [0, 0], [2, 2]) is None
    assert "element 1" in vector_out_of_range([1.0, 3.0], [0, 0], [2, 2])
    assert "not a finite" in vector_out_of_range([math.inf, 0.0], [0, 0], [2, 2])
    assert "has 1 features" in vector_out_of_range([1.0], [0, 0], [2, 2])
    assert tick_ahead(5, 4, 1) is None and tick_ahead(6, 4, 1) and tick_ahead(10**6, None, 0) is None


def pose(tick=3, **kw):
    return Pose(
        **{"tick": tick, "time": float(tick), "episode": 0, "x": 0.0, "y": 0.0, "yaw": 0.0, "radius": 0.12, **kw}
    )


def test_every_number_is_finite_on_receipt_and_when_built():
    bad = {
        "Pose": {"tick": 1, "time": 1.0, "episode": 0, "x": math.nan, "y": 0, "yaw": 0, "radius": 0.1},
        "FeatureValues": {"tick": 1, "time": 1.0, "values": {"a": math.inf}},
        "TrainRequest": {"add": [{"id": "p", "x": [math.nan], "label": "Stop"}]},
        "PolicyQuery": {"states": [[0.0, -math.inf]]},
        "TeacherTick": {"tick": 10**18, "teacher": "sim"},
        "ClockTick": {"tick": 1, "time": 1e300, "episode": 0},
    }
    for name, body in bad.items():
        payload = json.dumps(body).encode()  # NaN / Infinity as a careless peer writes them
        with pytest.raises(MessageError):
            decode(payload, f"application/json;flexmlfd.{name}", SCHEMAS[f"flexmlfd.{name}"], "k")
    with pytest.raises(ValueError):
        TrainPoint(id="p", x=[math.nan], label="Stop")
    # relaying: a pose that went bad after it was checked cannot go out inside the clock's tick
    p = pose()
    p.x = math.nan
    with pytest.raises(ValueError):
        ClockTick(tick=4, time=4.0, episode=0, poses={"robot1": p})
    good = ClockTick(tick=4, time=4.0, episode=0, poses={"robot1": pose()})
    assert decode(encode(good), good.encoding(), ClockTick, "k") == good


def test_every_scalar_number_of_every_schema_has_bounds():
    """Numbers in lists and maps (feature values, state vectors) are finite by the schema and checked
    against their declared ranges by the receiver, who knows the config; every other number is bounded."""
    unbounded = []
    for name, model in SCHEMAS.items():
        schema = model.model_json_schema()
        defs = schema.get("$defs", {})
        for m_name, m in [(name, schema), *defs.items()]:
            for field, prop in m.get("properties", {}).items():
                for v in prop.get("anyOf", [prop]):
                    if v.get("type") in ("integer", "number"):
                        lo = "minimum" in v or "exclusiveMinimum" in v
                        hi = "maximum" in v or "exclusiveMaximum" in v
                        if not (lo and hi):
                            unbounded.append(f"{m_name}.{field}")
    assert sorted(set(unbounded)) == ["flexmlfd.SharedFeature.value"]  # a feature value: its declared range


def test_plausible_for_the_clock():
    ids = ["robot1", "robot2"]
    ev = type("E", (), {"robot": "robot1", "tick": 5})()
    assert plausible.for_clock("event", ev, "robot1", 5, ids) is None
    assert "ahead" in plausible.for_clock("event", ev, "robot1", 4, ids)
    assert "names robot 'robot1'" in plausible.for_clock("event", ev, "robot2", 5, ids)
    assert "not in this fleet" in plausible.for_clock("pose", pose(5), "robot9", 5, ids)
    assert "not yet run" in plausible.for_clock("teacher", TeacherTick(tick=6, teacher="sim"), "", 5, ids)
    assert plausible.for_clock("teacher", TeacherTick(tick=5, teacher="sim"), "", 5, ids) is None


def test_plausible_for_an_lci_and_the_teacher():
    r = {"d": (0.0, 10.0)}
    clk = ClockTick(tick=8, time=8.0, episode=0)
    assert plausible.for_lci("clock", clk, 6, 7, True, r) is None  # the next tick
    assert "ahead" in plausible.for_lci("clock", ClockTick(tick=9, time=9.0, episode=0), 6, 7, True, r)
    assert plausible.for_lci("clock", ClockTick(tick=900, time=9.0, episode=0), 6, 7, False, r) is None  # wall
    assert plausible.for_lci("clock", clk, None, None, True, r) is None  # joining: anything goes
    fv = FeatureValues(tick=7, time=7.0, values={"d": 11.0})
    assert "declared range" in plausible.for_lci("private", fv, 6, 7, True, r)
    assert "ahead" in plausible.for_lci("private", FeatureValues(tick=9, time=9.0, values={"d": 1.0}), 6, 7, True, r)
    done = TeacherTick(tick=7, teacher="sim")
    assert "not yet run" in plausible.for_lci("teacher_done", done, 6, 7, True, r)
    assert plausible.for_lci("teacher_done", done, 7, 7, True, r) is None
    assert "before this LCI" in plausible.for_lci("teacher_done", done, None, None, True, r)
    assert plausible.shared_value("d", 10.0, r) is None and plausible.shared_value("d", -1.0, r)
    assert plausible.for_teacher("clock", clk, None, 6, 7, True) is None
    assert "ahead" in plausible.for_teacher("clock", ClockTick(tick=9, time=9.0, episode=0), None, 6, 8, True)
    ev = type("E", (), {"robot": "robot2", "tick": 8})()
    assert "names robot" in plausible.for_teacher("event", ev, "robot1", 6, 7, True)


def test_a_bad_train_point_never_reaches_a_dataset(cfg):
    svc = PolicyService(cfg)
    pid = sorted(svc.pids)[0]
    ds = svc.datasets[pid]
    good = TrainPoint(id="a", x=[100.0, 0.0] * 3 + [-1.0, 0.0, 0.0, 0.0], label="Stop")
    nan = TrainPoint.model_construct(id="b", x=[math.nan] * 10, label="Stop")  # past the schema
    far = TrainPoint(id="c", x=[1e6] * 10, label="Stop")
    label = TrainPoint(id="d", x=list(good.x), label="Fly")
    for bad in (nan, far, label):
        with pytest.raises(ValueError):
            svc.apply(pid, TrainRequest.model_construct(add=[good, bad], remove=[]))
        assert ds.points == {} and ds.version == 0  # all or nothing
    with pytest.raises(ValueError, match="declared range"):
        svc.answer(pid, PolicyQuery(states=[[1e6] * 10]))
    svc.apply(pid, TrainRequest(add=[good]))
    assert set(ds.points) == {"a"}


def test_a_duplicate_stale_or_reordered_train_request_changes_nothing(cfg):
    svc = PolicyService(cfg)
    pid = sorted(svc.pids)[0]
    ds = svc.datasets[pid]

    def req(n: int, *ids: str, remove=()) -> TrainRequest:
        add = [TrainPoint(id=i, x=[100.0, 0.0] * 3 + [-1.0, 0.0, 0.0, 0.0], label="Stop") for i in ids]
        return TrainRequest(add=add, remove=list(remove), source="robot1", extends=n)

    first, second, undo = req(0, "a", "b"), req(1, "c"), req(2, remove=["a"])
    # an LCI's requests as sent: each extends the ones before
    for r in (first, second, undo):
        assert not svc.stale(pid, r, "lci/robot1")
        svc.apply(pid, r)
    after = (dict(ds.points), ds.version, svc.source_version(pid, "robot1"))
    assert set(after[0]) == {"b", "c"} and after[2] == 3
    # the same again, in any order: stale, so nothing is applied (the undone point does not come back)
    for r in (second, first, undo, first):
        assert svc.stale(pid, r, "lci/robot1")
    assert (dict(ds.points), ds.version, svc.source_version(pid, "robot1")) == after
    # one that extends requests this service never took (it restarted, or one was lost): refused
    with pytest.raises(ValueError, match="resend from 3"):
        svc.stale(pid, req(5, "z"), "lci/robot1")
    # in another's name: refused, whoever signed it
    with pytest.raises(ValueError, match="signed by lci/robot2"):
        svc.stale(pid, req(3, "z"), "lci/robot2")
    # a restarted service holds nothing: an LCI's next request is refused with the version to resend from
    fresh = PolicyService(cfg)
    with pytest.raises(ValueError, match="resend from 0"):
        fresh.stale(pid, req(3, "b", "c"), "lci/robot1")
    assert not fresh.stale(pid, req(0, "b", "c"), "lci/robot1")
