"""The generated router config really is enforced by a zenoh-python router (authentication and ACL
are in Zenoh's Rust core): a router and several clients on loopback, each its own Zenoh session."""

import json
import time

import pytest
import zenoh

from fleet.bus.keys import Keys
from fleet.bus.zconfig import free_port
from fleet.config import load_config
from fleet.deploy.compose import Fleet, credentials, overrides
from fleet.deploy.router import load_router_config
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
    conf, info = load_router_config(
        str(tmp_path / "router.json5"), str(tmp_path / "users.txt"), [f"tcp/127.0.0.1:{port}"]
    )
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


def test_private_state_reaches_only_its_robots_lci(fleet):
    """DESIGN.md: private features never leave the robot-LCI pair (and the session recorder); behind a
    router the ACL enforces it for reads. Every other member still reads everything else."""
    keys, client = fleet
    robot1 = client("robot1")
    readers = {name: client(name) for name in ("lci-robot1", "lci-robot2", "robot2", "teacher", "clock", "policy")}
    got: dict[str, list[str]] = {name: [] for name in readers}
    for name, s in readers.items():
        s.declare_subscriber(keys.all(), lambda smp, n=name: got[n].append(str(smp.key_expr)))
    time.sleep(0.5)
    robot1.put(keys.state("robot1", "private"), b"{}")
    robot1.put(keys.state("robot1", "calculated"), b"{}")
    robot1.put(keys.pose("robot1"), b"{}")
    assert wait(lambda: all(keys.pose("robot1") in g for g in got.values()))
    time.sleep(0.3)
    private = keys.state("robot1", "private")
    assert private in got["lci-robot1"]
    assert {n for n, g in got.items() if private in g} == {"lci-robot1"}, got
    assert all(keys.state("robot1", "calculated") in g for g in got.values())


def test_the_public_keys_cover_every_key_but_private_state():
    """The read fence lists what is public; a key added to fleet.bus.keys and not listed would silently
    not reach anyone behind a router, so every key of every kind is checked against the list."""
    keys = Keys("f")
    public = [zenoh.KeyExpr(k) for k in keys.public()]
    samples = [
        keys.shared("r1", "myBeaconID"),
        keys.state("r1", "calculated"),
        keys.pose("r1"),
        keys.handover("r1", "r2"),
        keys.action("r1"),
        keys.status("r1"),
        keys.request("r1"),
        keys.demonstration("r1"),
        keys.correction("r1"),
        keys.undo("r1"),
        keys.mode("r1"),
        keys.event("r1"),
        keys.policy_query("common"),
        keys.policy_train("r1"),
        keys.policy_model("common"),
        keys.clock(),
        keys.teacher_tick("sim"),
        keys.episode_end("main"),
        keys.alive("robot", "r1"),
    ]
    methods = {m for m in dir(Keys) if not m.startswith("_") and callable(getattr(Keys, m))}
    # what is no key of its own: parsing, and the wildcard groups the ACL names (commands, robot_tree)
    assert methods - {
        "all",
        "parse",
        "robot_of",
        "rebase",
        "kind_of",
        "public",
        "state",
        "private_any",
        "shared_any",
        "commands",
        "robot_tree",
    } == {
        "shared",
        "pose",
        "handover",
        "action",
        "status",
        "request",
        "demonstration",
        "correction",
        "undo",
        "mode",
        "event",
        "policy_query",
        "policy_train",
        "policy_model",
        "clock",
        "teacher_tick",
        "episode_end",
        "alive",
    }, "a new key: add it to the samples and Keys.public"
    for key in samples:
        assert any(p.includes(zenoh.KeyExpr(key)) for p in public), key
    assert not any(p.intersects(zenoh.KeyExpr(keys.state("r1", "private"))) for p in public)


def test_over_tls_members_talk_and_a_plain_tcp_client_gets_nothing(tmp_path):
    """`flexmlfd credentials --tls`: the router listens on TLS only, with a certificate a fresh CA signed
    for the endpoint's host; the clients trust that CA alone."""
    import stat

    from fleet.deploy.compose import write_credentials

    port = free_port()
    f = Fleet(config=str(CONFIG), robots=1, secrets_dir=str(tmp_path))
    cfg = load_config(CONFIG, overrides(f))
    paths = write_credentials(credentials(cfg, f, endpoint=f"tcp/127.0.0.1:{port}", tls=True), tmp_path)
    assert stat.S_IMODE((tmp_path / "router.json5").stat().st_mode) == 0o600 and paths  # it holds a private key
    lci = json.loads((tmp_path / "lci-robot1.json5").read_text())
    assert lci["connect"]["endpoints"] == [f"tls/127.0.0.1:{port}"]
    assert "root_ca_certificate_base64" in lci["transport"]["link"]["tls"]
    conf, _info = load_router_config(
        str(tmp_path / "router.json5"), str(tmp_path / "users.txt"), [f"tls/127.0.0.1:{port}"]
    )
    router = zenoh.open(conf)
    sessions = []
    try:

        def client(name: str, **change):
            c = json.loads((tmp_path / f"{name}.json5").read_text())
            c["connect"] = dict(c["connect"], timeout_ms=3000, **change)
            s = zenoh.open(zenoh.Config.from_json5(json.dumps(c)))
            sessions.append(s)
            return s

        keys = Keys(cfg.fleet.name)
        robot1, lci1 = client("robot1"), client("lci-robot1")
        got: list[str] = []
        lci1.declare_subscriber(keys.state("robot1", "private"), lambda s: got.append(s.payload.to_string()))
        time.sleep(0.5)
        robot1.put(keys.state("robot1", "private"), "over tls")
        assert wait(lambda: got == ["over tls"])
        with pytest.raises(zenoh.ZError):  # the right password, but plain TCP: no session
            client("robot1", endpoints=[f"tcp/127.0.0.1:{port}"])
    finally:
        for s in sessions:
            s.close()
        router.close()
