"""The fleet as it really runs: every component its own OS process, real Zenoh peers on loopback
(multicast off), real PyBullet worlds, real MCAP logs read back."""

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import pytest

from fleet.bus.keys import Keys
from fleet.bus.messages import Ack, Handover, encode
from fleet.bus.node import Node
from fleet.bus.trust import TOKEN_ENV, Keyring, Signer, session_roster
from fleet.config import SHIPPED, load_config
from fleet.inproc.training import Session, train
from fleet.launch.launcher import overrides_from, run
from fleet.launch.summary import read_records
from fleet.logs.reader import read_mcap, session_summary
from fleet.metrics import FROM_TEACHER_LOGS
from lci.log import read_log
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration

WALL = ("wall_time_s", "clock_wall_time_s", "ticks_per_s")
SUMMARY_KEYS = {
    "robots",
    "policy",
    "seed",
    "episodes",
    "demonstrations_total",
    "demonstrations_per_robot",
    "corrections_total",
    "training_time_s",
    "longest_request_period_s",
    "mean_wait_s",
    "autonomy",
    "learned",
    "wall_time_s",
}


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
    # same session: every LCI event of every tick, the same demonstrations and corrections per robot,
    # episodes and simulated time (staggered and heterogeneous fleets: run_three_ways below)
    r = train(load_config(CONFIG, overrides_from(2, "common", 4)), keep=True)
    assert r.records == read_records(tmp_path / "a")
    assert (r.learned, r.demonstrations, r.corrections, r.episodes, r.training_time_s, r.ticks) == (
        a["learned"],
        a["demonstrations_per_robot"],
        a["corrections_per_robot"],
        a["episodes"],
        a["training_time_s"],
        a["ticks"],
    )


def decisions(out: Path, rid: str) -> tuple[int, int]:
    """(decisions that asked the policy, of them answered by the LCI's own copy), from its last log line."""
    line = [x for x in (out / "proc" / f"lci-{rid}.log").read_text().splitlines() if "decisions:" in x][-1]
    m = re.search(r"\((\d+) asked the policy, (\d+) of them its copy here\)", line)
    return int(m[1]), int(m[2])


def test_an_lci_decides_with_its_copy_of_its_individual_policy_as_the_service_would(tmp_path):
    # policy.replica (the default): each train reply carries the fitted model and the LCI decides with it;
    # off, every decision is a query to the policy service. The same session either way, event by event.
    over = overrides_from(2, "individual", 3, extra={"clock.max_training_s": 150.0})
    run(str(CONFIG), str(tmp_path / "copy"), over)
    run(str(CONFIG), str(tmp_path / "service"), {**over, "policy.replica": False})
    assert read_records(tmp_path / "copy") == read_records(tmp_path / "service")
    for rid in ("robot1", "robot2"):
        asked, local = decisions(tmp_path / "copy", rid)
        assert asked > 20 and local > asked // 2  # only the decisions before its first demonstration asked
        assert decisions(tmp_path / "service", rid) == (asked, 0)


def run_three_ways(config, overrides: dict, out: Path) -> tuple[dict, Session]:
    """One recorded fleet run whose session the in-process trainer (fleet/inproc/training.py) and the
    session log (``flexmlfd log summary``) both give back: the in-process session has every LCI event of
    every tick, every demonstration and correction (state, action, tick) and every episode the fleet
    had; the log's summary is summary.json (wall-clock fields aside). Returns the run's summary and the
    in-process session."""
    s = run(str(config), str(out), overrides, record=str(out / "session.mcap"))
    cfg = load_config(config, overrides)
    inproc = Session(cfg, keep=True)
    ticks = inproc.run()
    assert inproc.records == read_records(out)
    for rid in cfg.robot_ids:
        assert inproc.cores[rid].records == [r for _, r, _ in read_log(out / "logs" / f"{rid}.mcap").records], rid
    eps = json.loads((out / "episodes.json").read_text())
    assert (inproc.judge.episodes.list, inproc.judge.episodes.learned, ticks) == (
        eps["episodes"],
        eps["learned"],
        eps["ticks"],
    )
    assert session_summary(read_mcap(out / "session.mcap")) == {
        k: v for k, v in s.items() if k not in WALL + FROM_TEACHER_LOGS
    }
    return s, inproc


def test_a_staggered_fleet_is_the_same_session_in_process_and_in_its_session_log(tmp_path):
    # robot k joins at 25 k simulated seconds (beacon homing: 1 s ticks), robots 2 and 3 in the middle of
    # an episode of at most 40 s; the cap ends the run after 150 s
    over = overrides_from(
        3, "individual", 1, extra={"robots.stagger_s": 25.0, "clock.max_training_s": 150.0, "clock.max_episode_s": 40.0}
    )
    s, inproc = run_three_ways(CONFIG, over, tmp_path)
    late = [x for x in inproc.records if x.robot == "robot3"]
    assert {x.mode for x in late if x.time < 50.0 - 1e-9} == {"off"} and late[50].mode == "cba"
    assert s["episodes"] >= 4 and s["demonstrations_per_robot"]["robot3"] > 0


