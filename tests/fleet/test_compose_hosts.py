"""A compose file run without Docker: every service's command as a real process on its own "host" (a
Linux network namespace with its own address on a bridge), through the real router (zenoh-python in
router mode) with usrpwd authentication and access control. Needs root (`ip netns`)."""

import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import yaml

from fleet.config import SHIPPED, load_config
from fleet.deploy.compose import Fleet, compose_file, credentials, dump, overrides, write_credentials
from fleet.logs.reader import read_mcap, session_summary
from lci.log import read_log
from tests.compose_hosts import Hosts, healthcheck, restart_by_policy, run_services
from tests.conftest import CONFIG, ROOT
from tests.fleet.test_compose_file import schema_errors

pytestmark = pytest.mark.integration


@pytest.fixture
def hosts(request):
    if os.geteuid() != 0:
        pytest.fail("these tests make network namespaces: run them as root")
    made: list[Hosts] = []

    def make(tag: str) -> Hosts:
        h = Hosts(tag)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def generate(tmp: Path, tls: bool = False, **kw) -> tuple[dict, Fleet]:
    """Write credentials and a compose file for a fleet into ``tmp``, as a user would; read it back."""
    f = Fleet(config=str(CONFIG), secrets_dir=str(tmp / "secrets"), **kw)
    cfg = load_config(CONFIG, overrides(f))
    write_credentials(credentials(cfg, f, tls=tls), tmp / "secrets")
    (tmp / "docker-compose.yml").write_text(dump(compose_file(cfg, f), f))
    doc = yaml.safe_load((tmp / "docker-compose.yml").read_text())
    assert schema_errors(doc) == []
    return doc, f


