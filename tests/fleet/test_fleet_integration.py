"""The fleet as it really runs: every component its own OS process, real Zenoh peers on loopback
(multicast off), real PyBullet worlds, real MCAP logs read back."""
import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from fleet.bus.keys import Keys
from fleet.bus.messages import Ack, Handover
from fleet.bus.node import Node
from fleet.bus.trust import TOKEN_ENV
from fleet.config import load_config
from fleet.inproc.training import train
from fleet.launch.launcher import overrides_from, run
from lci.log import read_log
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration

SUMMARY_KEYS = {"robots", "policy", "seed", "episodes", "demonstrations_total", "demonstrations_per_robot",
                "corrections_total", "training_time_s", "longest_request_period_s", "mean_wait_s", "autonomy",
                "learned", "wall_time_s"}


def teacher_acks(out: Path) -> list[dict]:
    return [json.loads(line) for line in open(out / "teacher-sim.jsonl")]


def test_three_robots_learn_and_every_demonstration_is_logged(tmp_path):
    s = run(str(CONFIG), str(tmp_path), overrides_from(3, "individual", 1))
    assert SUMMARY_KEYS <= set(s)
    assert s["learned"] is True and s["robots"] == 3 and s["policy"] == "individual"
    assert s["demonstrations_total"] == sum(s["demonstrations_per_robot"].values()) > 0
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    acks = [a for a in teacher_acks(tmp_path) if a["ok"] and a["kind"] != "mode"]  # mode switches: not logged
    for rid, n in s["demonstrations_per_robot"].items():
        log = read_log(tmp_path / "logs" / f"{rid}.mcap")
        assert not log.truncated
        recs = [r for _, r, _ in log.records]
        assert sum(r.kind == "demonstration" for r in recs) == n
        assert sum(r.kind == "correction" for r in recs) == s["corrections_per_robot"][rid]
        # each acknowledged command is in the log with the action the teacher gave
        by_seq = {r.seq: r for r in recs}
        for a in acks:
            if a["robot"] == rid:
                assert by_seq[a["seq"]].action == a["action"] and by_seq[a["seq"]].kind == a["kind"]
        assert set(recs[0].state.private) == {"B1_d", "B1_a", "B2_d", "B2_a", "B3_d", "B3_a"}
        assert set(recs[0].state.shared) == {"myBeaconID"}
        assert set(recs[0].state.calculated) == {"B1_full", "B2_full", "B3_full"}
        assert log.metadata["flexmlfd"]["robot"] == rid


def test_same_config_and_seed_give_the_same_summary(tmp_path):
    a = run(str(CONFIG), str(tmp_path / "a"), overrides_from(2, "common", 4))
    b = run(str(CONFIG), str(tmp_path / "b"), overrides_from(2, "common", 4))
    for s in (a, b):
        for k in ("wall_time_s", "clock_wall_time_s", "ticks_per_s"):
            s.pop(k)
    assert a == b
    # the same pure logic wired together in one process (fleet/inproc/training.py, for studies) gives the
    # same session: same demonstrations and corrections per robot, episodes and simulated time
    r = train(load_config(CONFIG, overrides_from(2, "common", 4)))
    assert (r.learned, r.demonstrations, r.corrections, r.episodes, r.training_time_s, r.ticks) == (
        a["learned"], a["demonstrations_per_robot"], a["corrections_per_robot"], a["episodes"], a["training_time_s"],
        a["ticks"])