def test_a_heterogeneous_fleet_is_the_same_session_in_process_and_in_its_session_log(tmp_path):
    # the playground's two platforms, each with its own state and action set: a humanoid and its class of
    # two quadrupeds, which learn one policy (a group); short episodes, so a few end in the 90 s cap. The
    # quadrupeds join 10 and 20 s late (off until then); from the second episode on the whole fleet is in.
    config = SHIPPED / "playground.toml"
    entries = [
        {"id": "qrio1", "platform": "humanoid", "policy": "humanoids"},
        {"id": "aibo1", "platform": "quadruped", "policy": "quadrupeds"},
        {"id": "aibo2", "platform": "quadruped", "policy": "quadrupeds"},
    ]
    over = {
        "robots.entries": entries,
        "robots.stagger_s": 10.0,
        "clock.max_training_s": 90.0,
        "clock.max_episode_s": 30.0,
    }
    s, inproc = run_three_ways(config, over, tmp_path)
    assert s["policy_of"] == {"qrio1": "humanoids", "aibo1": "quadrupeds", "aibo2": "quadrupeds"}
    assert s["episodes"] >= 3 and all(n > 0 for n in s["demonstrations_per_robot"].values())
    assert set(inproc.service.models) == {"humanoids", "quadrupeds"}


def test_a_killed_lci_loses_no_acknowledged_demonstration(tmp_path):
    killed = {}

    def killer(procs, _settings):
        lci = next(p for p in procs if p.role == "lci" and p.ident == "robot2")

        def watch():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                try:
                    acks = [
                        a for a in teacher_acks(tmp_path) if a["ok"] and a["robot"] == "robot2" and a["kind"] != "mode"
                    ]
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
    # the rogue holds every member's keys (members gone wrong: each key signed by the role that owns it):
    # a foreign peer's messages would not even be decoded (tests/fleet/test_hostile.py)
    monkeypatch.setenv(TOKEN_ENV, "malformed-test-token")
    sent = {}
    roster = session_roster(["robot1", "robot2", "robot3"])
    as_ = {
        who: Signer(
            Keyring.derive("malformed-test-token", roster, who, dict.fromkeys(["robot1", "robot2", "robot3"], "common"))
        )
        for who in roster
    }

    def owner(k: str) -> Signer:
        rest = k.split("/")[2:]
        if rest[0] == "clock":
            return as_["clock/main" if len(rest) == 1 else "teacher/sim"]
        if rest[0] == "policy":
            return as_["lci/robot1"]
        if rest[0] == "lci":
            return as_["lci/robot1"] if rest[2] in ("request", "event") else as_["gui/main"]
        return as_["lci/robot1"] if rest[2] == "action" else as_[f"robot/{rest[1]}"]

    def rogue(procs, settings):
        def attack():
            keys = Keys("beacon")
            with Node(keys, "gui", "rogue", settings) as node:
                for role, ident in (("clock", "main"), ("policy", "service"), ("lci", "robot1"), ("robot", "robot1")):
                    node.wait_alive(role, {ident}, timeout=60)
                time.sleep(0.5)
                put_keys = [
                    keys.clock(),
                    keys.action("robot1"),
                    keys.pose("robot1"),
                    keys.shared("robot1", "myBeaconID"),
                    keys.state("robot1", "private"),
                    keys.state("robot1", "calculated"),
                    keys.request("robot1"),
                    keys.event("robot1"),
                    keys.teacher_tick("sim"),
                    keys.handover("robot2", "robot1"),
                    keys.status("robot1"),
                ]
                for k in put_keys:
                    for payload in BAD:
                        for enc in (
                            "application/json;flexmlfd.ClockTick",
                            "text/plain",
                            "application/json;flexmlfd.Pose",
                        ):
                            node.session.put(k, payload, encoding=enc, attachment=owner(k).put(k, payload))
                # well-formed, but an object the beacon world cannot take
                k = keys.handover("robot2", "robot1")
                body = encode(Handover(tick=0, to="robot1", seq=1, item={"colour": "purple"}))
                node.session.put(k, body, encoding=Handover.encoding(), attachment=owner(k).put(k, body))
                replies = []
                for k in (
                    keys.policy_query("common"),
                    keys.policy_train("common"),
                    keys.demonstration("robot1"),
                    keys.correction("robot1"),
                    keys.undo("robot1"),
                    keys.mode("robot1"),
                ):
                    for payload in BAD:
                        for r in node.session.get(
                            k,
                            payload=payload,
                            encoding="application/json;flexmlfd.Demonstration",
                            attachment=owner(k).query(k, payload)[0],
                            timeout=10,
                        ):
                            replies.append(
                                (k, r.ok is not None and Ack.model_validate_json(r.ok.payload.to_bytes()).ok)
                            )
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
