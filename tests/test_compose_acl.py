"""The generated router config really is enforced by a zenoh-python router (authentication and ACL
are in Zenoh's Rust core): a router and several clients on loopback, each its own Zenoh session."""
import json
import time

import pytest
import zenoh

from fleet.bus.keys import Keys
from fleet.bus.zconfig import free_port
from fleet.compose import Fleet, credentials, overrides
from fleet.config import load_config
from fleet.router import load_router_config
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration


@pytest.fixture
def fleet(tmp_path):
    port = free_port()
    f = Fleet(config=str(CONFIG), robots=2, secrets_dir=str(tmp_path))
    cfg = load_config(CONFIG, overrides(f))
    files = credentials(cfg, f, endpoint=f"tcp/127.0.0.1:{port}")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    conf, info = load_router_config(str(tmp_path / "router.json5"), str(tmp_path / "users.txt"),
                                    [f"tcp/127.0.0.1:{port}"])
    assert info["acl"]
    router = zenoh.open(conf)
    sessions = []

    def client(name: str):
        c = zenoh.Config.from_file(str(tmp_path / f"{name}.json5"))
        c.insert_json5("connect/timeout_ms", "5000")
        s = zenoh.open(c)
        sessions.append(s)
        return s

    yield Keys(cfg.fleet.name), client
    for s in sessions:
        s.close()
    router.close()


def wait(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not cond():
        time.sleep(0.05)
    return cond()


def test_each_writes_only_under_its_own_id_and_only_the_teacher_teaches(fleet):
    keys, client = fleet
    lci1, robot1, robot2, teacher = client("lci-robot1"), client("robot1"), client("robot2"), client("teacher")
    got: list[tuple[str, bytes]] = []
    lci1.declare_subscriber(keys.pose("*"), lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
    asked: list[str] = []

    def answer(q):
        asked.append(str(q.key_expr))
        q.reply(str(q.key_expr), b"ack")

    lci1.declare_queryable(keys.mode("robot1"), answer)
    tokens = [lci1.liveliness().declare_token(keys.alive("lci", "robot1"))]
    time.sleep(0.5)
    robot1.put(keys.pose("robot1"), b"own")
    robot2.put(keys.pose("robot1"), b"forged")  # not its id: dropped by the router
    robot2.put(keys.pose("robot2"), b"own2")
    assert wait(lambda: len(got) >= 2)
    time.sleep(0.5)
    assert sorted(got) == [(keys.pose("robot1"), b"own"), (keys.pose("robot2"), b"own2")]
    # a robot may not change an LCI's mode; the teacher may
    assert list(robot2.get(keys.mode("robot1"), payload=b"{}", timeout=2)) == [] and asked == []
    replies = [r.ok.payload.to_bytes() for r in teacher.get(keys.mode("robot1"), payload=b"{}", timeout=2) if r.ok]
    assert replies == [b"ack"] and asked == [keys.mode("robot1")]
    # liveliness: everyone sees the LCI's token; a robot cannot announce itself as another robot
    tokens.append(robot2.liveliness().declare_token(keys.alive("robot", "robot1")))
    tokens.append(robot2.liveliness().declare_token(keys.alive("robot", "robot2")))
    time.sleep(0.5)
    def alive(role):
        return {str(r.ok.key_expr) for r in teacher.liveliness().get(keys.alive(role, "*"), timeout=2) if r.ok}

    assert alive("lci") == {keys.alive("lci", "robot1")}
    assert alive("robot") == {keys.alive("robot", "robot2")}


def test_no_session_without_the_right_password(fleet, tmp_path):
    keys, client = fleet
    c = json.loads((tmp_path / "robot1.json5").read_text())
    for auth in ({"user": "robot1", "password": "wrong"}, None):
        conf = dict(c, transport={"auth": {"usrpwd": auth}} if auth else {})
        conf["connect"] = dict(c["connect"], timeout_ms=2000)
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
