"""Faults, as they happen to a real session: every component its own OS process over real Zenoh,
killed or signalled from outside (DESIGN.md, "Faults"; docs/ARCHITECTURE.md, "Faults")."""

import json
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fleet.launch.launcher import overrides_from, run
from fleet.launch.processes import Proc
from fleet.logs.reader import read_mcap
from lci.log import read_log
from tests.conftest import CONFIG, ROOT

pytestmark = pytest.mark.integration
UP = re.compile(r" up(?: \(|:| in )")  # a role's "... up (...)", "... up: ..." or "fleet up in" line
RECORDING = re.compile(r"recorder \w+: recording ")


def teacher_acks(out: Path) -> list[dict]:
    try:
        with open(out / "teacher-sim.jsonl") as f:
            return [json.loads(line) for line in f if line.endswith("\n")]
    except FileNotFoundError:
        return []


def left_behind(out: Path) -> list[str]:
    """Processes still running that were started for this session (their command line names OUT)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(out) in cmd:
            found.append(f"{d.name}: {cmd}")
    return found


def logged(out: Path, rid: str) -> dict:
    got = read_log(out / "logs" / f"{rid}.mcap")
    recs = [r for _, r, _ in got.records]
    return {
        "demonstrations": sum(r.kind == "demonstration" for r in recs),
        "corrections": sum(r.kind == "correction" for r in recs),
        "by_seq": {r.seq: r for r in recs},
        "modes": [m.mode for _, m, _ in got.modes],
    }


def check_agrees_with_logs(out: Path, s: dict) -> None:
    """summary.json's counts are what the robots' MCAP logs hold, and every command the teacher saw
    acknowledged is in its robot's log with the action the teacher gave."""
    assert json.loads((out / "summary.json").read_text()) == s
    acks = [a for a in teacher_acks(out) if a["ok"] and a["kind"] != "mode"]
    for rid in s["demonstrations_per_robot"]:
        got = logged(out, rid)
        assert (got["demonstrations"], got["corrections"]) == (
            s["demonstrations_per_robot"][rid],
            s["corrections_per_robot"][rid],
        ), rid
        for a in acks:
            if a["robot"] == rid:
                rec = got["by_seq"][a["seq"]]
                assert (rec.kind, rec.action) == (a["kind"], a["action"])
        # every mode change acknowledged is in the log, in order (the log may hold one more whose
        # acknowledgement a killed teacher never wrote down)
        switched = iter(got["modes"])
        assert all(
            a["action"] in switched for a in teacher_acks(out) if a["ok"] and a["kind"] == "mode" and a["robot"] == rid
        ), (rid, got["modes"])


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signalled_run_stops_cleanly_writes_its_summary_and_says_it_was_interrupted(tmp_path, sig):
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "fleet.cli", "run", str(CONFIG), "--robots", "3", "--seed", "3", "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while len(teacher_acks(out)) < 10 and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.poll() is None, "the run ended before it was signalled"
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + sig, stderr[-3000:]
    assert f"interrupted by {sig.name}; exit status {128 + sig}" in stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] == sig.name and s["learned"] is False and s["ticks"] > 0
    assert "demonstrations" in stdout  # the table of the session so far
    check_agrees_with_logs(out, s)
    # every process stopped by itself on the clock's stop tick, none had to be signalled or killed
    assert "did not stop" not in stderr and "ended with exit status" not in stderr, stderr[-3000:]
    assert not left_behind(out)
    assert (out / "teacher-sim.json").exists()  # the teacher's own account, written as it stopped


def test_a_process_that_keeps_dying_ends_the_run_naming_it_and_quoting_its_log(tmp_path):
    killed: list[int] = []

    def keep_killing(procs, _settings):
        robot = next(p for p in procs if p.role == "robot" and p.ident == "robot2")

        def loop():
            while len(killed) < 3:
                pid = robot.popen.pid
                if pid not in killed and robot.popen.poll() is None:
                    killed.append(pid)
                    os.kill(pid, signal.SIGKILL)
                time.sleep(0.05)

        threading.Thread(target=loop, daemon=True).start()

    with pytest.raises(RuntimeError) as err:
        run(
            str(CONFIG),
            str(tmp_path),
            overrides_from(2, "common", 1, extra={"supervision.max_restarts": 2}),
            on_started=keep_killing,
        )
    msg = str(err.value)
    assert "robot robot2 exited with -9" in msg and "at most 2 restarts" in msg, msg
    assert f"The last lines of {tmp_path / 'proc' / 'robot-robot2.log'}:" in msg, msg
    assert len(killed) == 3
    assert not left_behind(tmp_path)


