"""Run a compose file without Docker: each service's command as a process in its own Linux network
namespace ("host") with its own address on a bridge in the root namespace, its secrets, configs and
volumes mapped to files and temp folders, and the compose service names resolvable (an /etc/hosts
per namespace, which ``ip netns exec`` mounts over /etc/hosts). Needs root.

Names are prefixed ``fx<pid>`` so two runs never collide; ``Hosts.close`` removes everything even
after a failure.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sh(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(list(args), check=check, capture_output=True, text=True)


def sweep_stale() -> None:
    """Remove namespaces, links and hosts files left by a test run that was killed outright."""
    import re

    pat = re.compile(r"^fx(\d+)[a-z]")
    names = sh("ip", "netns", "list", check=False).stdout.split()
    links = re.findall(r"^\d+: (fx[^:@]+)", sh("ip", "-o", "link", "show", check=False).stdout, re.M)
    for name in {*names, *links, *(os.listdir("/etc/netns") if os.path.isdir("/etc/netns") else [])}:
        m = pat.match(name)
        if not m or os.path.exists(f"/proc/{m.group(1)}"):
            continue
        if name in names:
            sh("ip", "netns", "del", name, check=False)
        if name in links:
            sh("ip", "link", "del", name, check=False)
        shutil.rmtree(Path("/etc/netns") / name, ignore_errors=True)


class Hosts:
    def __init__(self, tag: str):
        sweep_stale()
        pid = os.getpid()
        self.prefix = f"fx{pid}{tag}"[:10]
        self.net = f"10.{200 + pid % 50}.{(pid // 50) % 250}"
        self.bridge = f"{self.prefix}br"
        self.hosts: dict[str, dict] = {}  # service -> {ns, veth, ip}
        self.procs: dict[str, subprocess.Popen] = {}
        sh("ip", "link", "add", self.bridge, "type", "bridge")
        sh("ip", "addr", "add", f"{self.net}.1/24", "dev", self.bridge)
        sh("ip", "link", "set", self.bridge, "up")

    def add(self, name: str) -> str:
        i = len(self.hosts)
        ns = f"{self.prefix}-{name}"
        veth, peer = f"{self.prefix}v{i}", f"{self.prefix}p{i}"
        ip = f"{self.net}.{i + 2}"
        self.hosts[name] = {"ns": ns, "veth": veth, "ip": ip}
        sh("ip", "netns", "add", ns)
        sh("ip", "link", "add", veth, "type", "veth", "peer", "name", peer)
        sh("ip", "link", "set", peer, "netns", ns)
        sh("ip", "link", "set", veth, "master", self.bridge)
        sh("ip", "link", "set", veth, "up")
        sh("ip", "-n", ns, "link", "set", peer, "name", "eth0")
        sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", "eth0")
        sh("ip", "-n", ns, "link", "set", "eth0", "up")
        sh("ip", "-n", ns, "link", "set", "lo", "up")
        return ip

    def write_hosts_files(self) -> None:
        lines = ["127.0.0.1 localhost"] + [f"{h['ip']} {n}" for n, h in self.hosts.items()]
        for h in self.hosts.values():
            d = Path("/etc/netns") / h["ns"]
            d.mkdir(parents=True, exist_ok=True)
            (d / "hosts").write_text("\n".join(lines) + "\n")

    def link(self, name: str, up: bool) -> None:
        """Cut a host off the network (its cable, as it were) or plug it back in."""
        sh("ip", "link", "set", self.hosts[name]["veth"], "up" if up else "down")

    def start(self, name: str, argv: list[str], env: dict, log: Path) -> subprocess.Popen:
        ns = self.hosts[name]["ns"] if name in self.hosts else None
        full = (["ip", "netns", "exec", ns] if ns else []) + argv
        f = open(log, "ab")
        p = subprocess.Popen(full, env=env, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
        f.close()
        self.procs[name] = p
        return p

    def stop(self, grace: float = 15.0) -> dict[str, int]:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        codes = {}
        for n, p in self.procs.items():
            try:
                codes[n] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                codes[n] = p.wait()
        return codes

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
        for h in self.hosts.values():
            sh("ip", "netns", "del", h["ns"], check=False)
            sh("ip", "link", "del", h["veth"], check=False)
            shutil.rmtree(Path("/etc/netns") / h["ns"], ignore_errors=True)
        sh("ip", "link", "del", self.bridge, check=False)


def mapped(value: str, mapping: dict[str, str]) -> str:
    """A container path rewritten to its host path (longest mount point first)."""
    for target in sorted(mapping, key=len, reverse=True):
        if value == target or value.startswith(target.rstrip("/") + "/"):
            return mapping[target] + value[len(target) :]
    return value


def service_mounts(doc: dict, name: str, base: Path, volumes: Path) -> dict[str, str]:
    """Container path -> host path for one service's secrets, configs and volumes."""
    svc = doc["services"][name]
    m: dict[str, str] = {}
    for s in svc.get("secrets", []):
        src = doc["secrets"][s["source"]]["file"]
        target = s.get("target", s["source"])
        m[target if target.startswith("/") else f"/run/secrets/{target}"] = str((base / src).resolve())
    for c in svc.get("configs", []):
        conf = doc["configs"][c["source"]]
        if "content" in conf:  # carried in the file ($$ is Compose's escape of $): a file of its own here
            f = volumes.parent / "configs" / c["source"]
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_text(conf["content"].replace("$$", "$"))
            src = str(f)
        else:
            src = str((base / conf["file"]).resolve())
        m[c.get("target", f"/{c['source']}")] = src
    for v in svc.get("volumes", []):
        vol, _, target = v.partition(":")
        d = volumes / vol
        d.mkdir(parents=True, exist_ok=True)
        m[target.split(":")[0]] = str(d)
    return m


