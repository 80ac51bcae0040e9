"""Playground: the teacher's rules (pure), the world's pure parts, the PyBullet world, and the fleet
learning it (integration)."""

import math
from pathlib import Path

import numpy as np
import pytest

from fleet.config import SHIPPED, load_config
from fleet.domains import load_domain
from fleet.domains.interface import Peers
from fleet.tasks.playground import Ctx, default_classes, episode_done, humanoid_rule, oracle
from sim.playground_parts import (
    PlaygroundParams,
    bell_time,
    go_to,
    make_classes,
    num_students,
    quadruped_starts,
    wander_points,
)
from sim.playground_world import PlaygroundKind

ROOT = Path(__file__).resolve().parents[2]
CONFIG = SHIPPED / "playground.toml"
INDIVIDUAL = SHIPPED / "playground_individual.toml"
IDS = ["qrio1", "qrio2", "aibo1", "aibo2", "aibo3", "aibo4"]
PLATS = ["humanoid", "humanoid", "quadruped", "quadruped", "quadruped", "quadruped"]


# ------------------------------------------------------------------ rules
def hum(bell, open_, called, n):
    return {"Bell": bell, "InOpenSpace": open_, "CalledAIBOs": called, "NumStudents": n}


def test_humanoid_rules():
    assert humanoid_rule(hum(0, 0, 0, 0), 2) == "Talk"
    assert humanoid_rule(hum(0, 1, 0, 2), 2) == "Talk"
    assert humanoid_rule(hum(1, 0, 0, 0), 2) == "WalkToOpenSpace"
    assert humanoid_rule(hum(1, 1, 0, 0), 2) == "CallAIBOs"
    assert humanoid_rule(hum(1, 1, 0, 2), 2) == "CallAIBOs"
    assert humanoid_rule(hum(1, 1, 1, 0), 2) == "Wait"
    assert humanoid_rule(hum(1, 1, 1, 1), 2) == "Wait"
    assert humanoid_rule(hum(1, 1, 1, 2), 2) == "LeadAIBOs"
    assert humanoid_rule(hum(1, 0, 1, 2), 2) == "LeadAIBOs"  # leading, away from the spot
    assert humanoid_rule(hum(1, 0, 1, 1), 2) == "Wait"  # a student fell behind
    assert humanoid_rule(hum(1, 1, 1, 1), 1) == "LeadAIBOs"  # a class of one
    best, ok = oracle(hum(1, 1, 1, 1), Ctx(role="humanoid"))
    assert best == "Wait" and ok == {"Wait"}  # crisp: one acceptable action


def quad(called, d, a, d2=4000.0, a2=1.8):
    return {"RecvdQRIOCall": called, "Q1d": d, "Q1a": a, "Q2d": d2, "Q2a": a2}


def test_quadruped_rules():
    c = Ctx(role="quadruped")
    assert oracle(quad(0, 1200, 0.0), c) == ("Play", frozenset({"Play"}))
    assert oracle(quad(0, 4000, 1.8), c) == ("Play", frozenset({"Play"}))
    assert oracle(quad(1, 4000, 1.8, 900, 0.1), c) == ("Search", frozenset({"Search"}))  # Q2 is not its teacher
    assert oracle(quad(1, 1500, 0.6), c) == ("Left", frozenset({"Left"}))
    assert oracle(quad(1, 1500, -0.6), c) == ("Right", frozenset({"Right"}))
    assert oracle(quad(1, 1500, 0.05), c) == ("Forward", frozenset({"Forward"}))
    assert oracle(quad(1, 400, 0.05), c) == ("Stop", frozenset({"Stop"}))
    assert oracle(quad(1, 400, -0.5), c)[0] == "Right"
    # near a threshold the best label stays crisp; only corrections tolerate the neighbour
    best, ok = oracle(quad(1, 1500, 0.36), c)
    assert best == "Left" and ok == {"Left", "Forward"}
    best, ok = oracle(quad(1, 710, 0.0), c)
    assert best == "Forward" and ok == {"Forward", "Stop"}
    best, ok = oracle(quad(1, 690, 0.0), c)
    assert best == "Stop" and ok == {"Forward", "Stop"}
    # without a role, the features tell the platform
    assert oracle(quad(1, 400, 0.0), Ctx())[0] == "Stop"
    assert oracle(hum(0, 0, 0, 0), Ctx())[0] == "Talk"


