"""A robot that is not ours joins a fleet (issue 24, item 6): examples/external_robot/robot.py, written
against docs/robot-contract.md in plain zenoh-python, is one robot of a beacon homing fleet whose other
robots are the PyBullet ones, and the fleet learns, in lockstep and in wall mode."""

import ast
import importlib.util
import json
import os
import stat
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from fleet.bus.trust import KEYS_ENV, PUT, REPLY, Keyring, Signer, session_roster
from fleet.config import ConfigError
from fleet.launch.launcher import overrides_from, run
from lci.log import read_log
from tests.conftest import CONFIG, ROOT

EXAMPLE = ROOT / "examples" / "external_robot" / "robot.py"
OURS = {"fleet", "sim", "lci", "policy_service", "tests", "flexmlfd"}


def imported(path: Path) -> set[str]:
    """The top-level names of every module ``path`` imports, anywhere in it."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "a relative import"
            names.add(node.module.split(".")[0])
    return names


def test_the_example_imports_nothing_of_flexmlfd():
    names = imported(EXAMPLE)
    assert not names & OURS
    assert names - set(sys.stdlib_module_names) - {"__future__"} == {"zenoh", "numpy"}
    # and it runs with every flexmlfd package made unimportable
    blocked = sorted(OURS)
    block = (
        f"import sys; sys.modules.update(dict.fromkeys({blocked!r})); import runpy; sys.argv = ['robot.py', '--help']; "
    )
    done = subprocess.run(
        [sys.executable, "-c", block + f"runpy.run_path({str(EXAMPLE)!r}, run_name='__main__')"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert "--info" in done.stdout


def test_the_examples_signature_is_the_sessions():
    spec = importlib.util.spec_from_file_location("external_robot", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    roster = session_roster(["robot1", "robot2", "robot3"])
    mine = mod.Signing(json.loads(Keyring.derive("s3cret", roster, "robot/robot3").to_json()))
    clock, lci = (Signer(Keyring.derive("s3cret", roster, who)) for who in ("clock/main", "lci/robot3"))
    key, payload = "flexmlfd/beacon/robot/robot3/pose", b'{"tick":1}'
    att = mine.sign(b"P", key, payload)
    assert clock.check(key, payload, att) is None and lci.check(key, payload, att) is None  # every member's MAC
    assert "a replay" in clock.check(key, payload, att)
    assert "may not put" in clock.check(
        key.replace("robot3", "robot1"), payload, mine.sign(b"P", key.replace("robot3", "robot1"), payload)
    )
    # and it checks what the members sign: the clock's tick, its LCI's action, not another's
    tick = clock.put("flexmlfd/beacon/clock", b"{}")
    assert mine.check(
        b"P", "flexmlfd/beacon/clock", b"{}", SimpleNamespace(to_bytes=lambda: tick), mod.owned_by("clock")
    ) == (None, ("clock/main", bytes(16)))
    again = mine.check(
        b"P", "flexmlfd/beacon/clock", b"{}", SimpleNamespace(to_bytes=lambda: tick), mod.owned_by("clock")
    )
    assert "a replay" in again[0]
    act = lci.put("flexmlfd/beacon/robot/robot3/action", b"{}")
    assert (
        "does not own"
        in mine.check(
            b"P",
            "flexmlfd/beacon/robot/robot3/action",
            b"{}",
            SimpleNamespace(to_bytes=lambda: act),
            mod.owned_by("lci", "robot2"),
        )[0]
    )
    # a reply to a member's query: bound to its nonce
    q, nonce = lci.query("flexmlfd/beacon/robot/robot3/state/shared/*", b"")
    why, auth = mine.check(
        b"Q", "flexmlfd/beacon/robot/robot3/state/shared/*", b"", SimpleNamespace(to_bytes=lambda: q), lambda s: True
    )
    assert why is None and auth == ("lci/robot3", nonce)
    k = "flexmlfd/beacon/robot/robot3/state/shared/myBeaconID"
    reply = mine.sign(b"R", k, b"{}", nonce, ["lci/robot3"])
    assert lci.check_reply(k, b"{}", reply, nonce, set()) is None
    assert PUT == b"P" and REPLY == b"R"


def test_an_external_robot_not_in_the_fleet_stops_the_run_before_anything_starts(tmp_path):
    with pytest.raises(ConfigError, match=r"robots.external = \['robot9'\]: not a robot of this fleet"):
        run(str(CONFIG), str(tmp_path), overrides_from(2, "individual", 1, extra={"robots.external": ["robot9"]}))
    assert not (tmp_path / "proc").exists()


class External:
    """Starts the example as the external robot once the launcher has started the fleet (on_started),
    from the OUT/external-<id>.json the launcher wrote; ``close`` waits for it (it ends at the stop tick)."""

    def __init__(self, out: Path, rid: str, by_args: bool = False):
        self.out, self.rid, self.proc, self.info, self.by_args = out, rid, None, None, by_args

    def __call__(self, procs, child) -> None:
        path = self.out / f"external-{self.rid}.json"
        self.info = json.loads(path.read_text())
        self.mode = stat.S_IMODE(path.stat().st_mode)
        assert not any(p.role == "robot" and p.ident == self.rid for p in procs)  # not started by the launcher
        argv, env = [sys.executable, str(EXAMPLE), "--info", str(path)], None
        if self.by_args:  # everything on its command line, the token in its environment, as a person would
            i = self.info
            argv = [
                sys.executable,
                str(EXAMPLE),
                "--fleet",
                i["fleet"],
                "--id",
                self.rid,
                "--robots",
                ",".join(i["robots"]),
            ]
            argv += ["--clock", i["clock"]["mode"], "--seed", str(i["seed"]), "--mode", i["zenoh"]["mode"]]
            argv += [a for ep in i["zenoh"]["connect"] for a in ("--connect", ep)]
            argv += ["--turn-rps", str(i["world"]["turn_rps"]), "--beacons", "0,1.7;-1.6,-0.9;1.6,-0.9"]
            env = {**os.environ, KEYS_ENV: json.dumps(i["keys"])}
        log = open(self.out / "external.log", "w")
        self.proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env)
        log.close()

    def close(self) -> int | None:
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None


def run_with_external(out: Path, robots: int, rid: str, extra: dict, by_args: bool = False) -> tuple[dict, External]:
    ext = External(out, rid, by_args)
    try:
        s = run(
            str(CONFIG),
            str(out),
            overrides_from(robots, "individual", 1, extra={"robots.external": [rid], **extra}),
            on_started=ext,
        )
    finally:
        rc = ext.close()
    ext.rc = rc
    return s, ext


def check_session(out: Path, s: dict, ext: External, robots: int, rid: str) -> None:
    assert ext.rc == 0, (out / "external.log").read_text()[-2000:]
    assert ext.mode == 0o600 and ext.info["robot"] == rid and ext.info["fleet"] == "beacon"
    assert ext.info["keys"]["me"] == f"robot/{rid}" and "token" not in ext.info  # its keys, not the secret
    assert not (out / "proc" / f"robot-{rid}.log").exists()
    assert s["learned"] is True, s
    assert set(s["demonstrations_per_robot"]) == {f"robot{i + 1}" for i in range(robots)}
    assert s["demonstrations_per_robot"][rid] > 0
    recs = [r for _, r, _ in read_log(out / "logs" / f"{rid}.mcap").records]
    assert sum(r.kind == "demonstration" for r in recs) == s["demonstrations_per_robot"][rid]
    assert set(recs[0].state.private) == {"B1_d", "B1_a", "B2_d", "B2_a", "B3_d", "B3_a"}
    # what the config names (--info), or every calculated feature the platform offers (told nothing of them)
    calculated = {"B1_full", "B2_full", "B3_full"} | ({"B1_nr", "B2_nr", "B3_nr"} if ext.by_args else set())
    assert set(recs[0].state.calculated) == calculated
    # every member took every message of the external robot: nothing dropped for a bad signature or value
    for log in (out / "proc").glob("*.log"):
        closed = [line for line in log.read_text().splitlines() if ": closed; " in line]
        assert closed and " 0 messages rejected" in closed[-1], f"{log.name}: {closed[-1:]}"


@pytest.mark.integration
def test_the_external_robot_joins_and_the_fleet_learns_in_lockstep(tmp_path):
    s, ext = run_with_external(tmp_path, 2, "robot2", {})  # one PyBullet teammate (3 robots: 1112 ticks, not 419)
    check_session(tmp_path, s, ext, 2, "robot2")
    assert ext.info["clock"]["mode"] == "lockstep"


@pytest.mark.integration
def test_the_external_robot_joins_and_the_fleet_learns_in_wall_time(tmp_path):
    # 20 simulated seconds per wall second; the cap bounds a session that would not learn (75 s of wall time).
    # The robot is given everything on its command line here, its token in its environment
    # The shipped 60-step certificate per robot is left out (issue 25's rule, measured in lockstep): in wall time
    # under load the robots keep meeting new states, and 80 episodes did not certify both (this test is about
    # the external robot joining; the lockstep one above keeps the certificate)
    extra = {"clock.mode": "wall", "clock.speed": 20.0, "clock.max_training_s": 1500.0, "clock.certify_steps": 0}
    s, ext = run_with_external(tmp_path, 2, "robot2", extra, by_args=True)
    check_session(tmp_path, s, ext, 2, "robot2")
    assert ext.info["clock"]["mode"] == "wall"


@pytest.mark.integration
def test_an_external_robot_that_never_comes_is_named_when_the_fleet_does_not_form(tmp_path, capsys):
    over = overrides_from(2, "individual", 1, extra={"robots.external": ["robot2"], "clock.form_timeout_s": 5.0})
    with pytest.raises(RuntimeError, match="robot/robot2"):
        run(str(CONFIG), str(tmp_path), over, progress=True)
    assert (tmp_path / "external-robot2.json").exists()
    # the status line counts it among the processes the fleet waits for, and says who must start it
    starting = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("starting: ")]
    assert "0/7 processes up: waiting for robot robot2 (external: start its program)" in starting[-1], starting
