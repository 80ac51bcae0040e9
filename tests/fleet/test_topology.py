"""fleet.topology: one list of a fleet's processes, read by the launcher, compose, the ACL and the clock."""

from pathlib import Path

import pytest

from fleet import topology
from fleet.bus.zconfig import ZenohSettings
from fleet.config import load_config
from fleet.deploy.acl import services
from fleet.launch.processes import plan
from tests.conftest import CONFIG


def load(**overrides):
    return load_config(CONFIG, {"robots.count": 2, **overrides})


def peers(ps):
    return [(p.role, p.ident) for p in ps]


def test_a_simulated_fleet_in_start_order():
    cfg = load()
    assert peers(topology.processes(cfg)) == [
        ("policy", "service"),
        ("robot", "robot1"),
        ("robot", "robot2"),
        ("lci", "robot1"),
        ("lci", "robot2"),
        ("teacher", "sim"),
        ("clock", "main"),
    ]
    assert [p.command for p in topology.processes(cfg)] == [
        "policy-service",
        "robot",
        "robot",
        "lci",
        "lci",
        "teacher",
        "clock",
    ]


def test_the_gui_and_the_recorder_come_before_the_clock_and_a_human_teacher_is_a_gui():
    cfg = load()
    assert peers(topology.processes(cfg, gui=True, record=True))[-4:] == [
        ("teacher", "sim"),
        ("gui", "main"),
        ("recorder", "session"),
        ("clock", "main"),
    ]
    human = load(**{"teacher.kind": "human", "clock.mode": "wall"})
    assert peers(topology.processes(human))[-2:] == [("gui", "main"), ("clock", "main")]
    assert "teacher" not in [p.role for p in topology.processes(human, gui=True)]


def test_each_role_is_a_liveliness_role_and_each_name_is_unique():
    from fleet.bus.keys import ROLES

    ps = topology.processes(load(), gui=True, record=True)
    assert {p.role for p in ps} <= set(ROLES)
    assert len({p.name for p in ps}) == len(ps) and len({(p.role, p.ident) for p in ps}) == len(ps)


@pytest.mark.parametrize(("teacher", "mode"), [("simulated", "lockstep"), ("simulated", "wall"), ("human", "wall")])
def test_the_clock_waits_for_what_it_waited_for_before_the_topology(teacher, mode):
    cfg = load(**{"teacher.kind": teacher, "clock.mode": mode})
    # the wait set as fleet/lockstep/clock.py wrote it (role by role, in this order)
    ids = cfg.robot_ids
    need = {("robot", r) for r in ids} | {("lci", r) for r in ids} | {("policy", "service")}
    before = []
    for role in ("policy", "robot", "lci", "teacher"):
        want = {i for rl, i in need if rl == role}
        if role == "teacher":
            if not (teacher == "simulated" and mode == "lockstep"):
                continue
            want = {"sim"}
        before.append((role, want))
    waits = topology.clock_waits_for(cfg)
    assert [(role, {i for rl, i in waits if rl == role}) for role, _ in before] == before
    assert [rl for rl, _ in waits] == sorted((rl for rl, _ in waits), key=[r for r, _ in before].index)
    assert waits[1:3] == [("robot", "robot1"), ("robot", "robot2")]  # robots in the config's order
    clock = topology.processes(cfg)[-1]
    assert clock.role == "clock" and list(clock.waits_for) == waits


def test_with_a_recorder_the_clock_waits_for_it_too():
    cfg = load()
    clock = topology.processes(cfg, record=True, recorder_id="main")[-1]
    assert list(clock.waits_for) == topology.clock_waits_for(cfg) + [("recorder", "main")]


def test_only_per_robot_roles_and_the_teacher_are_told_their_id():
    args = {p.role: p.id_args for p in topology.processes(load(), gui=True, record=True)}
    assert args == {
        "policy": [],
        "robot": ["--id", "robot2"],
        "lci": ["--id", "robot2"],
        "teacher": ["--id", "sim"],
        "gui": [],
        "recorder": [],
        "clock": [],
    }


def test_the_launcher_and_the_acl_start_the_topology(tmp_path: Path):
    cfg = load()
    procs = plan(cfg, tmp_path / "config.json", tmp_path, ZenohSettings(), gui=True)
    assert [(p.role, p.ident) for p in procs] == peers(topology.processes(cfg, gui=True))
    assert [p.log_path.name for p in procs] == [
        "policy-service.log",
        "robot-robot1.log",
        "robot-robot2.log",
        "lci-robot1.log",
        "lci-robot2.log",
        "teacher-sim.log",
        "gui-main.log",
        "clock.log",
    ]
    assert [p.rejoin_args for p in procs if p.rejoin_args] == [("--rejoin",)]
    # under compose the session recorder is recorder/main (the committed docker-compose.yml names it so)
    assert peers(services(cfg, record=True)) == peers(topology.processes(cfg, record=True, recorder_id="main"))