def test_episode_done_needs_every_humanoid_led_out():
    c = Ctx(humanoids=("qrio1", "qrio2"))
    by = {"qrio1": {"world": {"led_out": 1.0}}, "qrio2": {"world": {"led_out": 0.0}}, "aibo1": {"world": {}}}
    assert not episode_done(by, c)
    by["qrio2"]["world"]["led_out"] = 1.0
    assert episode_done(by, c)
    assert not episode_done({"qrio1": {"world": {"led_out": 1.0}}}, c)  # qrio2 not in yet
    assert not episode_done({}, c)


def test_task_context_roles_and_classes():
    cfg = load_config(CONFIG)
    task = load_domain("playground").rules()
    task.check_config(cfg)
    assert task.uses_world_facts
    ctx = task.context(cfg)
    assert ctx.humanoids == ("qrio1", "qrio2")
    assert task.for_robot(ctx, "qrio2").role == "humanoid" and task.for_robot(ctx, "qrio2").class_size == 2
    assert task.for_robot(ctx, "aibo3").role == "quadruped"
    # the task's default classes are the world's
    assert (
        default_classes(IDS, PLATS)
        == make_classes(IDS, PLATS)
        == {"qrio1": ["aibo1", "aibo2"], "qrio2": ["aibo3", "aibo4"]}
    )
    assert cfg.policy_ids == ["humanoids", "quadrupeds"]
    assert load_config(INDIVIDUAL).policy_ids == sorted(IDS)


def test_classes_given_must_partition_the_quadrupeds():
    given = {"qrio1": ["aibo1", "aibo3"], "qrio2": ["aibo2", "aibo4"]}
    assert make_classes(IDS, PLATS, given) == given
    with pytest.raises(ValueError, match="classes"):
        make_classes(IDS, PLATS, {"qrio1": ["aibo1", "aibo2"], "qrio2": ["aibo3"]})
    with pytest.raises(ValueError, match="classes"):
        make_classes(IDS, PLATS, {"qrio1": IDS[2:]})


# ------------------------------------------------------------------ pure world parts
def test_bell_time_is_the_same_for_a_seed_and_episode_and_in_the_window():
    w = (4.0, 8.0)
    assert bell_time(1, 3, w) == bell_time(1, 3, w)
    times = [bell_time(s, e, w) for s in range(1, 4) for e in range(10)]
    assert all(4.0 <= t <= 8.0 for t in times)
    assert len(set(times)) == len(times)  # differs per seed and episode


def test_num_students_counts_the_class_within_the_radius():
    poses = {2: (0.5, 0.0, 0.0), 3: (0.0, 0.95, 0.0), 4: (0.1, 0.1, 0.0)}
    assert num_students((0, 0, 0), [2, 3], poses, 0.9) == 1  # 4 is another class; 3 too far
    assert num_students((0, 0, 0), [2, 3], poses, 1.0) == 2
    assert num_students((0, 0, 0), [2, 5], poses, 1.0) == 1  # 5 not heard of


def test_starts_and_wander_stay_in_the_play_area():
    c, r = (0.0, -0.7), 0.75
    for ep in range(5):
        s = quadruped_starts(4, 1, ep, c, r)
        assert s == quadruped_starts(4, 1, ep, c, r)
        assert all(math.hypot(x - c[0], y - c[1]) <= r for x, y, _ in s)
        assert all(math.hypot(a[0] - b[0], a[1] - b[1]) >= 0.4 for i, a in enumerate(s) for b in s[i + 1 :])
    pts = wander_points(1, 0, 2, c, r)
    assert pts == wander_points(1, 0, 2, c, r) and pts != wander_points(1, 1, 2, c, r)
    assert all(math.hypot(x - c[0], y - c[1]) <= r for x, y in pts)


def test_go_to_turns_first_and_stops_there():
    v, w = go_to((0, 0, 0), (1, 0), 0.3, 1.0)
    assert v == pytest.approx(0.3) and w == pytest.approx(0.0)
    v, w = go_to((0, 0, 0), (0, -1), 0.3, 1.0)
    assert v == pytest.approx(0.0, abs=1e-9) and w < 0
    assert go_to((1, 0, 0), (1.01, 0), 0.3, 1.0) == (0.0, 0.0)


# ------------------------------------------------------------------ the PyBullet world
def world(rid, tick_s=0.5, seed=1):
    cfg = load_config(CONFIG, {"fleet.seed": seed})
    return PlaygroundKind().make(cfg, rid)


