"""A team of simulated teachers shares a real fleet: every component its own OS process, real Zenoh peers
on loopback (multicast off), real MCAP logs read back (fleet/teacher/allocation.py)."""

import json
import os
import signal
import time
from pathlib import Path

import pytest

from fleet.bus.keys import Keys
from fleet.bus.node import Node
from fleet.bus.zconfig import ZenohSettings, free_port
from fleet.config import load_config
from fleet.inproc.training import train
from fleet.launch.launcher import overrides_from, run
from fleet.launch.processes import plan
from fleet.launch.summary import read_records
from lci.log import read_log
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration


def commands(out: Path, tid: str) -> list[dict]:
    p = out / f"teacher-{tid}.jsonl"
    return [json.loads(line) for line in open(p) if line.strip()] if p.exists() else []


def labels(out: Path, rid: str) -> list:
    recs = read_log(out / "logs" / f"{rid}.mcap").records
    return [r for _, r, _ in recs if r.kind in ("demonstration", "correction")]


def test_a_team_in_lockstep_is_the_in_process_teams_session_and_every_label_names_its_teacher(tmp_path):
    over = overrides_from(
        4, "individual", 2, extra={"teacher.count": 2, "teacher.allocation": "partition", "clock.max_training_s": 240}
    )
    s = run(str(CONFIG), str(tmp_path), over)
    cfg = load_config(tmp_path / "config.json")
    # the same session as the in-process team: every LCI event of every tick
    r = train(cfg, keep=True)

    def key(e):
        return (e["tick"], e["robot"])

    fleet = sorted((e.as_json() for e in read_records(tmp_path)), key=key)
    assert fleet == sorted((e.as_json() for e in r.records), key=key)
    # partition: robot1, robot3 are sim1's, robot2, robot4 sim2's; every label names its teacher
    for rid, who in (("robot1", "sim1"), ("robot2", "sim2"), ("robot3", "sim1"), ("robot4", "sim2")):
        got = labels(tmp_path, rid)
        assert got and {x.teacher for x in got} == {who}, (rid, {x.teacher for x in got})
    # no request answered twice: every demonstration acknowledged, one per request
    for rid in cfg.robot_ids:
        ids = [x.request_id for x in labels(tmp_path, rid) if x.kind == "demonstration"]
        assert len(ids) == len(set(ids))
    assert not [c for t in ("sim1", "sim2") for c in commands(tmp_path, t) if not c["ok"]]
    # the summary's account of each teacher agrees with the logs
    assert s["teacher_count"] == 2 and s["allocation"] == "partition"
    by = s["labels_by_teacher"]
    assert sum(v["demonstration"] for v in by.values()) == s["demonstrations_total"]
    for t in ("sim1", "sim2"):
        acc = s["teachers"][t]
        assert acc["demonstrations"] == by[t]["demonstration"] and acc["corrections"] == by[t]["correction"]
        assert acc["busy_s"] + acc["idle_s"] == pytest.approx(s["ticks"] * cfg.clock.tick_s)
    assert s["teacher_time_s"] == pytest.approx(sum(a["busy_s"] for a in s["teachers"].values()))
    assert s["robot_idle_total_s"] > 0 and s["hard_resets"] >= 0


def test_a_killed_teacher_hands_its_robots_back(tmp_path):
    over = overrides_from(
        4, "individual", 1, extra={"teacher.count": 2, "teacher.allocation": "partition", "clock.peer_timeout_s": 3.0}
    )
    cfg = load_config(CONFIG, over)
    resolved = tmp_path / "config.json"
    resolved.write_text(cfg.model_dump_json())
    port = free_port()
    child = ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"])
    procs = plan(cfg, resolved, tmp_path, child)  # started by hand: nobody restarts the teacher
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim2 = next(p for p in procs if p.role == "teacher" and p.ident == "sim2")
    with Node(Keys(cfg.fleet.name), "launcher", "test", ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"])):
        for p in procs:
            p.start(env)
        try:
            deadline = time.monotonic() + 120
            while len(commands(tmp_path, "sim2")) < 3:  # sim2 at work on its robots
                assert time.monotonic() < deadline, "sim2 never taught"
                time.sleep(0.2)
            sim2.popen.send_signal(signal.SIGKILL)
            sim2.popen.wait()
            killed_at = max(c["tick"] for c in commands(tmp_path, "sim2"))
            # sim1 takes over robot2 and robot4 once sim2's token is gone; the fleet goes on without it
            deadline = time.monotonic() + 120
            while not [c for c in commands(tmp_path, "sim1") if c["robot"] in ("robot2", "robot4")]:
                assert time.monotonic() < deadline, "sim1 never took over sim2's robots"
                time.sleep(0.2)
        finally:
            clock = next(p for p in procs if p.role == "clock")
            clock.popen.send_signal(signal.SIGTERM)  # the stop tick ends every other role
            for p in procs:
                try:
                    p.popen.wait(timeout=30)
                except Exception:
                    p.popen.kill()
    took = [c for c in commands(tmp_path, "sim1") if c["robot"] in ("robot2", "robot4")]
    assert took and all(c["tick"] > killed_at for c in took)
    later = [x for x in labels(tmp_path, "robot2") + labels(tmp_path, "robot4") if x.teacher == "sim1"]
    assert later, "no label of sim2's robots from sim1 in the logs"
