"""The compose deployment on a real Docker engine (issue 27), as a user runs it: the image built from
the checkout, the files made by `flexmlfd credentials` and `flexmlfd compose` in folders of their own
(no source tree there), `docker compose up -d` and `docker compose wait clock` (the README's commands).

The engine is ../shared/tools/docker-sandbox's (Debian's dockerd, Compose v2, a stand-in
python:3.11-slim; tests/docker_engine.py): brought up for this module if none answers, and stopped
at its end only if this module started it. If it cannot come up, the tests fail saying why. One image
build serves the module (a fixture). Needs root (dockerd, iptables), as the netns compose tests do.

Measured figures (build time, image size, time to healthy, time to rejoin) are printed, not asserted.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from fleet.logs.reader import read_mcap, session_summary
from lci.log import read_log
from tests.docker_engine import Engine, Project, build, image_size_mb, run

pytestmark = pytest.mark.integration
FLEX = [sys.executable, "-m", "fleet.cli"]
ROBOT_UID = 10001  # the image's user (Dockerfile, fleet/deploy/entrypoint.sh)
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "external_robot" / "robot.py"


@pytest.fixture(scope="module")
def image():
    if os.geteuid() != 0:
        pytest.skip("a Docker engine here needs root (dockerd, iptables): run the suite as root, as CI does")
    engine = Engine()
    why = engine.up()
    if why:
        pytest.fail(f"no Docker engine: ../shared/tools/docker-sandbox up did not bring one up: {why}")
    try:
        build_s = build()
        yield {"build_s": build_s, "size_mb": image_size_mb()}
    finally:
        engine.down()


def report(capsys, text: str) -> None:
    with capsys.disabled():
        print(f"\n[docker engine] {text}")


def flexmlfd(folder: Path, *args: str, stdout=None) -> None:
    subprocess.run([*FLEX, *args], cwd=folder, check=True, stdout=stdout or subprocess.DEVNULL)


def make_project(folder: Path, name: str, fleet: list[str], compose: list[str] = (), creds: list[str] = ()) -> Project:
    folder.mkdir(parents=True)
    flexmlfd(folder, "credentials", "beacon_homing", *fleet, *creds, "--out", "secrets")
    with open(folder / "docker-compose.yml", "w") as f:
        flexmlfd(folder, "compose", "beacon_homing", *fleet, *compose, stdout=f)
    p = Project(folder, name)
    p.compose("config", "-q")  # Compose itself takes the file
    p.down()  # a project of this name left by a killed run
    return p


def ticks(out: Path) -> int:
    try:
        return len((out / "clock.jsonl").read_text().splitlines())
    except OSError:
        return 0


def wait_until(what: str, cond, timeout: float, p: Project | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.5)
    states = p.states() if p is not None else {}
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}; containers: {states}")


def logged_after(p: Project, service: str, t: float, text: str) -> float | None:
    return next((ts for ts, line in p.logs(service) if ts > t and text in line), None)


def wait_clock(p: Project, timeout: float = 900) -> int:
    """The README's `docker compose wait clock`: the clock's exit status once the session has ended."""
    r = p.compose("wait", "clock", timeout=timeout, check=False)
    assert "no containers" not in r.stderr, r.stderr  # it waits for a running container only
    return r.returncode


def exit_status(p: Project, service: str, timeout: float = 120) -> int:
    wait_until(f"{service} to end", lambda: p.inspect(service)["State"]["Status"] == "exited", timeout, p)
    return p.inspect(service)["State"]["ExitCode"]


def external_robot(p: Project, rid: str, robots: int, seed: int, log: Path) -> subprocess.Popen:
    """examples/external_robot (a program that imports nothing of flexmlfd) as ``rid``, from this host
    through the router's published port, with ``rid``'s own credentials file (README, "A robot of your
    own in a compose fleet")."""
    argv = [sys.executable, str(EXAMPLE), "--fleet", "beacon", "--id", rid, "--robots", str(robots)]
    argv += ["--seed", str(seed), "--turn-rps", "0.3"]  # the config's world (its beacons are the default)
    argv += ["--zenoh-config", str(p.folder / "secrets" / f"{rid}.json5"), "--connect", "tcp/127.0.0.1:7447"]
    with open(log, "w") as f:
        return subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env={"PATH": os.environ["PATH"]})


