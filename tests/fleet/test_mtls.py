"""Mutual TLS behind the router (issue 26, item 4): `flexmlfd credentials --tls` gives every service a
client certificate of the fleet's own CA and the router refuses a link without one. The router is the
real one (zenoh-python in router mode, `fleet.deploy.router`) on a loopback TLS port; the clients use
the generated ZENOH_CONFIG files, as the services would."""

import base64
import json
import stat
import time

import pytest
import zenoh

from fleet.bus.keys import Keys
from fleet.bus.zconfig import free_port
from fleet.config import load_config
from fleet.deploy.compose import Fleet, credentials, overrides, write_credentials
from fleet.deploy.router import load_router_config
from fleet.deploy.tls import certificates
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration


def wait(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not cond():
        time.sleep(0.05)
    return cond()


def test_a_client_without_a_certificate_of_the_fleets_ca_is_refused_at_the_router(tmp_path):
    port = free_port()
    f = Fleet(config=str(CONFIG), robots=1, secrets_dir=str(tmp_path))
    cfg = load_config(CONFIG, overrides(f))
    write_credentials(credentials(cfg, f, endpoint=f"tcp/127.0.0.1:{port}", tls=True), tmp_path)
    router_tls = json.loads((tmp_path / "router.json5").read_text())["transport"]["link"]["tls"]
    assert router_tls["enable_mtls"] is True and "root_ca_certificate_base64" in router_tls
    for name in ("robot1", "lci-robot1", "policy", "clock"):
        path = tmp_path / f"{name}.json5"
        tls = json.loads(path.read_text())["transport"]["link"]["tls"]
        assert tls["enable_mtls"] is True and stat.S_IMODE(path.stat().st_mode) == 0o600  # its private key
        pem = base64.b64decode(tls["connect_certificate_base64"]).decode()
        assert pem.startswith("-----BEGIN CERTIFICATE-----"), name
    conf, _info = load_router_config(
        str(tmp_path / "router.json5"), str(tmp_path / "users.txt"), [f"tls/127.0.0.1:{port}"]
    )
    router = zenoh.open(conf)
    sessions = []
    try:

        def client(name: str, tls: dict | None = None):
            c = json.loads((tmp_path / f"{name}.json5").read_text())
            c["connect"] = dict(c["connect"], timeout_ms=3000, exit_on_failure=True)
            if tls is not None:
                c["transport"]["link"]["tls"] = tls
            s = zenoh.open(zenoh.Config.from_json5(json.dumps(c)))
            sessions.append(s)
            return s

        # the members, each with its own certificate, talk through the router
        keys = Keys(cfg.fleet.name)
        robot1, lci1 = client("robot1"), client("lci-robot1")
        got: list[str] = []
        lci1.declare_subscriber(keys.state("robot1", "private"), lambda s: got.append(s.payload.to_string()))
        time.sleep(0.5)
        robot1.put(keys.state("robot1", "private"), "over mutual tls")
        assert wait(lambda: got == ["over mutual tls"])

        mine = json.loads((tmp_path / "robot1.json5").read_text())["transport"]["link"]["tls"]
        ca_only = {"root_ca_certificate_base64": mine["root_ca_certificate_base64"]}
        # robot1's password and the fleet's CA, but no certificate: refused
        with pytest.raises(zenoh.ZError):
            client("robot1", ca_only)
        with pytest.raises(zenoh.ZError):  # the same, asking for mutual TLS but showing nothing
            client("robot1", {**ca_only, "enable_mtls": True})
        # a certificate of another CA (made the same way): refused
        other = certificates(["127.0.0.1"], clients=["robot1"])["clients"]["robot1"]
        b64 = lambda pem: base64.b64encode(pem.encode()).decode()  # noqa: E731
        stranger = {
            **ca_only,
            "enable_mtls": True,
            "connect_private_key_base64": b64(other["key"]),
            "connect_certificate_base64": b64(other["cert"]),
        }
        with pytest.raises(zenoh.ZError):
            client("robot1", stranger)
        assert got == ["over mutual tls"]  # and the members are still linked
        robot1.put(keys.state("robot1", "private"), "still")
        assert wait(lambda: got == ["over mutual tls", "still"])
    finally:
        for s in sessions:
            s.close()
        router.close()
