"""Hostile peers on a running lockstep session (issues 17 and 26): every process its own OS process, real
Zenoh. Each attacked run must give the summary of the same seed's unattacked run, no process may exit
early or be restarted, and every receiver's log must say why it dropped each message.

- A foreign peer (no keys) sends the messages of issue 17's table — a pose with x = NaN, a TrainRequest
  with a NaN point, a ClockTick with stop for the current tick, a TeacherTick for tick 10^18 — and more
  (a reset, an event and a demonstration in others' names, answers to the LCIs' policy queries).
- A member gone wrong, holding robot2's own keys, signs for keys robot2 does not own: the clock's stop,
  robot1's pose, the teacher's done, robot2's action (its LCI's key), robot1's LCI's event, a
  demonstration and a train request; and a NaN pose on its own key.
- A foreign peer records every put and every query that reaches it from tick 5 to 40, sends them all
  again at tick 61 (the queries in reverse order, recording their replies), then answers the fleet's
  queries with those replies (issue 26's attack).
- A member gone wrong holding robot1's LCI's keys sends two of that LCI's train requests again, in
  reverse order, signed afresh in the LCI's own incarnation: they pass every freshness check, and the
  policy service answers them as stale (the dataset versions), changing nothing.
"""

import json
import os
import subprocess
import sys
import threading

import pytest

from fleet.bus.trust import TOKEN_ENV, Keyring, session_roster
from fleet.launch.launcher import overrides_from, run
from tests.conftest import CONFIG, ROOT

pytestmark = pytest.mark.integration

TOKEN = "hostile-test-session-token"
WALL = ("wall_time_s", "clock_wall_time_s", "ticks_per_s")
# every decision a query (policy.shared_replica off): the attacks below answer, record and replay the LCIs'
# policy queries, which the LCIs' copies of the common policy would all but remove
RUN = dict(robots=3, policy="common", seed=2, extra={"clock.max_training_s": 500.0, "policy.shared_replica": False})
IDS = ["robot1", "robot2", "robot3"]
FOREIGN = "not signed with this session's keys"


def keys_of(who: str) -> str:
    """A member's keyring, as the launcher hands it to that member (the test holds the session's secret)."""
    return Keyring.derive(TOKEN, session_roster(IDS), who, {r: "common" for r in IDS}).to_json()


def attack(endpoint: str, mode: str, *args: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != TOKEN_ENV}
    cmd = [sys.executable, str(ROOT / "tests" / "rogue_client.py"), mode, "beacon", endpoint, *args]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=ROOT, env=env)
    lines = r.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines else {"error": r.stderr[-3000:]}


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv(TOKEN_ENV, TOKEN)  # the launcher keeps this one instead of a fresh one
    try:
        yield run(str(CONFIG), str(tmp_path_factory.mktemp("base")), overrides_from(**RUN))
    finally:
        mp.undo()


def attacked(out, attackers: dict) -> tuple[dict, dict, list, dict]:
    """Run the session with ``attackers`` (name -> rogue_client arguments) started once it is up."""
    results: dict = {}
    procs: list = []
    threads: list = []

    def rogues(ps, settings):
        procs.extend(ps)
        for name, argv in attackers.items():
            t = threading.Thread(
                target=lambda n=name, av=argv: results.__setitem__(n, attack(settings.connect[0], *av)), daemon=True
            )
            t.start()
            threads.append(t)

    hit = run(str(CONFIG), str(out), overrides_from(**RUN), on_started=rogues)
    for t in threads:
        t.join(timeout=180)
    for name in attackers:
        r = results.get(name, {})
        assert "error" not in r and "tick_after" in r, (name, r)
        assert r["tick_after"] < hit["ticks"], f"the {name} attack ended after the run: {r}"  # it hit a live fleet
    assert all(p.restarts == 0 and p.popen.returncode == 0 for p in procs), [
        (p.role, p.ident, p.popen.returncode) for p in procs
    ]
    logs = {p.name: p.read_text() for p in (out / "proc").glob("*.log")}
    return hit, results, procs, logs


def same(hit: dict, base: dict) -> None:
    assert {k: v for k, v in hit.items() if k not in WALL} == {k: v for k, v in base.items() if k not in WALL}


def explained(logs: dict, expect: dict) -> None:
    missing = {name: [w for w in wants if w not in logs[name]] for name, wants in expect.items()}
    assert not any(missing.values()), missing
    for name in expect:  # and each process counts what it rejected in its last line
        last = logs[name].strip().splitlines()[-1]
        assert "messages rejected" in last and not last.split("closed; ")[1].startswith("0 messages"), (name, last)