def test_the_compose_fleet_learns_heals_a_robot_and_the_policy_service_and_fills_its_runs_volume(
    tmp_path, image, capsys
):
    """Three robots, robot3 a program of the user's own (``--external-robot robot3``: no container; it joins
    from the host with its credentials file); robot2's and the policy service's processes are killed."""
    report(capsys, f"image built in {image['build_s']:.0f} s, {image['size_mb']:.0f} MB")
    ext_args = ["--external-robot", "robot3"]
    p = make_project(tmp_path / "fleet", "flexmlfd-t27", ["--robots", "3", *ext_args], [], ext_args)
    doc = yaml.safe_load((p.folder / "docker-compose.yml").read_text())
    assert "file" not in doc["configs"]["task"] and str(tmp_path) not in json.dumps(doc["configs"])
    assert "robot3" not in doc["services"] and "lci-robot3" in doc["services"]
    ext = None
    try:
        p.watch()
        t_up = time.time()
        p.compose("up", "-d", "--no-build")
        ext = external_robot(p, "robot3", 3, 1, tmp_path / "external.log")
        out = p.volume() / "compose"
        services = p.services()
        wait_until("every service healthy", lambda: set(p.healthy_after(t_up)) == set(services), 180, p)
        healthy = p.healthy_after(t_up)
        slowest = max(healthy, key=healthy.get)
        report(
            capsys,
            f"healthy after `up -d` started them: max {healthy[slowest]:.1f} s ({slowest}), "
            f"{', '.join(f'{s} {v:.1f}' for s, v in sorted(healthy.items()))} (load {os.getloadavg()[0]:.1f})",
        )
        # every role runs as the image's user, not root, and still read its secrets
        for s in ("router", "robot1", "lci-robot1", "clock"):
            status = p.compose("exec", "-T", s, "grep", "^Uid:", "/proc/1/status").stdout.split()
            assert status[1:] == [str(ROBOT_UID)] * 4, (s, status)  # real, effective, saved, fs
        wait_until("30 ticks decided", lambda: ticks(out) >= 30, 300, p)
        # a robot's and the policy service's processes SIGKILLed from the host, as a crash would
        killed = {s: p.crash(s) for s in ("robot2", "policy")}
        t_back = wait_until(
            "robot2 rejoined the lockstep",
            lambda: logged_after(p, "robot2", killed["robot2"], "rejoined at tick"),
            300,
            p,
        )
        policy_up = wait_until(
            "the policy service up again",
            lambda: logged_after(p, "policy", killed["policy"], "policy service up"),
            300,
            p,
        )
        restarts = {s: p.inspect(s)["RestartCount"] for s in killed}
        assert all(n >= 1 for n in restarts.values()), restarts
        report(
            capsys,
            f"SIGKILL of robot2 and policy: robot2 back in the lockstep {t_back - killed['robot2']:.1f} s after, "
            f"policy service up {policy_up - killed['policy']:.1f} s after (load {os.getloadavg()[0]:.1f})",
        )
        status = wait_clock(p)
        wall = time.time() - t_up
        assert status == 0, f"the clock exited {status}: {p.log_text('clock')[-3000:]}"
        report(capsys, f"session ended {wall:.0f} s after `up -d` ({ticks(out)} ticks)")
        # the runs volume: summary.json (the clock's --summary), the demonstration logs, the recording
        summary = json.loads((out / "summary.json").read_text())
        assert summary["learned"] is True and json.loads((out / "episodes.json").read_text())["learned"] is True
        for rid in ("robot1", "robot2", "robot3"):
            log = out / "logs" / f"{rid}.mcap"
            assert log.stat().st_uid == ROBOT_UID
            recs = [r for _, r, _ in read_log(log).records]
            assert summary["demonstrations_per_robot"][rid] == sum(r.kind == "demonstration" for r in recs), rid
        log_summary = run(*FLEX, "log", "summary", str(out / "session.mcap")).stdout
        again = json.loads(log_summary)
        assert again["learned"] is True
        assert again["demonstrations_per_robot"] == summary["demonstrations_per_robot"]
        assert not read_mcap(out / "session.mcap").truncated
        # everyone ended on the clock's stop tick, with status 0 (the router serves on until `down`)
        wait_until(
            "every service but the router to end",
            lambda: all(not v.startswith("running") for s, v in p.states().items() if s != "router"),
            60,
            p,
        )
        states = p.states()
        assert all(v == "exited 0" for s, v in states.items() if s != "router"), states
        assert ext.wait(timeout=60) == 0, (tmp_path / "external.log").read_text()[-2000:]  # at the stop tick
    finally:
        if ext is not None and ext.poll() is None:
            ext.kill()
        p.down()


