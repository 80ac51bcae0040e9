"""A fleet as docker compose services behind one Zenoh router with authentication and access control.

    flexmlfd credentials fleet/configs/beacon_homing.toml --robots 7 --out secrets   # users, ACL, per-service configs
    flexmlfd compose fleet/configs/beacon_homing.toml --robots 7 > docker-compose.7.yml

Pure functions on plain data: ``compose_file`` returns the compose document as a dict (no secrets in
it: those are files the services mount), ``credentials`` returns {file name: text}. The service list
is ``fleet.deploy.acl.services`` (``fleet.topology``), so the compose file, the credentials and the ACL
name the same services.

Every service is a Zenoh client of the router by explicit endpoint (``tcp/router:7447``; multicast does
not cross container networks), with its own ``ZENOH_CONFIG`` (a compose secret) holding its
username and password; a client started before the router keeps trying (``connect/timeout_ms: -1``).
The task config's text is in the compose file (a compose config with ``content``), so the file names
no path of the machine that made it; the image runs every role as an unprivileged user
(fleet/deploy/entrypoint.sh hands it the service's secrets).
"""

from __future__ import annotations

import json
import os
import re
import secrets as _secrets
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from fleet.config import config_path
from fleet.deploy.acl import acl, services
from fleet.deploy.tls import b64, certificates
from fleet.launch.processes import external_robots
from fleet.topology import Process

ROUTER_PORT = 7447
ROUTER_ENDPOINT = f"tcp/router:{ROUTER_PORT}"
SECRET_DIR = "/run/secrets"  # where compose mounts secrets
TASK_TARGET = "/etc/flexmlfd/task"  # + the config's suffix
RUNS = "/runs"
OUT = "/runs/compose"
GUI_PORT = 8080
IMAGE = "flexmlfd:latest"


class ComposeError(ValueError):
    pass


@dataclass(frozen=True)
class Fleet:
    """What a generated fleet is: the config file (as the compose file names it), the settings."""

    config: str  # the task config as the user named it (a shipped config's name or a file): for the header
    robots: int | None = None  # None: the config's own robots (a fleet listed robot by robot)
    teacher: str = "simulated"  # or "human"
    policy: str | None = None  # None: the config's policy.mode
    seed: int | None = None
    secrets_dir: str = "./secrets"
    router: str | None = None  # a router that runs elsewhere (tcp/HOST:7447): no router service here
    only: tuple[str, ...] | None = None  # this host's services (None: all of them)
    # the task config's text, carried in the compose file (so it runs on any host; None: read ``config``)
    config_text: str | None = None
    # robots run by programs outside flexmlfd (``robots.external``, docs/robot-contract.md): no service here;
    # each joins with its own credentials file (<secrets>/<id>.json5) and the clock waits for it
    external: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.router is not None and not ENDPOINT.match(self.router):
            raise ComposeError(f"--router {self.router!r}: expected an endpoint such as tcp/HOST:7447")
        if self.only is not None and not self.only:
            raise ComposeError("--only: name at least one service")
        if self.robots is not None and self.robots < 1:
            raise ComposeError(f"--robots {self.robots}: a fleet needs at least one robot")
        if self.teacher not in ("simulated", "human"):
            raise ComposeError(f"--teacher {self.teacher!r}: choose simulated or human")
        if self.policy not in (None, "individual", "common"):
            raise ComposeError(f"--policy {self.policy!r}: choose individual or common")


def overrides(f: Fleet) -> dict:
    """The config settings every role gets as ``--set`` (so all roles see the same fleet)."""
    o: dict = {} if f.robots is None else {"robots.count": f.robots}
    if f.policy:
        o["policy.mode"] = f.policy
    if f.seed is not None:
        o["fleet.seed"] = f.seed
    if f.teacher == "human":
        o.update({"teacher.kind": "human", "clock.mode": "wall", "gui.host": "0.0.0.0", "gui.port": GUI_PORT})
    if f.external:
        o["robots.external"] = list(f.external)
    return o


def outside(cfg) -> list[str]:
    """The fleet's robots that run outside (the config's and ``--external-robot``'s): no compose service."""
    try:
        return external_robots(cfg)
    except ValueError as exc:
        raise ComposeError(str(exc)) from None


