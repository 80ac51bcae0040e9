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
from fleet.bus.trust import Rejections, Signer, out_of_range, tick_ahead, vector_out_of_range
from policy_service.node import PolicyService


def test_a_signature_binds_key_payload_and_token():
    s = Signer("secret")
    sig = s.sign("k/a", b"{}")
    assert s.check("k/a", b"{}", sig) is None
    assert "not signed" in s.check("k/a", b"{}", None)
    assert "bad session signature" in s.check("k/b", b"{}", sig)  # replayed on another key
    assert "bad session signature" in s.check("k/a", b"{ }", sig)  # altered
    assert "bad session signature" in Signer("other").check("k/a", b"{}", sig)
    off = Signer(None)  # no token: nothing signed, nothing checked
    assert not off.active and off.sign("k/a", b"{}") is None and off.check("k/a", b"{}", None) is None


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