def test_two_hosts_as_two_compose_projects_host_b_reaching_a_through_the_bridge(tmp_path, image, capsys):
    """The README's two-host walk-through: host A (the router and most of the fleet) and host B
    (robot2 and its LCI: its compose file, its two secrets, nothing else) as two compose projects on
    one engine; B's services reach A's router at the address the engine's bridge gives the host, where
    A publishes port 7447, and so do A's own (every ZENOH_CONFIG names the same endpoint)."""
    bridge = run("docker", "network", "inspect", "bridge", "-f", "{{(index .IPAM.Config 0).Gateway}}").stdout.strip()
    endpoint = f"tcp/{bridge}:7447"
    fleet = ["--robots", "2", "--policy", "common", "--seed", "3"]
    a_only = "router,policy,teacher,recorder,clock,robot1,lci-robot1"
    a = make_project(tmp_path / "a", "flexmlfd-t27a", fleet, ["--only", a_only], ["--endpoint", endpoint])
    (tmp_path / "b" / "secrets").mkdir(parents=True)
    for name in ("robot2", "lci-robot2"):  # host B needs only its own services' secrets
        shutil.copy2(a.folder / "secrets" / f"{name}.json5", tmp_path / "b" / "secrets")
    with open(tmp_path / "b" / "docker-compose.yml", "w") as f:
        b_only = ["--router", endpoint, "--only", "robot2,lci-robot2"]
        flexmlfd(tmp_path / "b", "compose", "beacon_homing", *fleet, *b_only, stdout=f)
    b = Project(tmp_path / "b", "flexmlfd-t27b")
    b.compose("config", "-q")
    b.down()
    try:
        t0 = time.time()
        b.compose("up", "-d")  # first: its services keep trying until A's router is there; no source tree, no build
        a.compose("up", "-d", "--no-build")
        status = wait_clock(a)
        assert status == 0, f"host A's clock exited {status}: {a.log_text('clock')[-3000:]}"
        report(capsys, f"two hosts: session ended {time.time() - t0:.0f} s after the first `up -d`")
        for s in ("robot2", "lci-robot2"):
            assert exit_status(b, s) == 0, (s, b.log_text(s)[-2000:])
        out_a, out_b = a.volume() / "compose", b.volume() / "compose"
        assert json.loads((out_a / "summary.json").read_text())["learned"] is True
        # robot2's demonstrations are on host B's volume, robot1's on A's; A's recorder heard robot2
        assert not (out_a / "logs" / "robot2.mcap").exists() and not (out_b / "logs" / "robot1.mcap").exists()
        b_recs = [r for _, r, _ in read_log(out_b / "logs" / "robot2.mcap").records]
        assert b_recs and all(r.teacher == "sim" for r in b_recs)
        session = session_summary(read_mcap(out_a / "session.mcap"))
        assert session["demonstrations_per_robot"]["robot2"] == sum(r.kind == "demonstration" for r in b_recs)
    finally:
        b.down()
        a.down()