def test_world_kind_registered_and_checks():
    from fleet.domains import load_domain

    kind = load_domain("playground").world()
    cfg = load_config(CONFIG)
    kind.check(cfg)
    arena = kind.arena(cfg)
    assert arena["half_size"] > 2 and len(arena["marks"]) == 5
    with pytest.raises(ValueError, match="unknown keys"):
        PlaygroundParams.from_dict({"bell": 3})


def test_senses_every_configured_feature_within_its_range():
    cfg = load_config(CONFIG)
    for rid in ("qrio1", "aibo1"):
        w = PlaygroundKind().make(cfg, rid)
        try:
            w.reset(0)
            peers = Peers(
                shared={0: {"CalledAIBOs": 1.0}}, poses={j: p for j, p in w.start_poses(0).items() if j != w.me}
            )
            w.set_teammates(peers.poses)
            rng = np.random.default_rng(0)
            for _ in range(30):
                w.step("Play" if rid.startswith("aibo") else "Talk")
                vals = w.sense(rng, peers)
                mine = cfg.for_robot(rid)
                for f in mine.features:
                    assert f.name in vals, f.name
                    assert f.min <= vals[f.name] <= f.max, (f.name, vals[f.name])
                offered = {f.name for f in load_domain("playground").platform(w.platform).features}
                assert set(vals) <= offered
        finally:
            w.close()


def test_bell_rings_at_its_time_in_every_humanoid_world():
    a, b = world("qrio1"), world("qrio2")
    try:
        rings = []
        for w in (a, b):
            w.reset(2)
            t = None
            for k in range(40):
                if w.sense(np.random.default_rng(0), Peers())["Bell"] == 1.0:
                    t = k * 0.5
                    break
                w.step("Talk")
            rings.append(t)
        at = bell_time(1, 2, PlaygroundParams().bell_window)
        assert rings[0] == rings[1] and rings[0] is not None and at <= rings[0] < at + 0.5
    finally:
        a.close()
        b.close()


def test_a_quadruped_driven_forward_reaches_its_humanoid():
    w = world("aibo1")  # its class: qrio1 (index 0); qrio2 is index 1
    try:
        w.reset(0)
        hx, hy = -1.6, 0.2
        for j in (3, 4, 5):
            w.hide_teammate(j)  # the other students out of the way
        w.set_teammates({0: (hx, hy, 0.0), 1: (1.6, 0.2, math.pi)})
        w._put(w.body, (0.0, -0.5, math.atan2(hy + 0.5, hx)), w.z)
        rng = np.random.default_rng(0)
        peers = Peers(shared={0: {"CalledAIBOs": 1.0}, 1: {"CalledAIBOs": 0.0}})
        first = w.sense(rng, peers)
        assert first["RecvdQRIOCall"] == 1.0 and first["Q1d"] < 4000 and abs(first["Q1a"]) < 0.2
        assert first["Q2d"] == 4000.0  # the other humanoid is behind it
        ds = [first["Q1d"]]
        for _ in range(20):
            w.step("Forward")
            ds.append(w.sense(rng, peers)["Q1d"])
            if ds[-1] < 600:
                break
        assert ds[-1] < 600 < ds[0] - 1000
        assert all(b < a + 50 for a, b in zip(ds, ds[1:]))  # falls (up to noise)
        # the call of the OTHER humanoid is not its call
        assert w.sense(rng, Peers(shared={0: {"CalledAIBOs": 0.0}, 1: {"CalledAIBOs": 1.0}}))["RecvdQRIOCall"] == 0.0
        # it bumps into the humanoid rather than passing through it
        for _ in range(20):
            w.step("Forward")
        x, y, _ = w.pose()
        assert math.hypot(x - hx, y - hy) >= 0.2 + 0.12 - 0.03
    finally:
        w.close()


def test_call_sets_the_shared_feature_and_students_are_counted_from_poses():
    w = world("qrio1")
    try:
        w.reset(0)
        rng = np.random.default_rng(0)
        assert w.sense(rng, Peers())["CalledAIBOs"] == 0.0
        w.step("CallAIBOs")
        me = w.pose()
        near = (me[0] + 0.5, me[1], 0.0)
        peers = Peers(poses={2: near, 3: (5.0, 5.0, 0.0), 4: near, 5: near})  # 4, 5: the other class
        v = w.sense(rng, peers)
        assert v["CalledAIBOs"] == 1.0 and v["NumStudents"] == 1.0
        peers.poses[3] = (me[0], me[1] - 0.6, 0.0)
        assert w.sense(rng, peers)["NumStudents"] == 2.0
        assert w.facts() == {"led_out": 0.0}
        w.reset(1)
        assert w.sense(rng, Peers())["CalledAIBOs"] == 0.0  # a new episode, a new call
    finally:
        w.close()


