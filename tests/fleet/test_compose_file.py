"""The compose generator, the credentials and the router's ACL as plain data; the committed
docker-compose.yml is the generator's 3-robot output and valid against the Compose specification's
JSON schema (tests/data/compose-spec.json, vendored: compose-spec/schema/compose-spec.json as shipped
in the `schemastore` 0.2.3 package's cache)."""

import json
import subprocess
import sys

import jsonschema
import pytest
import yaml

from fleet.bus.keys import Keys
from fleet.config import SHIPPED, load_config
from fleet.deploy.acl import services
from fleet.deploy.compose import ComposeError, Fleet, compose_file, credentials, dump, overrides
from fleet.deploy.router import RouterError, load_router_config, read_users
from tests.conftest import CONFIG, ROOT

SCHEMA = json.loads((ROOT / "tests" / "data" / "compose-spec.json").read_text())


def generated(robots=3, **kw) -> tuple[str, Fleet, object]:
    f = Fleet(config="fleet/configs/beacon_homing.toml", robots=robots, **kw)
    cfg = load_config(CONFIG, overrides(f))
    return dump(compose_file(cfg, f), f), f, cfg


def schema_errors(doc) -> list[str]:
    return [
        f"{'/'.join(map(str, e.path))}: {e.message}" for e in jsonschema.Draft201909Validator(SCHEMA).iter_errors(doc)
    ]


def test_the_committed_compose_file_is_the_generated_three_robot_one():
    assert (ROOT / "docker-compose.yml").read_text() == generated(3)[0]


def test_compose_files_are_valid_against_the_compose_spec_schema():
    committed = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    assert schema_errors(committed) == []
    for kw in ({"robots": 7}, {"robots": 2, "teacher": "human", "policy": "common"}):
        assert schema_errors(yaml.safe_load(generated(**kw)[0])) == [], kw
    broken = dict(
        committed,
        services=dict(committed["services"], router={**committed["services"]["router"], "ports": "7447", "bogus": 1}),
    )
    assert len(schema_errors(broken)) == 2  # the schema really checks


def test_every_service_has_a_restart_policy_and_a_healthcheck_that_reports_in_the_first_seconds():
    """Any container may die (issue 16): each is started again by Docker. Each is healthy while its
    process keeps its health file fresh, which it does while linked to the router (fleet/bus/health.py):
    a shell per check, every 2 s, so a session of 20 s shows healthy services (issue 27; the Python
    check every 30 s after a 60 s start period never reported). The clock comes back into the session it
    had not finished and writes the summary; the recorder goes on in a new part of the recording."""
    for teacher in ("simulated", "human"):
        text, f, cfg = generated(teacher=teacher)
        svcs = yaml.safe_load(text)["services"]
        tokens = {s.name: f"{s.role}/{s.ident}" for s in services(cfg, teacher, True)}
        assert set(svcs) == {"router", *tokens}
        assert svcs["router"]["restart"] == "unless-stopped"
        for name, svc in svcs.items():
            if name != "router":  # a clean end (the clock's stop) is not restarted
                assert svc["restart"] == "on-failure", name
            check = svc["healthcheck"]
            assert check["test"][0] == "CMD-SHELL" and "$$FLEXMLFD_HEALTH_FILE" in check["test"][1], name
            assert check["interval"] == "2s" and svc["environment"]["FLEXMLFD_HEALTH_FILE"] == "/tmp/flexmlfd.health"
        clock, rec = svcs["clock"]["command"], svcs["recorder"]["command"]
        assert clock[clock.index("--rejoin") + 1] == "unfinished" and "--summary" in clock
        assert "--new-part" in rec and "--until-stop" in rec