def test_chaos_any_role_killed_the_session_heals_learns_and_loses_nothing(tmp_path):
    """SIGKILLs of every role (robot, LCI, policy service, teacher, clock, recorder), two at a time in a
    seeded random order, each pair after a few more acknowledged commands: every one is restarted,
    rejoins and recovers what it owned."""
    order = ["robot", "lci", "policy", "teacher", "clock", "recorder"]
    random.Random(16).shuffle(order)
    kills: list[str] = []
    health: dict[str, int] = {}

    def chaos(procs, settings):
        def check_health():
            # the compose healthcheck's command, through the run's own rendezvous: up / not up
            clock_log = next(p for p in procs if p.role == "clock").log_path
            while "fleet up" not in clock_log.read_text():
                time.sleep(0.05)
            for who in ("policy/service", "robot/robot9"):
                health[who] = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "fleet.cli",
                        "alive",
                        str(CONFIG),
                        who,
                        "--timeout",
                        "2",
                        *settings.to_args(),
                    ],
                    cwd=ROOT,
                    capture_output=True,
                ).returncode

        def loop():
            rng = random.Random(7)
            for pair in (order[0:2], order[2:4], order[4:6]):
                victims = [rng.choice([p for p in procs + recorder if p.role == role]) for role in pair]
                want = len(teacher_acks(tmp_path)) + 6
                while len(teacher_acks(tmp_path)) < want:
                    time.sleep(0.05)
                ups = {}
                for p in victims:
                    up = RECORDING if p.role == "recorder" else UP
                    ups[p.role] = (up, len(up.findall(p.log_path.read_text())))
                    os.kill(p.popen.pid, signal.SIGKILL)
                    kills.append(f"{p.role} {p.ident}")
                for p in victims:  # restarted and up again before the next kills
                    up, n = ups[p.role]
                    while len(up.findall(p.log_path.read_text())) <= n:
                        time.sleep(0.05)

        threading.Thread(target=loop, daemon=True).start()
        threading.Thread(target=check_health, daemon=True).start()

    recorder = []
    real_start = Proc.start

    def start(self, env):  # the launcher starts the recorder outside procs: keep a hand on it
        if self.role == "recorder" and not recorder:
            recorder.append(self)
        real_start(self, env)

    Proc.start = start
    try:
        s = run(
            str(CONFIG),
            str(tmp_path),
            overrides_from(3, "common", 5),
            on_started=chaos,
            record=str(tmp_path / "session.mcap"),
        )
    finally:
        Proc.start = real_start
    assert len(kills) == len(order), kills
    assert health == {"policy/service": 0, "robot/robot9": 1}
    # the recorder went on in a second file; the first one's complete chunks are all readable
    assert read_mcap(tmp_path / "session.mcap").kind == "session"
    second = read_mcap(tmp_path / "session.1.mcap")
    assert second.kind == "session" and not second.truncated
    assert s["learned"] is True
    check_agrees_with_logs(tmp_path, s)
    logs = {p.stem: p.read_text() for p in (tmp_path / "proc").glob("*.log")}
    for k in kills:
        role, ident = k.split()
        name = {"policy": "policy-service", "teacher": "teacher-sim", "clock": "clock", "recorder": "recorder"}.get(
            role, f"{role}-{ident}"
        )
        up = RECORDING if role == "recorder" else UP
        assert len(up.findall(logs[name])) >= 2, (k, logs[name][-2000:])  # it came up again
    assert not left_behind(tmp_path)


def test_a_resumed_session_keeps_the_earlier_ones_records_and_its_summary_counts_both(tmp_path):
    first = run(str(CONFIG), str(tmp_path), overrides_from(2, "common", 4, extra={"clock.max_training_s": 60}))
    assert first["learned"] is False  # stopped by the training cap
    first_acks = teacher_acks(tmp_path)
    first_events = (tmp_path / "events.jsonl").read_text()
    assert first_acks and first_events
    s = run(str(CONFIG), str(tmp_path), overrides_from(2, "common", 4), resume=True)
    assert s["learned"] is True
    kept = tmp_path / "earlier" / "1"
    assert json.loads((kept / "summary.json").read_text()) == first
    assert (kept / "events.jsonl").read_text() == first_events
    assert [json.loads(line) for line in open(kept / "teacher-sim.jsonl")] == first_acks
    # the demonstration logs went on: the resumed summary counts the first session's demonstrations too,
    # and every command acknowledged in either session is in them
    check_agrees_with_logs(tmp_path, s)
    assert s["demonstrations_total"] >= first["demonstrations_total"]
    for a in (a for a in first_acks if a["ok"] and a["kind"] != "mode"):  # (modes: check_agrees_with_logs)
        rec = logged(tmp_path, a["robot"])["by_seq"][a["seq"]]
        assert (rec.kind, rec.action) == (a["kind"], a["action"])


def test_a_process_that_exits_0_before_the_clocks_stop_is_restarted(tmp_path, caplog):
    """Issue 17: a role that ends with status 0 while the session goes on (told to stop by something
    other than the clock) is restarted like one that died, and the session still learns."""
    told: list[int] = []

    def terminate_an_lci(procs, _settings):
        lci = next(p for p in procs if p.role == "lci" and p.ident == "robot2")

        def go():
            deadline = time.monotonic() + 120
            while len(teacher_acks(tmp_path)) < 6 and time.monotonic() < deadline:
                time.sleep(0.05)
            told.append(lci.popen.pid)
            lci.popen.send_signal(signal.SIGTERM)  # a role told to stop exits with status 0

        threading.Thread(target=go, daemon=True).start()

    with caplog.at_level("WARNING", logger="fleet.launch.launcher"):
        s = run(str(CONFIG), str(tmp_path), overrides_from(2, "common", 1), on_started=terminate_an_lci)
    assert told and s["learned"] is True
    assert "lci robot2 exited with 0 before the clock's stop" in caplog.text
    assert "rebuilt policy" in (tmp_path / "proc" / "lci-robot2.log").read_text()
    check_agrees_with_logs(tmp_path, s)
    assert not left_behind(tmp_path)