def set_args(o: dict) -> list[str]:
    out: list[str] = []
    for k, v in o.items():
        out += ["--set", f"{k}={v if isinstance(v, str) else json.dumps(v)}"]
    return out


def task_target(f: Fleet) -> str:
    return TASK_TARGET + (PurePosixPath(f.config).suffix or ".toml")


def command(f: Fleet, s: Process, recorder: str | None = None) -> list[str]:
    """The service's command (the image's entrypoint is ``flexmlfd``)."""
    cmd = [s.command, task_target(f), *s.id_args]
    if s.role in ("lci", "teacher", "clock", "gui"):
        cmd += ["--out", OUT]
    if s.role == "recorder":  # the whole session, on the runs volume; it ends with the clock's stop tick;
        # started again (restart policy, or another `up` on the volume) it goes on in session.<n>.mcap
        cmd += ["--out", f"{OUT}/session.mcap", "--id", s.ident, "--until-stop", "--new-part"]
    if s.role == "clock" and recorder is not None:  # tick 0 only once the recorder hears it
        cmd += ["--wait-for", f"recorder/{recorder}"]
    if s.role == "clock":  # started again: goes on with the session it had not finished, else a new one;
        # no launcher here: the clock writes OUT/summary.json itself
        cmd += ["--rejoin", "unfinished", "--summary"]
    if s.role == "gui":  # served to other hosts: with the page's password (credentials' gui-page.txt)
        cmd += ["--host", "0.0.0.0", "--port", str(GUI_PORT), "--stay", "--password-file", f"{SECRET_DIR}/{GUI_PAGE}"]
    return cmd + ["--zenoh-mode", "client", *set_args(overrides(f))]


GUI_PAGE = "gui-page.txt"  # the teacher's page's password (HTTP Basic), for a fleet with a GUI


HEALTH_FILE = "/tmp/flexmlfd.health"  # touched every second while the process is linked (fleet/bus/health.py)
HEALTH_FRESH_S = 5


def healthcheck() -> dict:
    """Healthy = the process touched its health file in the last ``HEALTH_FRESH_S`` s: it does so
    every second while its Zenoh session has a link to the router, so while its liveliness token is in
    the fleet (the router's: while it runs). A shell comparing two numbers, not a Python process with a
    Zenoh session per check, so it can run every 2 s from the first seconds of a session (Compose's
    ``start_interval`` needs Docker Engine 25; a fleet's whole session may last 20 s). ``$$`` is
    Compose's escape for a ``$`` the container's shell is to see."""
    fresh = f'test $$(( $$(date +%s) - $$(stat -c %Y "$$FLEXMLFD_HEALTH_FILE") )) -le {HEALTH_FRESH_S}'
    # timeout: a `docker exec` of that shell took over 2 s on this 2-core machine at a load of 20
    return {"test": ["CMD-SHELL", fresh], "interval": "2s", "timeout": "10s", "retries": 3, "start_period": "60s"}


def secret_name(s: str) -> str:
    return f"zenoh-{s}"


def selected(cfg, f: Fleet, record: bool = True) -> tuple[bool, list[Process]]:
    """(whether this file runs the router, the fleet's services it runs): with ``f.router`` the router
    runs elsewhere; with ``f.only`` just those services. An unknown name is an error naming it."""
    ext = set(outside(cfg))
    svcs = [s for s in services(cfg, f.teacher, record) if not (s.role == "robot" and s.ident in ext)]
    if f.only is None:
        return f.router is None, svcs
    known = ["router", *[s.name for s in svcs]]
    unknown = [n for n in f.only if n not in known]
    if unknown:
        runs_outside = [n for n in unknown if n in ext]
        raise ComposeError(
            f"--only {','.join(f.only)}: no service {', '.join(map(repr, unknown))} in this fleet "
            f"(its services: {', '.join(known)})"
            + (f"; {', '.join(runs_outside)} runs outside (robots.external): its own program" if runs_outside else "")
        )
    if f.router is not None and "router" in f.only:
        raise ComposeError(f"--only router with --router {f.router}: the router runs elsewhere; leave one out")
    return "router" in f.only, [s for s in svcs if s.name in f.only]