def test_the_file_carries_the_task_config_and_names_no_path_of_the_machine_that_made_it(tmp_path):
    """Host B has no checkout (issue 27: a bind of /.../fleet/configs/beacon_homing.toml failed there):
    the config's text is in the file, a $ escaped for Compose; the secrets are beside it."""
    text, f, cfg = generated()
    doc = yaml.safe_load(text)
    assert doc["configs"] == {"task": {"content": CONFIG.read_text().replace("$", "$$")}}
    odd = Fleet(config="x.toml", robots=2, config_text='# costs $5\n[fleet]\nname = "a"\n')
    assert compose_file(cfg, odd)["configs"]["task"]["content"] == '# costs $$5\n[fleet]\nname = "a"\n'
    out = subprocess.run(
        [sys.executable, "-m", "fleet.cli", "compose", "beacon_homing", "--robots", "2"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert str(ROOT) not in out and str(SHIPPED) not in out
    assert yaml.safe_load(out)["configs"]["task"]["content"] == CONFIG.read_text()


def test_services_are_zenoh_clients_of_the_router_with_their_own_credentials():
    text, f, cfg = generated(2, teacher="human")
    doc = yaml.safe_load(text)
    names = set(doc["services"])
    assert names == {"router", "policy", "robot1", "robot2", "lci-robot1", "lci-robot2", "gui", "recorder", "clock"}
    assert doc["services"]["gui"]["ports"] == ["8080:8080"] and doc["services"]["router"]["ports"] == ["7447:7447"]
    for name, svc in doc["services"].items():
        (secret,) = [s for s in svc["secrets"] if s["target"] == "zenoh.json5"]
        assert (
            secret["source"] == f"zenoh-{name}"
            and doc["secrets"][secret["source"]]["file"] == f"./secrets/{name}.json5"
        )
        assert svc["environment"]["ZENOH_CONFIG"] == "/run/secrets/zenoh.json5"
        if name != "router":
            assert svc["command"][svc["command"].index("--zenoh-mode") + 1] == "client"
            assert "robots.count=2" in svc["command"] and "teacher.kind=human" in svc["command"]
    files = credentials(cfg, f)
    users = dict(line.split(":", 1) for line in files["users.txt"].splitlines())
    assert set(users) == names - {"router"} and len(set(users.values())) == len(users)
    for name in names - {"router"}:
        c = json.loads(files[f"{name}.json5"])
        assert c["mode"] == "client" and c["connect"]["endpoints"] == ["tcp/router:7447"]
        assert c["connect"]["timeout_ms"] == -1  # started before the router: keep trying
        assert c["transport"]["auth"]["usrpwd"] == {"user": name, "password": users[name]}
    # no secret in the compose file (the GUI's command names the file its page password is in, no more)
    assert "password:" not in text and not any(pw in text for pw in users.values())
    assert files["gui-page.txt"].strip() not in text
    gui = doc["services"]["gui"]
    assert {"source": "gui-page", "target": "gui-page.txt"} in gui["secrets"]
    assert gui["command"][gui["command"].index("--password-file") + 1] == "/run/secrets/gui-page.txt"
    assert doc["secrets"]["gui-page"] == {"file": "./secrets/gui-page.txt"}


def _allowed(acl: dict, user: str, message: str, key: str) -> bool:
    """Does the ACL let ``user`` send ``message`` on ``key`` into the router (exact keys only)?"""
    from fnmatch import fnmatchcase

    subj = {s["id"] for s in acl["subjects"] if user in s["usernames"]}
    rules = {r["id"]: r for r in acl["rules"]}
    for p in acl["policies"]:
        if subj & set(p["subjects"]):
            for rid in p["rules"]:
                r = rules[rid]
                if (
                    "ingress" in r["flows"]
                    and message in r["messages"]
                    and any(
                        fnmatchcase(key, ke.replace("**", "*"))
                        if "**" in ke
                        else len(ke.split("/")) == len(key.split("/")) and fnmatchcase(key, ke)
                        for ke in r["key_exprs"]
                    )
                ):
                    return True
    return False


def test_the_acl_lets_only_teachers_teach_and_everyone_write_only_under_their_own_id():
    _t, f, cfg = generated(2, policy="individual")
    acl = json.loads(credentials(cfg, f)["router.json5"])["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    k = Keys(cfg.fleet.name)
    for key in (k.demonstration("robot1"), k.correction("robot1"), k.undo("robot1"), k.mode("robot1")):
        assert _allowed(acl, "teacher", "query", key)
        for other in ("robot1", "robot2", "lci-robot1", "lci-robot2", "policy", "clock"):
            assert not _allowed(acl, other, "query", key), (other, key)
    assert _allowed(acl, "robot1", "put", k.pose("robot1")) and not _allowed(acl, "robot1", "put", k.pose("robot2"))
    assert _allowed(acl, "robot1", "put", k.shared("robot1", "myBeaconID"))
    assert not _allowed(acl, "robot2", "put", k.shared("robot1", "myBeaconID"))
    assert _allowed(acl, "lci-robot1", "put", k.action("robot1")) and not _allowed(
        acl, "lci-robot1", "put", k.action("robot2")
    )
    assert _allowed(acl, "lci-robot1", "query", k.policy_train("robot1"))
    assert not _allowed(acl, "lci-robot1", "query", k.policy_train("robot2"))
    assert _allowed(acl, "lci-robot1", "liveliness_token", k.alive("lci", "robot1"))
    assert not _allowed(acl, "lci-robot1", "liveliness_token", k.alive("lci", "robot2"))
    assert _allowed(acl, "clock", "put", k.clock()) and not _allowed(acl, "teacher", "put", k.clock())
    # a shared policy's model after each fit: the policy service's to put, nobody else's
    assert _allowed(acl, "policy", "put", k.policy_model("common"))
    assert not _allowed(acl, "lci-robot1", "put", k.policy_model("common"))
    assert not _allowed(acl, "rogue", "put", k.pose("robot1"))


def test_bad_input_is_refused_naming_the_value():
    with pytest.raises(ComposeError, match="--robots 0"):
        Fleet(config="c.toml", robots=0)
    with pytest.raises(ComposeError, match="'robot'"):
        Fleet(config="c.toml", robots=1, teacher="robot")
    r = subprocess.run(
        [sys.executable, "-m", "fleet.cli", "compose", "fleet/configs/nope.toml", "--robots", "2"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "fleet/configs/nope.toml" in r.stderr


def test_a_bad_credentials_file_is_an_error_naming_the_file_and_line(tmp_path):
    p = tmp_path / "users.txt"
    p.write_text("teacher:pw\nrobot1\n")
    with pytest.raises(RouterError, match=r"users.txt' line 2: expected 'user:password', got 'robot1'"):
        read_users(p)
    with pytest.raises(RouterError, match="No such file"):
        read_users(tmp_path / "missing.txt")
    _t, f, cfg = generated(1)
    files = credentials(cfg, f)
    (tmp_path / "router.json5").write_text(files["router.json5"])
    p.write_text("teacher:pw\n")  # the ACL names users this dictionary lacks
    with pytest.raises(RouterError, match=r"does not have"):
        load_router_config(str(tmp_path / "router.json5"), str(p), [])
    (tmp_path / "bad.json5").write_text("{ mode: ")
    with pytest.raises(RouterError, match="bad.json5"):
        load_router_config(str(tmp_path / "bad.json5"), None, [])


def test_services_list_names_every_role_once():
    cfg = load_config(CONFIG, {"robots.count": 3})
    s = services(cfg)
    assert [x.name for x in s] == [
        "policy",
        "robot1",
        "robot2",
        "robot3",
        "lci-robot1",
        "lci-robot2",
        "lci-robot3",
        "teacher",
        "clock",
    ]


@pytest.mark.parametrize("name", ["ball_sorting", "playground"])
def test_a_fleet_listed_robot_by_robot_composes_and_may_hand_objects_only_from_its_own_world(name):
    f = Fleet(config=name)  # a shipped config by name, as on the command line
    cfg = load_config(SHIPPED / f"{name}.toml", overrides(f))
    doc = yaml.safe_load(dump(compose_file(cfg, f), f))
    assert schema_errors(doc) == []
    for rid in cfg.robot_ids:
        assert rid in doc["services"] and f"lci-{rid}" in doc["services"]
    acl = json.loads(credentials(cfg, f)["router.json5"])["access_control"]
    k = Keys(cfg.fleet.name)
    a, b = cfg.robot_ids[:2]
    assert _allowed(acl, a, "put", k.handover(a, b)) and not _allowed(acl, b, "put", k.handover(a, b))
    with pytest.raises(Exception, match="robots.count"):
        load_config(SHIPPED / f"{name}.toml", overrides(Fleet(config="x", robots=3)))


def test_the_secrets_folder_and_its_files_are_private(tmp_path):
    import stat

    from fleet.config import load_config
    from fleet.deploy.compose import Fleet, credentials, overrides, write_credentials
    from tests.conftest import CONFIG

    f = Fleet(config=str(CONFIG), robots=2)
    paths = write_credentials(credentials(load_config(CONFIG, overrides(f)), f), tmp_path / "secrets")
    assert stat.S_IMODE((tmp_path / "secrets").stat().st_mode) == 0o700
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in paths}
    assert modes.pop("router.json5") == 0o644 and set(modes.values()) == {0o600}, modes


def test_one_hosts_part_of_a_fleet_whose_router_runs_elsewhere():
    f = Fleet(
        config="fleet/configs/beacon_homing.toml", robots=3, router="tcp/10.1.2.3:7447", only=("robot3", "lci-robot3")
    )
    cfg = load_config(CONFIG, overrides(f))
    text = dump(compose_file(cfg, f), f)
    doc = yaml.safe_load(text)
    assert schema_errors(doc) == []
    assert set(doc["services"]) == {"robot3", "lci-robot3"}  # no local router
    assert all("depends_on" not in svc for svc in doc["services"].values())
    assert set(doc["secrets"]) == {"zenoh-robot3", "zenoh-lci-robot3"}  # no users file: no router here
    assert "--router tcp/10.1.2.3:7447 --only robot3,lci-robot3" in text.splitlines()[0]
    assert "--endpoint tcp/10.1.2.3:7447" in text  # the credentials to write for it
    # the host with the router: --only without --router keeps the router and depends on it
    a = Fleet(config="fleet/configs/beacon_homing.toml", robots=3, only=("router", "policy", "clock"))
    doc_a = compose_file(cfg, a)
    assert set(doc_a["services"]) == {"router", "policy", "clock"} and doc_a["services"]["clock"]["depends_on"] == [
        "router"
    ]
    assert "zenoh-users" in doc_a["secrets"] and "volumes" in doc_a
    assert schema_errors(doc_a) == []


def test_router_and_only_are_checked_naming_the_value(tmp_path):
    from fleet.deploy.compose import endpoint_problem

    with pytest.raises(ComposeError, match="--router 'router:7447'"):
        Fleet(config="x.toml", router="router:7447")
    cfg = load_config(CONFIG, {"robots.count": 3})
    with pytest.raises(ComposeError, match=r"no service 'robot9'.*its services: router, policy, robot1"):
        compose_file(cfg, Fleet(config="x.toml", robots=3, only=("robot3", "robot9")))
    with pytest.raises(ComposeError, match="the router runs elsewhere"):
        compose_file(cfg, Fleet(config="x.toml", robots=3, router="tcp/h:7447", only=("router", "robot3")))
    # the credentials must name the router: `credentials --endpoint` writes it into every ZENOH_CONFIG
    f = Fleet(config="x.toml", robots=3)
    from fleet.deploy.compose import write_credentials

    write_credentials(credentials(cfg, f, endpoint="tcp/hosta:7447"), tmp_path)
    assert json.loads((tmp_path / "robot3.json5").read_text())["connect"]["endpoints"] == ["tcp/hosta:7447"]
    assert endpoint_problem(tmp_path, "robot3", "tcp/hosta:7447") is None
    why = endpoint_problem(tmp_path, "robot3", "tcp/hostb:7447")
    assert "connects to tcp/hosta:7447, not tcp/hostb:7447" in why and "--endpoint tcp/hostb:7447" in why
    assert endpoint_problem(tmp_path, "robot9", "tcp/hostb:7447") is None  # not written yet: nothing to check
    write_credentials(credentials(cfg, f, endpoint="tcp/hosta:7447", tls=True), tmp_path / "tls")
    assert endpoint_problem(tmp_path / "tls", "robot3", "tcp/hosta:7447") is None  # the same router over TLS


def test_the_compose_version_needed_is_stated_and_checked():
    from fleet.deploy.compose import compose_version_problem

    assert "Needs Docker Compose v2" in (ROOT / "docker-compose.yml").read_text()
    assert compose_version_problem("Docker Compose version v2.24.6\n") is None
    assert compose_version_problem("Docker Compose version 2.20.2+ds1-0ubuntu1~22.04.1\n") is None
    why = compose_version_problem("docker-compose version 1.29.2, build unknown\n")
    assert "1.29.2 is Compose v1" in why and "Docker Compose v2" in why
    assert "cannot tell" in compose_version_problem("nonsense")


def test_a_robot_run_outside_has_no_service_but_its_credentials_and_the_header_says_how_it_joins(tmp_path):
    from fleet.deploy.compose import write_credentials

    text, f, cfg = generated(3, external=("robot3",))
    doc = yaml.safe_load(text)
    assert schema_errors(doc) == []
    assert "robot3" not in doc["services"] and {"robot1", "robot2", "lci-robot3"} <= set(doc["services"])
    assert "zenoh-robot3" not in doc["secrets"]
    # every role knows robot3 runs outside (the clock waits for its liveliness token, the launcher starts none)
    for svc in doc["services"].values():
        if svc["command"][0] != "router":
            assert 'robots.external=["robot3"]' in svc["command"], svc["command"]
    head = text.split("\nname:")[0]
    assert "--external-robot robot3" in head.splitlines()[0] and "./secrets/robot3.json5" in head
    # its credentials are written like any service's: its router user and the ACL's robot3 entry
    write_credentials(credentials(cfg, f), tmp_path)
    assert json.loads((tmp_path / "robot3.json5").read_text())["connect"]["endpoints"] == ["tcp/router:7447"]
    assert "robot3:" in (tmp_path / "users.txt").read_text()
    # named wrongly, or asked for as a service: an error naming it
    with pytest.raises(ComposeError, match=r"robots.external = \['robot9'\]: not a robot of this fleet"):
        generated(3, external=("robot9",))
    with pytest.raises(ComposeError, match="robot3 runs outside"):
        generated(3, external=("robot3",), only=("robot3",))