def run_services(
    hosts: Hosts, doc: dict, base: Path, work: Path, order: list[str] | None = None, skip: set[str] = frozenset()
) -> dict[str, dict]:
    """Start every service of ``doc`` (its command under our entrypoint, `flexmlfd`) on its own host.
    Returns per service: the mounts used and its log path."""
    names = [n for n in (order or list(doc["services"])) if n not in skip]
    for n in names:
        if n not in hosts.hosts:
            hosts.add(n)
    hosts.write_hosts_files()
    (work / "proc").mkdir(parents=True, exist_ok=True)
    return {n: start_service(hosts, doc, n, base, work) for n in names}


def start_service(hosts: Hosts, doc: dict, name: str, base: Path, work: Path) -> dict:
    """Start service ``name``'s command on its host (its log appended to); its mounts and log path."""
    svc = doc["services"][name]
    m = service_mounts(doc, name, base, work / "volumes")
    env = {k: v for k, v in os.environ.items() if k in ("PATH", "HOME", "LANG", "PYTHONPATH")}
    env.update({"PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    env.update({k: mapped(str(v), m) for k, v in (svc.get("environment") or {}).items()})
    if "FLEXMLFD_HEALTH_FILE" in env:  # each "container" its own /tmp
        env["FLEXMLFD_HEALTH_FILE"] = str(work / "proc" / f"{name}.health")
    argv = [sys.executable, "-m", "fleet.cli", *[mapped(str(a), m) for a in svc["command"]]]
    log = work / "proc" / f"{name}.log"
    hosts.start(name, argv, env, log)
    return {"mounts": m, "log": log}


def restart_by_policy(hosts: Hosts, doc: dict, name: str, base: Path, work: Path) -> bool:
    """What Docker does when service ``name``'s container has exited: start it again, with the same
    command, if its ``restart`` policy says so for that exit status. True if it was started again."""
    code = hosts.procs[name].wait()
    policy = doc["services"][name].get("restart", "no")
    if policy in ("always", "unless-stopped") or (policy.startswith("on-failure") and code != 0):
        start_service(hosts, doc, name, base, work)
        return True
    return False


def healthcheck(hosts: Hosts, doc: dict, name: str, base: Path, work: Path, timeout: float = 60.0) -> int:
    """Run service ``name``'s compose healthcheck (``CMD-SHELL ...``, with Compose's ``$$`` unescaped) on
    its host, as Docker would, with the health file ``start_service`` gave it; its exit status."""
    svc = doc["services"][name]
    env = {k: v for k, v in os.environ.items() if k in ("PATH", "HOME", "LANG")}
    env["FLEXMLFD_HEALTH_FILE"] = str(work / "proc" / f"{name}.health")
    test = svc["healthcheck"]["test"]
    assert test[0] == "CMD-SHELL" and len(test) == 2, test
    ns = hosts.hosts[name]["ns"]
    return subprocess.run(
        ["ip", "netns", "exec", ns, "sh", "-c", test[1].replace("$$", "$")],
        env=env,
        capture_output=True,
        timeout=timeout,
    ).returncode