def compose_file(cfg, f: Fleet, record: bool = True) -> dict:
    """The compose document for ``cfg`` (already loaded with ``overrides(f)``); with ``f.router`` /
    ``f.only`` the part of the fleet one host runs (``selected``)."""
    svcs = services(cfg, f.teacher, record)
    with_router, mine = selected(cfg, f, record)
    ext = outside(cfg)
    doc: dict = {"name": f"flexmlfd-{cfg.fleet.name}", "services": {}}
    doc["services"]["router"] = {
        "image": IMAGE,
        "build": ".",
        "command": ["router", "--users", f"{SECRET_DIR}/users.txt"],
        "environment": {"ZENOH_CONFIG": f"{SECRET_DIR}/zenoh.json5", "FLEXMLFD_HEALTH_FILE": HEALTH_FILE},
        "secrets": [
            {"source": secret_name("router"), "target": "zenoh.json5"},
            {"source": "zenoh-users", "target": "users.txt"},
        ],
        "ports": [f"{ROUTER_PORT}:{ROUTER_PORT}"],
        "healthcheck": healthcheck(),
        "restart": "unless-stopped",
    }
    if not with_router:
        del doc["services"]["router"]
    rec = next((s.ident for s in svcs if s.role == "recorder"), None)
    for s in mine:
        svc: dict = {
            "image": IMAGE,
            "build": ".",
            "command": command(f, s, rec),
            "environment": {
                "ZENOH_CONFIG": f"{SECRET_DIR}/zenoh.json5",
                "OMP_NUM_THREADS": "1",
                "OPENBLAS_NUM_THREADS": "1",
                "FLEXMLFD_HEALTH_FILE": HEALTH_FILE,
            },
            "secrets": [{"source": secret_name(s.name), "target": "zenoh.json5"}],
            "configs": [{"source": "task", "target": task_target(f)}],
            **({"depends_on": ["router"]} if with_router else {}),
            "stop_grace_period": "15s",
            "healthcheck": healthcheck(),
        }
        if "--out" in svc["command"]:
            svc["volumes"] = [f"runs:{RUNS}"]
        # every service is restarted when it dies, as under `flexmlfd run`; each takes back what it owned
        # from its logs or its peers (docs/ARCHITECTURE.md, "Faults"); one that ended cleanly is not
        svc["restart"] = "on-failure"
        if s.role == "gui":
            svc["ports"] = [f"{GUI_PORT}:{GUI_PORT}"]
            svc["secrets"].append({"source": "gui-page", "target": GUI_PAGE})
        doc["services"][s.name] = svc
    if mine:  # the config itself, not a path of the machine that made the file ($ is Compose's to expand)
        text = f.config_text if f.config_text is not None else config_path(f.config).read_text()
        doc["configs"] = {"task": {"content": text.replace("$", "$$")}}
    names = (["router"] if with_router else []) + [s.name for s in mine]
    doc["secrets"] = {
        **({"zenoh-users": {"file": f"{f.secrets_dir}/users.txt"}} if with_router else {}),
        **{secret_name(n): {"file": f"{f.secrets_dir}/{n}.json5"} for n in names},
    }
    if any(s.role == "gui" for s in mine):
        doc["secrets"]["gui-page"] = {"file": f"{f.secrets_dir}/{GUI_PAGE}"}
    if any("volumes" in svc for svc in doc["services"].values()):
        doc["volumes"] = {"runs": {}}
    if ext:  # not a compose key: the header says it (dump), and nothing here starts them
        doc["x-flexmlfd-external-robots"] = ext
    return doc


ENDPOINT = re.compile(r"^(tcp|tls|udp|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}$")


def endpoint_problem(secrets_dir: str | Path, name: str, router: str) -> str | None:
    """Why service ``name``'s ZENOH_CONFIG in ``secrets_dir`` would not reach ``router`` (it names
    another endpoint: credentials written for another router), or None; None too if the file is not
    there yet (``flexmlfd credentials`` may run after ``compose``)."""
    p = Path(secrets_dir) / f"{name}.json5"
    try:
        got = json.loads(p.read_text()).get("connect", {}).get("endpoints", [])
    except FileNotFoundError:
        return None
    except (OSError, ValueError, AttributeError) as exc:
        return f"{p}: cannot read its endpoints ({exc})"
    want = {router, tls_endpoint(router)[0]}
    if not got or any(e not in want for e in got):
        return (
            f"{p} connects to {', '.join(got) or 'nothing'}, not {router}: write the credentials with "
            f"`flexmlfd credentials ... --endpoint {router}` (the same folder on every host)"
        )
    return None