def wait_for(what: str, cond, timeout: float, procs: dict | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        for n, p in (procs or {}).items():
            assert p.poll() is None or n == "clock", f"{n} exited with {p.returncode} while waiting for {what}"
        time.sleep(0.3)
    raise AssertionError(f"timed out waiting for {what}")


def test_the_fleet_learns_across_hosts_through_the_router(tmp_path, hosts):
    """Over TLS (`flexmlfd credentials --tls`): the router listens on TLS only, so every message of the
    run crossed a TLS link. (The other tests here run the plain TCP links.)"""
    doc, _f = generate(tmp_path, tls=True, robots=2, policy="common", seed=3)
    for name in doc["services"]:
        if name != "router":
            c = json.loads((tmp_path / "secrets" / f"{name}.json5").read_text())
            assert c["connect"]["endpoints"] == ["tls/router:7447"], name
    h = hosts("a")
    # robots and LCIs come up before the router: they keep trying until it is there
    first = ["robot1", "lci-robot1", "robot2", "lci-robot2"]
    run_services(h, doc, tmp_path, tmp_path, first)
    logs = {n: tmp_path / "proc" / f"{n}.log" for n in first}
    wait_for(
        "the robots to open their sessions",
        lambda: all("opening its Zenoh session" in logs[r].read_text() for r in ("robot1", "robot2")),
        60,
        h.procs,
    )
    time.sleep(2)
    assert not any(" up " in logs[n].read_text() for n in first)  # nobody is up without the router
    run_services(h, doc, tmp_path, tmp_path, [n for n in doc["services"] if n not in first])
    clock = h.procs["clock"]
    try:
        clock.wait(timeout=240)
    except subprocess.TimeoutExpired:
        raise AssertionError("the fleet did not finish in 240 s; see " + str(tmp_path / "proc")) from None
    out = tmp_path / "volumes" / "runs" / "compose"
    eps = json.loads((out / "episodes.json").read_text())
    assert clock.returncode == 0 and eps["learned"] is True
    deadline = time.monotonic() + 30  # everyone ends on the clock's stop tick
    while time.monotonic() < deadline and any(p.poll() is None for n, p in h.procs.items() if n != "router"):
        time.sleep(0.2)
    codes = h.stop()  # SIGTERM whatever is left (the router)
    assert codes == {n: 0 for n in codes}, codes
    router_log = (tmp_path / "proc" / "router.log").read_text()
    assert "access control on" in router_log
    for rid in ("robot1", "robot2"):
        recs = [r for _, r, _ in read_log(out / "logs" / f"{rid}.mcap").records]
        assert recs and all(r.teacher == "sim" for r in recs)
        assert "rebuilt policy" not in (tmp_path / "proc" / f"lci-{rid}.log").read_text()
    # the session recorder on the runs volume heard the whole run through the router
    session = read_mcap(out / "session.mcap")
    assert not session.truncated and session.kind == "session"
    again = session_summary(session)
    assert again["learned"] is True
    for rid in ("robot1", "robot2"):
        recs = [r for _, r, _ in read_log(out / "logs" / f"{rid}.mcap").records]
        assert again["demonstrations_per_robot"][rid] == sum(r.kind == "demonstration" for r in recs)


def test_the_committed_compose_file_runs_across_hosts_and_stops_on_sigterm(tmp_path, hosts):
    """docker-compose.yml as committed (3 robots, simulated teacher): every service up through the router,
    the clock ticking, then `docker compose down` (SIGTERM to every service): all exit with status 0."""
    (tmp_path / "docker-compose.yml").write_text((ROOT / "docker-compose.yml").read_text())
    (tmp_path / "fleet").mkdir()
    (tmp_path / "fleet" / "configs").symlink_to(SHIPPED)
    doc = yaml.safe_load((tmp_path / "docker-compose.yml").read_text())
    assert schema_errors(doc) == []
    f = Fleet(config="fleet/configs/beacon_homing.toml", robots=3)
    write_credentials(credentials(load_config(CONFIG, overrides(f)), f), tmp_path / "secrets")
    h = hosts("c")
    run_services(h, doc, tmp_path, tmp_path)
    events = tmp_path / "volumes" / "runs" / "compose" / "events.jsonl"
    wait_for(
        "the fleet to run 20 ticks",
        lambda: events.exists() and len(events.read_text().splitlines()) >= 60,
        120,
        h.procs,
    )
    # each service's healthcheck, on its host: its process keeps its health file fresh while linked to the router
    for name in ("policy", "robot1", "clock"):
        assert healthcheck(h, doc, name, tmp_path, tmp_path) == 0, name
    codes = h.stop()
    assert codes == {n: 0 for n in doc["services"]}, codes
    assert "fleet up" in (tmp_path / "proc" / "clock.log").read_text()


def test_a_killed_clock_and_recorder_come_back_by_their_restart_policy_and_the_session_goes_on(tmp_path, hosts):
    """docker-compose.yml as committed: SIGKILL the clock, then the recorder, and start each again as
    its `restart: on-failure` makes Docker do, with the same command. The clock goes on with the
    session it had not finished (each tick decided once), the recorder in session.1.mcap; then
    `docker compose down` ends it all cleanly."""
    (tmp_path / "docker-compose.yml").write_text((ROOT / "docker-compose.yml").read_text())
    (tmp_path / "fleet").mkdir()
    (tmp_path / "fleet" / "configs").symlink_to(SHIPPED)
    doc = yaml.safe_load((tmp_path / "docker-compose.yml").read_text())
    f = Fleet(config="fleet/configs/beacon_homing.toml", robots=3)
    write_credentials(credentials(load_config(CONFIG, overrides(f)), f), tmp_path / "secrets")
    h = hosts("r")
    run_services(h, doc, tmp_path, tmp_path)
    vol = tmp_path / "volumes" / "runs" / "compose"
    events, decisions = vol / "events.jsonl", vol / "clock.jsonl"

    def decided() -> int:
        return len(decisions.read_text().splitlines()) if decisions.exists() else 0

    wait_for("the fleet to run 20 ticks", lambda: decided() >= 20, 120, h.procs)
    logs = tmp_path / "proc"
    for name, up in (("clock", "rejoined; going on with tick"), ("recorder", "recording")):
        os.kill(h.procs[name].pid, signal.SIGKILL)
        assert restart_by_policy(h, doc, name, tmp_path, tmp_path), name
        wait_for(
            f"the {name} up again",
            lambda name=name, up=up: (logs / f"{name}.log").read_text().count(up) >= (1 if name == "clock" else 2),
            120,
        )
        before = decided()
        wait_for(f"ticks again after the {name}'s restart", lambda before=before: decided() >= before + 20, 120)
    codes = h.stop()
    assert codes == {n: 0 for n in doc["services"]}, codes
    ticks = [json.loads(line)["tick"] for line in decisions.read_text().splitlines()]
    assert ticks == list(range(len(ticks))), "every tick decided once, in order, across the restart"
    per_tick: dict[int, list[str]] = {}
    for line in events.read_text().splitlines():
        e = json.loads(line)
        per_tick.setdefault(e["tick"], []).append(e["robot"])
    assert all(len(rs) == len(set(rs)) for rs in per_tick.values()), "no robot's event of a tick twice"
    assert (vol / "episodes.json").exists()
    first, second = read_mcap(vol / "session.mcap"), read_mcap(vol / "session.1.mcap")
    assert first.kind == second.kind == "session" and first.messages and second.messages
    assert not second.truncated  # the restarted recorder was stopped cleanly: its file is whole


PAGE_AUTH: dict[str, str] = {}  # the page's password as an HTTP Basic header (the GUI serves other hosts)


def page_auth(password: str) -> dict[str, str]:
    import base64

    return {"Authorization": "Basic " + base64.b64encode(f"teacher:{password}".encode()).decode()}


def gui_state(url: str) -> dict | None:
    try:
        with urllib.request.urlopen(urllib.request.Request(url + "api/state", headers=PAGE_AUTH), timeout=2) as r:
            return json.loads(r.read())
    except OSError:
        return None


def robot(state: dict | None, rid: str) -> dict:
    return next((r for r in (state or {}).get("robots", []) if r["id"] == rid), {})


def page_token(url: str) -> str:
    """The token the GUI writes into its page; it takes commands only with it (fleet/gui/server.py)."""
    with urllib.request.urlopen(urllib.request.Request(url, headers=PAGE_AUTH), timeout=5) as r:
        return re.search(r'<meta name="flexmlfd-token" content="([^"]+)">', r.read().decode()).group(1)


def post(url: str, body: dict) -> dict:
    req = urllib.request.Request(
        url + "api/command",
        data=json.dumps(body).encode(),
        method="POST",
        headers={"Content-Type": "application/json", "X-Flexmlfd-Token": page_token(url), **PAGE_AUTH},
    )
    try:
        with urllib.request.urlopen(req, timeout=15) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return json.loads(exc.read())


def test_a_cut_off_robot_shows_not_connected_and_rejoins_and_rogues_change_nothing(tmp_path, hosts):
    doc, _f = generate(tmp_path, robots=2, teacher="human", policy="individual")
    h = hosts("b")
    run_services(h, doc, tmp_path, tmp_path)
    url = f"http://{h.hosts['gui']['ip']}:8080/"
    password = (tmp_path / "secrets" / "gui-page.txt").read_text().strip()
    PAGE_AUTH.clear()
    PAGE_AUTH.update(page_auth(password))

    def both(s):
        return all(robot(s, r).get("robot_alive") and robot(s, r).get("lci_alive") for r in ("robot1", "robot2"))

    # connected, ticking, and robot1's LCI has reported a tick (its mode comes with its events; with a
    # human teacher and wall time the first event may come a tick after the first clock tick)
    s = wait_for(
        "the GUI to see both robots connected",
        lambda: (lambda st: st if both(st) and st["clock"] and robot(st, "robot1").get("mode") else None)(
            gui_state(url)
        ),
        90,
        h.procs,
    )
    assert robot(s, "robot1")["mode"] == "cba"
    # served to other hosts, the page wants its password: without it, or with a wrong one, nothing
    for auth in ({}, page_auth("wrong-" + password)):
        try:
            urllib.request.urlopen(urllib.request.Request(url + "api/state", headers=auth), timeout=5)
            raise AssertionError("the page answered without its password")
        except urllib.error.HTTPError as exc:
            assert exc.code == 401

    # rogues on another host: no credentials, a wrong password, and a robot's own credentials
    h.add("rogue")
    h.write_hosts_files()
    users = dict(line.split(":", 1) for line in (tmp_path / "secrets" / "users.txt").read_text().splitlines())
    results = []
    for cred in ([], ["gui", "wrong-" + users["gui"]], ["robot2", users["robot2"]]):
        r = subprocess.run(
            [
                "ip",
                "netns",
                "exec",
                h.hosts["rogue"]["ns"],
                sys.executable,
                str(ROOT / "tests" / "rogue_client.py"),
                "beacon",
                "tcp/router:7447",
                *cred,
            ],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        results.append(json.loads(r.stdout.strip().splitlines()[-1]))
    none, wrong, stolen = results
    print("rogues:", results)
    assert none["opened"] is False and wrong["opened"] is False  # the router refuses them: they learn nothing
    assert stolen["opened"] is True and all(v == [] for v in stolen["replies"].values()), stolen  # the ACL drops them
    # it reads the fleet (poses, events, the clock), but not robot1's private state (the read fence)
    assert stolen["received"] > 0 and stolen["others_private"] == 0, stolen
    time.sleep(1.0)
    s = gui_state(url)
    assert robot(s, "robot1")["mode"] == "cba" and robot(s, "robot1")["demonstrations"] == 0
    logs = tmp_path / "volumes" / "runs" / "compose" / "logs"
    assert not (logs / "robot1.mcap").exists() or read_log(logs / "robot1.mcap").records == []
    assert "rogue" not in (tmp_path / "proc" / "lci-robot1.log").read_text()

    # cut robot1's host off: its panel goes grey, robot2 and the clock go on
    h.link("robot1", up=False)
    t_cut = time.monotonic()
    tick0 = s["clock"]["tick"]
    s = wait_for(
        "the GUI to see robot1 not connected",
        lambda: (lambda st: st if st and not robot(st, "robot1").get("robot_alive") else None)(gui_state(url)),
        60,
        h.procs,
    )
    assert robot(s, "robot1")["bar"] == "disconnected"
    print(f"robot1 shown not connected {time.monotonic() - t_cut:.1f} s after its link went down")
    assert robot(s, "robot2")["robot_alive"] and robot(s, "robot2")["bar"] != "disconnected"
    wait_for("the clock to go on", lambda: (gui_state(url) or {}).get("clock", {}).get("tick", 0) > tick0 + 4, 30)
    # plug it back in: it rejoins
    h.link("robot1", up=True)
    t_up = time.monotonic()
    s = wait_for(
        "robot1 to rejoin",
        lambda: (
            lambda st: st if robot(st, "robot1").get("robot_alive") and robot(st, "robot1").get("lci_alive") else None
        )(gui_state(url)),
        90,
        h.procs,
    )
    assert robot(s, "robot1")["bar"] != "disconnected"
    print(f"robot1 connected again {time.monotonic() - t_up:.1f} s after its link came back")
    t1 = robot(s, "robot1").get("tick") or 0
    wait_for("robot1's LCI to step again", lambda: (robot(gui_state(url), "robot1").get("tick") or 0) > t1 + 2, 30)

    # the real teacher (the GUI, authenticated as gui) can do what the rogues could not
    ack = post(url, {"robot": "robot1", "op": "mode", "mode": "manual"})
    assert ack["ok"] is True, ack
    wait_for("robot1 in manual mode", lambda: robot(gui_state(url), "robot1").get("mode") == "manual", 30)
    codes = h.stop()
    assert all(c == 0 for n, c in codes.items()), codes


def test_a_role_waiting_for_its_router_stops_cleanly_on_sigterm(tmp_path):
    from fleet.bus.zconfig import free_port

    f = Fleet(config=str(CONFIG), robots=1, secrets_dir=str(tmp_path))
    cfg = load_config(CONFIG, overrides(f))
    write_credentials(credentials(cfg, f, endpoint=f"tcp/127.0.0.1:{free_port()}"), tmp_path)  # nobody there
    log = tmp_path / "robot1.log"
    with open(log, "w") as out:
        p = subprocess.Popen(
            [sys.executable, "-m", "fleet.cli", "robot", str(CONFIG), "--id", "robot1", "--zenoh-mode", "client"],
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, ZENOH_CONFIG=str(tmp_path / "robot1.json5"), PYTHONUNBUFFERED="1"),
        )
    try:
        wait_for("the robot to open its session", lambda: "opening its Zenoh session" in log.read_text(), 60)
        time.sleep(2)
        assert p.poll() is None and " up " not in log.read_text()  # still waiting for a router
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=20) == 0
    finally:
        if p.poll() is None:
            p.kill()