def test_a_killed_lci_loses_no_acknowledged_demonstration(tmp_path):
    killed = {}

    def killer(procs, _settings):
        lci = next(p for p in procs if p.role == "lci" and p.ident == "robot2")

        def watch():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                try:
                    acks = [a for a in teacher_acks(tmp_path) if a["ok"] and a["robot"] == "robot2"
                            and a["kind"] != "mode"]
                except FileNotFoundError:
                    acks = []
                if len(acks) >= 8:
                    killed["acked"] = acks
                    killed["pid"] = lci.popen.pid
                    os.kill(lci.popen.pid, signal.SIGKILL)
                    return
                time.sleep(0.05)

        threading.Thread(target=watch, daemon=True).start()

    s = run(str(CONFIG), str(tmp_path), overrides_from(3, "individual", 2), on_started=killer)
    assert "pid" in killed, "the LCI was never killed"
    assert s["learned"] is True
    recs = {r.seq: r for _, r, _ in read_log(tmp_path / "logs" / "robot2.mcap").records}
    for a in killed["acked"]:
        assert a["seq"] in recs and recs[a["seq"]].action == a["action"]
    # and everything acknowledged after the restart too
    for a in teacher_acks(tmp_path):
        if a["ok"] and a["robot"] == "robot2" and a["kind"] != "mode":
            assert recs[a["seq"]].action == a["action"]
    text = (tmp_path / "proc" / "lci-robot2.log").read_text()
    assert "rebuilt policy robot2" in text


BAD = [b"\x00not json", b'{"schema": "other"}', b'{"tick": -5}']


def test_malformed_messages_are_dropped_and_logged_without_a_crash(tmp_path, monkeypatch):
    # the rogue holds the session's token (a member gone wrong): a foreign peer's messages would not even
    # be decoded (tests/fleet/test_hostile.py)
    monkeypatch.setenv(TOKEN_ENV, "malformed-test-token")
    sent = {}

    def rogue(procs, settings):
        def attack():
            keys = Keys("beacon")
            with Node(keys, "gui", "rogue", settings) as node:
                for role, ident in (("clock", "main"), ("policy", "service"), ("lci", "robot1"), ("robot", "robot1")):
                    node.wait_alive(role, {ident}, timeout=60)
                time.sleep(0.5)
                put_keys = [keys.clock(), keys.action("robot1"), keys.pose("robot1"), keys.shared("robot1", "myBeaconID"),
                            keys.state("robot1", "private"), keys.state("robot1", "calculated"),
                            keys.request("robot1"), keys.event("robot1"), keys.teacher_tick("sim"),
                            keys.handover("robot2", "robot1"), keys.status("robot1")]
                for k in put_keys:
                    for payload in BAD:
                        for enc in ("application/json;flexmlfd.ClockTick", "text/plain", "application/json;flexmlfd.Pose"):
                            node.session.put(k, payload, encoding=enc, attachment=node.signer.sign(k, payload))
                # well-formed, but an object the beacon world cannot take
                node.publish(keys.handover("robot2", "robot1"),
                             Handover(tick=0, to="robot1", seq=1, item={"colour": "purple"}))
                replies = []
                for k in (keys.policy_query("common"), keys.policy_train("common"), keys.demonstration("robot1"),
                          keys.correction("robot1"), keys.undo("robot1"), keys.mode("robot1")):
                    for payload in BAD:
                        for r in node.session.get(k, payload=payload, encoding="application/json;flexmlfd.Demonstration",
                                                  attachment=node.signer.sign(k, payload), timeout=10):
                            replies.append((k, r.ok is not None and Ack.model_validate_json(r.ok.payload.to_bytes()).ok))
                sent["replies"] = replies

        threading.Thread(target=attack, daemon=True).start()

    s = run(str(CONFIG), str(tmp_path), overrides_from(3, "common", 5), on_started=rogue)
    assert s["learned"] is True
    assert sent.get("replies"), "the rogue got no replies"
    assert len({k for k, _ in sent["replies"]}) == 6, sent["replies"]  # every queryable answered
    assert all(ok is False for _, ok in sent["replies"])  # every bad query was refused, none acted on
    logs = {p.name: p.read_text() for p in (tmp_path / "proc").glob("*.log")}
    for name in ("robot-robot1.log", "lci-robot1.log", "policy-service.log", "teacher-sim.log", "clock.log"):
        assert "dropped malformed" in logs[name], name
    assert "dropped malformed handover from robot2" in logs["robot-robot1.log"]
    for rec in (r for _, r, _ in read_log(tmp_path / "logs" / "robot1.mcap").records):
        assert rec.teacher == "sim"  # nothing from the rogue reached the log