def test_humanoid_walks_to_its_open_space_and_leads_to_its_exit():
    w = world("qrio2")  # east
    try:
        w.reset(0)
        rng = np.random.default_rng(0)
        for _ in range(40):
            w.step("WalkToOpenSpace")
            if w.sense(rng, Peers())["InOpenSpace"] == 1.0:
                break
        assert w.sense(rng, Peers())["InOpenSpace"] == 1.0 and w.pose()[0] > 1.2
        students = {4: None, 5: None}
        for _ in range(40):
            w.step("LeadAIBOs")
            x, y, _ = w.pose()
            for j in students:
                students[j] = (x - 0.5, y + (0.2 if j == 4 else -0.2), 0.0)  # they follow
            w.set_teammates(students)
            v = w.sense(rng, Peers(poses=dict(students)))
        assert v["NumStudents"] == 2.0 and w.facts() == {"led_out": 1.0}
        assert abs(w.pose()[2]) < 3.2 and w.pose()[0] > 2.0
    finally:
        w.close()


def test_a_scripted_episode_with_the_teachers_rules_ends_with_both_classes_led_out():
    """All six worlds in one process, exchanging poses and shared values as the robot processes do
    (everything a robot uses at t was published at t-1), driven by the teacher's best actions."""
    cfg = load_config(CONFIG)
    task = load_domain("playground").rules()
    ctx = task.context(cfg)
    kind = PlaygroundKind()
    worlds = [kind.make(cfg, r) for r in IDS]
    try:
        ctxs = [task.for_robot(ctx, r) for r in IDS]
        rngs = [np.random.default_rng([1, i, 7]) for i in range(len(IDS))]
        for w in worlds:
            w.reset(0)
        poses = {i: w.pose() for i, w in enumerate(worlds)}
        shared: dict[int, dict] = {i: {} for i in range(len(IDS))}

        def sense_all(poses, shared):
            return {
                i: w.sense(
                    rngs[i],
                    Peers(
                        shared={j: s for j, s in shared.items() if j != i},
                        poses={j: p for j, p in poses.items() if j != i},
                    ),
                )
                for i, w in enumerate(worlds)
            }

        feats = sense_all(poses, shared)
        done_at = None
        for tick in range(1, 160):
            acts = {i: task.oracle(feats[i], ctxs[i])[0] for i in feats}
            for i, w in enumerate(worlds):
                w.set_teammates({j: p for j, p in poses.items() if j != i})
                w.step(acts[i])
            new_poses = {i: w.pose() for i, w in enumerate(worlds)}
            shared = {i: {k: v for k, v in feats[i].items() if k == "CalledAIBOs"} for i in feats}
            feats = sense_all(poses, shared)
            poses = new_poses
            by = {IDS[i]: {**feats[i], "action": acts[i], "world": worlds[i].facts()} for i in feats}
            if task.episode_done(by, ctx):
                done_at = tick * 0.5
                break
        assert done_at is not None and done_at < 60
    finally:
        for w in worlds:
            w.close()


# ------------------------------------------------------------------ the fleet
@pytest.mark.integration
def test_playground_learns(tmp_path):
    from fleet.launch.launcher import run
    from lci.log import read_log

    s = run(str(CONFIG), str(tmp_path), {})
    assert s["learned"] is True
    cfg = load_config(CONFIG)
    for rid in IDS:
        log = read_log(tmp_path / "logs" / f"{rid}.mcap")
        recs = [r for _, r, _ in log.records]
        demos = [r for r in recs if r.kind == "demonstration"]
        assert len(demos) == s["demonstrations_per_robot"][rid] > 0
        names = set(cfg.for_robot(rid).feature_names)
        for r in recs:
            if r.state is None:
                continue  # an undo
            got = set(r.state.private) | set(r.state.shared) | set(r.state.calculated)
            assert got == names
            assert r.policy == cfg.policy_id(rid)
        assert cfg.policy_id(rid) == ("humanoids" if rid.startswith("qrio") else "quadrupeds")
