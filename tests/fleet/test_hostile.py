"""Hostile peers on a running lockstep session (issue 17): every process its own OS process, real Zenoh.

A foreign peer (no session token) sends the messages of the issue's table — a pose with x = NaN, a
TrainRequest with a NaN point, a ClockTick with stop for the current tick, a TeacherTick for tick
10^18 — and more (a reset, an event and a demonstration in others' names, answers to the LCIs'
policy queries). A second one holds the session's token (a member gone wrong) and sends what only
the range and plausibility checks can catch. The run's summary must equal the same seed's summary
without them, no process may exit early, and every receiver's log must say why it dropped each.
"""

import json
import os
import subprocess
import sys
import threading

import pytest

from fleet.bus.trust import TOKEN_ENV
from fleet.launch.launcher import overrides_from, run
from tests.conftest import CONFIG, ROOT

pytestmark = pytest.mark.integration

TOKEN = "hostile-test-session-token"
WALL = ("wall_time_s", "clock_wall_time_s", "ticks_per_s")
RUN = dict(robots=3, policy="common", seed=2, extra={"clock.max_training_s": 500.0})


def attack(endpoint: str, after: int, token: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != TOKEN_ENV}
    cmd = [
        sys.executable,
        str(ROOT / "tests" / "rogue_client.py"),
        "--lockstep",
        "beacon",
        endpoint,
        "--after",
        str(after),
    ] + (["--token", token] if token else [])
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    lines = r.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines else {"error": r.stderr[-3000:]}


def test_hostile_peers_change_nothing_and_every_drop_is_explained(tmp_path, monkeypatch):
    monkeypatch.setenv(TOKEN_ENV, TOKEN)  # the launcher hands this one to its children instead of a fresh one
    base = run(str(CONFIG), str(tmp_path / "base"), overrides_from(**RUN))

    results: dict = {}
    procs: list = []
    threads: list = []

    def rogues(ps, settings):
        procs.extend(ps)
        for name, after, token in (("foreign", 20, None), ("insider", 60, TOKEN)):
            t = threading.Thread(
                target=lambda n=name, a=after, tk=token: results.__setitem__(n, attack(settings.connect[0], a, tk)),
                daemon=True,
            )
            t.start()
            threads.append(t)

    out = tmp_path / "attacked"
    hit = run(str(CONFIG), str(out), overrides_from(**RUN), on_started=rogues)
    for t in threads:
        t.join(timeout=120)

    for name in ("foreign", "insider"):
        r = results.get(name, {})
        assert "error" not in r and r.get("sent"), (name, r)
        assert r["tick_after"] < hit["ticks"], f"the {name} attack ended after the run: {r}"  # it hit a live fleet
    foreign, insider = results["foreign"], results["insider"]
    assert foreign["replies"]["TrainRequest NaN"] and all(
        '"ok":false' in x for x in foreign["replies"]["TrainRequest NaN"]
    )
    assert all('"ok":false' in x for x in foreign["replies"]["Demonstration for robot1"])
    assert foreign.get("policy_queries_answered", 0) > 0  # its answers reached the LCIs, which dropped them
    assert all('"ok":false' in x for x in insider["replies"]["TrainRequest NaN"])

    assert {k: v for k, v in hit.items() if k not in WALL} == {k: v for k, v in base.items() if k not in WALL}
    assert all(p.restarts == 0 and p.popen.returncode == 0 for p in procs), [
        (p.role, p.ident, p.popen.returncode) for p in procs
    ]

    logs = {p.name: p.read_text() for p in (out / "proc").glob("*.log")}
    foreign_ = "not signed with this session's token"
    expect = {
        "clock.log": [
            "robot/robot1/pose: " + foreign_,
            "robot/robot1/pose: dropped malformed message",
            "Pose field x: Input should be a finite number",
            "robot/robot1/pose: tick",
            "clock/teacher/sim: " + foreign_,
            "TeacherTick field tick: Input should be less than or equal",
            "a teacher's done for a tick not yet run",
            "lci/robot1/event: " + foreign_,
            "names robot 'robot2' but came on the key of robot 'robot1'",
        ],
        "policy-service.log": [
            "policy/common/train: " + foreign_,
            "TrainRequest field add.0.x.0: Input should be a finite number",
        ],
        "teacher-sim.log": [
            "beacon/clock: " + foreign_,
            "beacon/clock: tick",
            "lci/robot1/event: " + foreign_,
            "names robot 'robot2'",
        ],
        "lci-robot1.log": ["lci/robot1/demonstration: " + foreign_],
    }
    for rid in ("robot1", "robot2", "robot3"):
        expect.setdefault(f"lci-{rid}.log", []).extend(
            [
                "beacon/clock: " + foreign_,
                "beacon/clock: tick",
                "clock/teacher/sim: " + foreign_,
                "TeacherTick field tick: Input should be less than or equal",
                "a teacher's done for a tick not yet run",
                "policy/common/query: reply " + foreign_,
            ]
        )
        expect[f"robot-{rid}.log"] = ["beacon/clock: " + foreign_]
    missing = {name: [w for w in wants if w not in logs[name]] for name, wants in expect.items()}
    assert not any(missing.values()), missing
    # and each process counts what it rejected in its last line
    for name in expect:
        last = logs[name].strip().splitlines()[-1]
        assert "messages rejected" in last and not last.split("closed; ")[1].startswith("0 messages"), (name, last)
