"""A real Docker engine for the compose tests and benchmarks: ``../shared/tools/docker-sandbox`` (Debian's
dockerd, Compose v2 from PyPI, a stand-in ``python:3.11-slim``; see its header) and a compose project
run on it as a user would, with the generated files in a folder of their own (no source tree there).

``Engine.up`` starts the sandbox's engine if none answers (and ``down`` stops only one it started);
``build`` builds ``flexmlfd:latest`` from the checkout with Compose (BuildKit); ``Project`` is one
compose project: ``up -d``, ``wait``, a service's container, its logs with timestamps, SIGKILL of its
process from the host (a crash, not a ``docker kill``, which Docker counts as a stop), and the runs
volume read from the host (its mount point).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SANDBOX = ROOT.parent / "shared" / "tools" / "docker-sandbox"
IMAGE = "flexmlfd:latest"


def run(*argv: str, cwd: Path | None = None, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(list(argv), cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r


def engine_answers() -> bool:
    return shutil.which("docker") is not None and run("docker", "info", check=False, timeout=60).returncode == 0


class Engine:
    """The sandbox's engine: ``up`` (True if this process started it), ``down`` (only then)."""

    def __init__(self) -> None:
        self.started = False

    def up(self) -> str:
        """Bring the engine up; returns what went wrong ("" when it is ready)."""
        if engine_answers():
            return ""
        if not SANDBOX.exists():
            return f"{SANDBOX} is not there"
        r = run(str(SANDBOX), "up", check=False, timeout=900)
        if r.returncode != 0 or not engine_answers():
            return f"docker-sandbox up exited {r.returncode}: {(r.stdout + r.stderr)[-2000:]}"
        self.started = True
        return ""

    def down(self) -> None:
        if self.started:
            run(str(SANDBOX), "down", check=False, timeout=300)
            self.started = False


def build(context: Path = ROOT, timeout: float = 1500) -> float:
    """``docker compose build`` of the image from ``context`` (BuildKit, as ``up --build`` does); seconds."""
    t0 = time.monotonic()
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"flexmlfd-build-{os.getpid()}.yml"
    tmp.write_text(f"services:\n  image:\n    image: {IMAGE}\n    build: {context}\n")
    try:
        run("docker", "compose", "-f", str(tmp), "-p", f"flexmlfd-build-{os.getpid()}", "build", timeout=timeout)
    finally:
        tmp.unlink(missing_ok=True)
    return time.monotonic() - t0


def image_size_mb(image: str = IMAGE) -> float:
    return int(run("docker", "image", "inspect", "-f", "{{.Size}}", image).stdout.strip()) / 1e6


def parse_time(s: str) -> float:
    """A Docker timestamp (RFC 3339, nanoseconds) as epoch seconds."""
    s = s.strip()
    if s.startswith("0001-"):
        return 0.0
    head, _, frac = s.rstrip("Z").partition(".")
    t = _dt.datetime.fromisoformat(head).replace(tzinfo=_dt.UTC).timestamp()
    return t + (float("0." + frac[:9]) if frac else 0.0)


class Project:
    """One compose project: the generated ``docker-compose.yml`` and ``secrets/`` in ``folder``."""

    def __init__(self, folder: Path, name: str):
        self.folder, self.name = Path(folder), name
        self._watch: subprocess.Popen | None = None
        self._events = self.folder / "engine-events.jsonl"

    def compose(self, *args: str, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
        return run("docker", "compose", "-p", self.name, *args, cwd=self.folder, timeout=timeout, check=check)

    def container(self, service: str) -> str:
        ids = self.compose("ps", "-a", "-q", service).stdout.split()
        if not ids:
            raise AssertionError(f"{self.name}: no container for {service}")
        return ids[0]

    def inspect(self, service: str) -> dict:
        return json.loads(run("docker", "inspect", self.container(service)).stdout)[0]

    def services(self) -> list[str]:
        return self.compose("config", "--services").stdout.split()

    def states(self) -> dict[str, str]:
        """service -> "running (healthy)", "exited 0", "restarting"..."""
        out = {}
        for s in self.services():
            st = self.inspect(s)["State"]
            health = st.get("Health", {}).get("Status")
            out[s] = st["Status"] + (f" {st['ExitCode']}" if st["Status"] == "exited" else "")
            out[s] += f" ({health})" if health and st["Status"] == "running" else ""
        return out

    def logs(self, service: str) -> list[tuple[float, str]]:
        """Every line the service's container printed (all its restarts), with Docker's timestamp."""
        r = run("docker", "logs", "-t", self.container(service), check=False)
        out = []
        for line in (r.stdout + r.stderr).splitlines():
            ts, _, text = line.partition(" ")
            try:
                out.append((parse_time(ts), text))
            except ValueError:
                continue
        return sorted(out)

    def log_text(self, service: str) -> str:
        return "\n".join(t for _, t in self.logs(service))

    def pid(self, service: str) -> int:
        return int(self.inspect(service)["State"]["Pid"])

    def crash(self, service: str) -> float:
        """SIGKILL the service's process from the host, as a crash would kill it; when (epoch s)."""
        pid = self.pid(service)
        assert pid > 0, f"{service} is not running"
        os.kill(pid, 9)
        return time.time()

    def volume(self, name: str = "runs") -> Path:
        """The named volume's folder on this host (the engine's own; readable as root)."""
        return Path(run("docker", "volume", "inspect", "-f", "{{.Mountpoint}}", f"{self.name}_{name}").stdout.strip())

    def watch(self) -> None:
        """Record the engine's start, die and health events for this project from now on (the engine
        keeps only its last 256 events, and every healthcheck makes three)."""
        self.unwatch()
        f = open(self._events, "w")
        self._watch = subprocess.Popen(
            ["docker", "events", "--filter", "type=container",
             "--filter", f"label=com.docker.compose.project={self.name}",
             "--filter", "event=start", "--filter", "event=die", "--filter", "event=health_status",
             "--format", "{{json .}}"],
            stdout=f, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        f.close()
        time.sleep(0.5)  # subscribed before anything happens

    def unwatch(self) -> None:
        if self._watch is not None:
            self._watch.terminate()
            self._watch.wait(10)
            self._watch = None

    def events(self, since: float = 0.0) -> list[tuple[float, str, str]]:
        """What ``watch`` recorded after ``since`` (epoch s): (epoch s, service, action), e.g. "start",
        "die", "health_status: healthy"."""
        out = []
        lines = self._events.read_text().splitlines() if self._events.exists() else []
        for line in lines:
            try:
                e = json.loads(line)
            except ValueError:  # the last line, being written
                continue
            service = e.get("Actor", {}).get("Attributes", {}).get("com.docker.compose.service", "?")
            if e["timeNano"] / 1e9 >= since:
                out.append((e["timeNano"] / 1e9, service, e.get("Action") or e.get("status", "")))
        return out

    def healthy_after(self, since: float) -> dict[str, float]:
        """Per service: seconds from its container's first start after ``since`` to its first "healthy"."""
        started: dict[str, float] = {}
        healthy: dict[str, float] = {}
        for t, service, action in self.events(since):
            if action == "start":
                started.setdefault(service, t)
            elif action == "health_status: healthy" and service in started:
                healthy.setdefault(service, t - started[service])
        return healthy

    def down(self) -> None:
        self.unwatch()
        self.compose("down", "-v", "--remove-orphans", "-t", "20", check=False, timeout=300)