COMPOSE_NEEDS = "Docker Compose v2 (`docker compose version`: v2.x; the Compose Specification)"


def compose_version_problem(version_output: str) -> str | None:
    """Why a Compose, by what ``docker compose version`` (or ``docker-compose --version``) printed,
    cannot run these files, or None. Compose v1 (``docker-compose`` 1.x, e.g. Debian's 1.29) rejects
    the top-level ``name:`` and drops ``configs`` without it."""
    m = re.search(r"(?:version\s+)?v?(\d+)\.(\d+)(?:\.(\d+))?", version_output)
    if m is None:
        return f"cannot tell the Compose version from {version_output.strip()!r}; this file needs {COMPOSE_NEEDS}"
    if int(m.group(1)) < 2:
        return (
            f"Compose {m.group(0).split()[-1]} is Compose v1, which rejects this file (its top-level "
            f"`name:`); it needs {COMPOSE_NEEDS}"
        )
    return None


HEADER = """\
# Generated by `flexmlfd compose {config}{robots}{extra}{where}`: do not edit, regenerate.
# A flexmlfd fleet as containers behind one Zenoh router with authentication and access control.
# First: `flexmlfd credentials {config}{robots}{extra}{endpoint} --out {secrets}` writes the secrets
# this file mounts (one Zenoh user per service, the router's ACL). Then: {then}.
# The task config is carried below (configs: task): the file runs on any host with the image and the
# secrets folder beside it. Logs, summary.json and the session recording (session.mcap) go to the
# "runs" volume ({out}).
# Needs {needs}; docker-compose 1.x rejects it.{part}{outside}
"""


def dump(doc: dict, f: Fleet) -> str:
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    Dumper.add_representer(str, _literal)
    extra = (
        (f" --teacher {f.teacher}" if f.teacher != "simulated" else "")
        + (f" --policy {f.policy}" if f.policy else "")
        + (f" --seed {f.seed}" if f.seed is not None else "")
        + "".join(f" --external-robot {r}" for r in f.external)
    )
    robots = "" if f.robots is None else f" --robots {f.robots}"
    where = (f" --router {f.router}" if f.router else "") + (f" --only {','.join(f.only)}" if f.only else "")
    part = (
        ""
        if not where
        else "\n# One host's part of the fleet"
        + (f": its services connect to the router at {f.router}, which runs elsewhere." if f.router else ".")
    )
    svcs = doc["services"]
    then = (
        "`docker compose up -d && docker compose wait clock`\n# (returns when the session ends, with the clock's "
        "exit status" + ("; `docker compose down` stops the router)" if "router" in svcs else ")")
        if "clock" in svcs
        else "`docker compose up -d` (its services end with the session, at the clock's stop tick)"
    )
    head = HEADER.format(
        then=then,
        config=f.config,
        robots=robots,
        extra=extra,
        where=where,
        secrets=f.secrets_dir,
        out=OUT,
        endpoint=f" --endpoint {f.router}" if f.router else "",
        needs=COMPOSE_NEEDS,
        part=part,
        outside="".join(
            f"\n# {r} runs outside (robots.external): no service here. Start its own program (docs/robot-contract.md)"
            f"\n# with the Zenoh config {f.secrets_dir}/{r}.json5 (its user at the router; its endpoint: the"
            f" router's published port,\n# e.g. tcp/127.0.0.1:{ROUTER_PORT} on this host). The clock waits for"
            f" alive/robot/{r} before tick 0."
            for r in doc.get("x-flexmlfd-external-robots", [])
        ),
    )
    return head + yaml.dump(doc, Dumper=Dumper, sort_keys=False, default_flow_style=None, width=120)


def _literal(dumper, text: str):
    """A text of several lines (the task config) as a YAML block, readable as the file it was."""
    return dumper.represent_scalar("tag:yaml.org,2002:str", text, style="|" if "\n" in text else None)