def test_a_second_host_joins_with_only_its_services_against_the_first_hosts_router(tmp_path, hosts):
    """The README's two-host walk-through: one credentials folder naming host A's router by address;
    host A runs `compose --only router,policy,teacher,recorder,clock,robot1,lci-robot1`, host B runs
    `compose --router tcp/A:7447 --only robot2,lci-robot2` (no router of its own, its own runs volume),
    and the fleet learns."""
    h = hosts("d")
    a_ip = h.add("router")  # host A's address: the endpoint every service connects to
    endpoint = f"tcp/{a_ip}:7447"
    kw = dict(config=str(CONFIG), secrets_dir=str(tmp_path / "secrets"), robots=2, policy="common", seed=3)
    cfg = load_config(CONFIG, overrides(Fleet(**kw)))
    write_credentials(credentials(cfg, Fleet(**kw), endpoint=endpoint), tmp_path / "secrets")
    b_names = ("robot2", "lci-robot2")
    docs = {}
    for host, f in (
        ("a", Fleet(**kw, only=("router", "policy", "teacher", "recorder", "clock", "robot1", "lci-robot1"))),
        ("b", Fleet(**kw, router=endpoint, only=b_names)),
    ):
        (tmp_path / host).mkdir()
        (tmp_path / host / "docker-compose.yml").write_text(dump(compose_file(cfg, f), f))
        docs[host] = yaml.safe_load((tmp_path / host / "docker-compose.yml").read_text())
        assert schema_errors(docs[host]) == [], host
    assert set(docs["b"]["services"]) == set(b_names) and "router" not in docs["b"]["services"]
    # host B first: its services keep trying until host A's router is there
    run_services(h, docs["b"], tmp_path / "b", tmp_path / "b")
    run_services(h, docs["a"], tmp_path / "a", tmp_path / "a")
    clock = h.procs["clock"]
    try:
        clock.wait(timeout=300)
    except subprocess.TimeoutExpired:
        raise AssertionError(
            f"the fleet did not finish in 300 s; see {tmp_path}/a/proc and {tmp_path}/b/proc"
        ) from None
    out_a = tmp_path / "a" / "volumes" / "runs" / "compose"
    out_b = tmp_path / "b" / "volumes" / "runs" / "compose"
    assert clock.returncode == 0 and json.loads((out_a / "episodes.json").read_text())["learned"] is True
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(p.poll() is None for n, p in h.procs.items() if n != "router"):
        time.sleep(0.2)
    codes = h.stop()
    assert codes == {n: 0 for n in codes}, codes
    # robot2's demonstrations are on host B's volume, robot1's on host A's
    assert not (out_a / "logs" / "robot2.mcap").exists() and not (out_b / "logs" / "robot1.mcap").exists()
    for out, rid in ((out_a, "robot1"), (out_b, "robot2")):
        recs = [r for _, r, _ in read_log(out / "logs" / f"{rid}.mcap").records]
        assert recs and all(r.teacher == "sim" for r in recs), rid
    session = session_summary(read_mcap(out_a / "session.mcap"))  # host A's recorder heard host B's robot
    assert session["demonstrations_per_robot"]["robot2"] == sum(
        r.kind == "demonstration" for _, r, _ in read_log(out_b / "logs" / "robot2.mcap").records
    )