def test_a_foreign_peer_and_a_member_signing_for_others_change_nothing(tmp_path, monkeypatch, base):
    monkeypatch.setenv(TOKEN_ENV, TOKEN)
    out = tmp_path / "attacked"
    hit, results, _procs, logs = attacked(
        out,
        {
            "foreign": ("--lockstep", "--after", "20"),
            "insider": ("--lockstep", "--after", "60", "--keys", keys_of("robot/robot2")),
        },
    )
    foreign, insider = results["foreign"], results["insider"]
    assert foreign["replies"]["TrainRequest NaN"] and all(
        '"ok":false' in x for x in foreign["replies"]["TrainRequest NaN"]
    )
    assert all('"ok":false' in x for x in foreign["replies"]["Demonstration for robot1"])
    assert foreign.get("policy_queries_answered", 0) > 0  # its answers reached the LCIs, which dropped them
    for what in ("TrainRequest", "Demonstration for robot1"):
        assert insider["replies"][what] and all('"ok":false' in x for x in insider["replies"][what]), what
    same(hit, base)

    not_its = "signed by robot/robot2, which may not"
    expect = {
        "clock.log": [
            "robot/robot1/pose: " + FOREIGN,
            "clock/teacher/sim: " + FOREIGN,
            "lci/robot1/event: " + FOREIGN,
            "robot/robot2/pose: dropped malformed message",  # the member's NaN on its own key
            "Pose field x: Input should be a finite number",
            f"robot/robot1/pose: {not_its} put on",
            f"clock/teacher/sim: {not_its} put on",
            f"lci/robot1/event: {not_its} put on",
        ],
        "policy-service.log": ["policy/common/train: " + FOREIGN, f"policy/common/train: {not_its} query"],
        "teacher-sim.log": [
            "beacon/clock: " + FOREIGN,
            f"beacon/clock: {not_its} put on",
            "lci/robot1/event: " + FOREIGN,
            f"lci/robot1/event: {not_its} put on",
        ],
        "lci-robot1.log": ["lci/robot1/demonstration: " + FOREIGN, f"lci/robot1/demonstration: {not_its} query"],
        "robot-robot2.log": [f"robot/robot2/action: {not_its} put on"],
    }
    for rid in IDS:
        expect.setdefault(f"lci-{rid}.log", []).extend(
            [
                "beacon/clock: " + FOREIGN,
                f"beacon/clock: {not_its} put on",
                "clock/teacher/sim: " + FOREIGN,
                f"clock/teacher/sim: {not_its} put on",
                "policy/common/query: reply " + FOREIGN,
            ]
        )
        expect.setdefault(f"robot-{rid}.log", []).extend(["beacon/clock: " + FOREIGN, f"beacon/clock: {not_its}"])
    explained(logs, expect)


def test_a_recorded_session_replayed_and_a_reordered_train_sequence_change_nothing(tmp_path, monkeypatch, base):
    monkeypatch.setenv(TOKEN_ENV, TOKEN)
    out = tmp_path / "replayed"
    hit, results, _procs, logs = attacked(
        out,
        {
            "replay": ("--replay", "--record-from", "5", "--record-to", "40", "--at", "61"),
            "reorder": ("--reorder-train", "--at", "20", "--keys", keys_of("lci/robot1")),
        },
    )
    replay, reorder = results["replay"], results["reorder"]
    # what it recorded: every kind of put of a tick, and the LCIs' train requests and the teacher's commands
    assert replay["puts"] > 300, replay
    for k in ("clock", "clock/teacher/sim", "robot/robot1/pose", "robot/robot1/state/private", "lci/robot1/event"):
        assert k in replay["put_keys"], (k, replay["put_keys"])
    assert "policy/common/train" in replay["query_keys"] and "policy/common/query" in replay["query_keys"], replay
    assert any(k.endswith("/demonstration") for k in replay["query_keys"]), replay["query_keys"]
    # no replayed query was taken: each got a refusal, none a policy's answer or an accepted train
    answers = [x for got in replay["replies"].values() for x in got]
    assert answers and all('"ok":false' in x and "a replay" in x for x in answers), answers[:5]
    assert replay["answered"] > 0  # its old replies reached the fleet's queriers, which dropped them
    # the reordered train requests passed the freshness checks and were answered as stale
    assert reorder["replies"] and all('"taken":false' in x for x in reorder["replies"]), reorder
    same(hit, base)

    replayed = "a replay"
    expect = {
        "clock.log": ["robot/robot1/pose: ", "lci/robot1/event: ", "clock/teacher/sim: "],
        "teacher-sim.log": ["beacon/clock: ", "lci/robot1/event: "],
        "policy-service.log": ["policy/common/train: ", "policy/common/query: ", "a duplicate or stale train request"],
    }
    for rid in IDS:
        expect[f"lci-{rid}.log"] = [
            f"robot/{rid}/state/private: ",
            "beacon/clock: ",
            "clock/teacher/sim: ",
            "policy/common/query: reply a reply by policy/service bound to another query",
        ]
        expect[f"robot-{rid}.log"] = ["beacon/clock: ", f"robot/{rid}/action: "]
    explained(logs, expect)
    for name, wants in expect.items():  # every drop of the replay is said to be one
        for w in wants:
            if w.endswith(": "):
                lines = [ln for ln in logs[name].splitlines() if w in ln and "rejected" in ln]
                assert lines and any(replayed in ln for ln in lines), (name, w, lines[:3])