# ------------------------------------------------------------------ credentials
def client_config(
    user: str, password: str, endpoint: str = ROUTER_ENDPOINT, ca: str | None = None, cert: dict | None = None
) -> dict:
    """A service's ZENOH_CONFIG; with ``ca`` (PEM) the link is TLS and only that CA's router is trusted;
    with ``cert`` ({"key", "cert"}, PEM: fleet.deploy.tls) the service shows the router its own
    certificate (mutual TLS)."""
    transport: dict = {"auth": {"usrpwd": {"user": user, "password": password}}}
    if ca is not None:
        transport["link"] = {"tls": {"root_ca_certificate_base64": b64(ca)}}
        if cert is not None:
            transport["link"]["tls"].update(
                enable_mtls=True,
                connect_private_key_base64=b64(cert["key"]),
                connect_certificate_base64=b64(cert["cert"]),
            )
    return {
        "mode": "client",
        # -1: keep trying until the router is there (a client started first must not give up)
        "connect": {"endpoints": [endpoint], "timeout_ms": -1, "exit_on_failure": False},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": transport,
    }


def router_config(cfg, svcs: list[Process], port: int = ROUTER_PORT, tls: dict[str, str] | None = None) -> dict:
    """The router's config; with ``tls`` (``fleet.deploy.tls.certificates``) it listens on TLS only and
    takes only clients with a certificate of the fleet's CA (mutual TLS)."""
    conf = {
        "mode": "router",
        "listen": {"endpoints": [f"{'tls' if tls else 'tcp'}/0.0.0.0:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # the dictionary file is named by `flexmlfd router --users FILE`
        "access_control": acl(cfg, svcs),
    }
    if tls:
        conf["transport"] = {
            "link": {
                "tls": {
                    "listen_private_key_base64": b64(tls["key"]),
                    "listen_certificate_base64": b64(tls["cert"]),
                    "root_ca_certificate_base64": b64(tls["ca"]),  # the clients' certificates: this CA's
                    "enable_mtls": True,
                }
            }
        }
    return conf


def tls_endpoint(endpoint: str) -> tuple[str, str]:
    """(the endpoint over TLS, the host name its certificate must carry)."""
    _proto, _, addr = endpoint.partition("/")
    host = addr.rsplit(":", 1)[0].strip("[]")
    return f"tls/{addr}", host


def credentials(
    cfg,
    f: Fleet,
    passwords: dict[str, str] | None = None,
    record: bool = True,
    endpoint: str = ROUTER_ENDPOINT,
    tls: bool = False,
) -> dict[str, str]:
    """{file name: text}: users.txt, router.json5, and <service>.json5 for every service. With ``tls``
    the clients connect over TLS to a router whose certificate a fresh CA signed for the endpoint's
    host (and ``router``, the compose service name); the router listens on TLS only."""
    svcs = services(cfg, f.teacher, record)
    certs = None
    if tls:
        endpoint, host = tls_endpoint(endpoint)
        certs = certificates(list(dict.fromkeys(["router", host])), clients=[s.name for s in svcs])
    pw = dict(passwords or {})
    for s in svcs:
        pw.setdefault(s.name, _secrets.token_urlsafe(18))
    files = {
        "users.txt": "".join(f"{s.name}:{pw[s.name]}\n" for s in svcs),
        **({GUI_PAGE: _secrets.token_urlsafe(12) + "\n"} if any(s.role == "gui" for s in svcs) else {}),
        "router.json5": json.dumps(router_config(cfg, svcs, tls=certs), indent=1) + "\n",
    }
    for s in svcs:
        ca, cert = (certs["ca"], certs["clients"][s.name]) if certs else (None, None)
        files[f"{s.name}.json5"] = json.dumps(client_config(s.name, pw[s.name], endpoint, ca, cert), indent=1) + "\n"
    return files


def write_credentials(files: dict[str, str], out: str | Path) -> list[Path]:
    """The secrets folder, mode 700; each file created private (600; the ACL 644) before anything is
    written into it, so no secret is readable by others even for a moment."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    d.chmod(0o700)
    written = []
    for name, text in files.items():
        p = d / name
        mode = 0o644 if name == "router.json5" and "private_key" not in text else 0o600  # the ACL is no secret
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(text)
        p.chmod(mode)
        written.append(p)
    return written
