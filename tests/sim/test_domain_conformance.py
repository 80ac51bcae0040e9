"""What every domain must do, checked for each installed domain (entry-point group
``flexmlfd.domains``: the shipped ones, and any the environment holds) with each config it ships: real
worlds, one per robot, stepped in this process with the robot process's timing
(``fleet.inproc.worlds``); no Zenoh, no teacher, no learning. ``tests/fleet/test_domain_plugins.py``
runs these same checks over a domain installed from an out-of-tree package."""

import ast
import math
from pathlib import Path

import pytest

from fleet.config import load_config
from fleet.domains import all_domains, load_domain
from fleet.domains.interface import Peers
from fleet.inproc import worlds as inproc
from fleet.inproc.worlds import InProcessFleet
from fleet.validate import validate

ROOT = Path(__file__).resolve().parents[2]
# every config of every installed domain that has a world and rules (the checks below need both)
CONFIGS = [
    pytest.param(path, id=f"{d.name}:{name}")
    for d in all_domains()
    if d.world() is not None and d.rules() is not None
    for name, path in sorted(d.config_files().items())
]


@pytest.fixture(params=CONFIGS)
def cfg(request):
    path = request.param
    assert path.exists(), f"a domain ships a config {path} that does not exist"
    c = load_config(path)
    validate(c, path.name)
    return c


def contexts(cfg):
    task = load_domain(cfg.fleet.task).rules()
    ctx = task.context(cfg)
    for_robot = getattr(task, "for_robot", None)
    return task, ctx, {r: (for_robot(ctx, r) if for_robot else ctx) for r in cfg.robot_ids}


def check_in_range(cfg, rid, values):
    for f in cfg.for_robot(rid).features:
        v = values[f.name]
        where = f"{cfg.fleet.task}: robot {rid} feature {f.name} = {v}"
        assert math.isfinite(v), where
        assert f.min - 1e-6 <= v <= f.max + 1e-6, f"{where} outside [{f.min}, {f.max}]"
        if f.type == "bool":
            assert v in (0.0, 1.0), where
        elif f.type == "discrete":
            assert v == round(v), where


def run_rules(cfg, episode, max_ticks=None):
    """The task's own rules drive every robot (fleet.inproc.worlds.run_rules) in a fresh fleet."""
    with InProcessFleet(cfg) as fleet:
        return inproc.run_rules(fleet, episode, max_ticks)


def test_every_installed_domain_ships_a_config_that_names_it():
    for d in all_domains():
        files = d.config_files()
        assert files, f"{d.where} ships no config"
        for path in files.values():
            assert load_config(path).fleet.task == d.name, f"{path} does not run domain {d.name!r}"


def test_worlds_sense_every_configured_feature_in_range_under_every_primitive(cfg):
    ids = cfg.robot_ids
    with InProcessFleet(cfg) as fleet:
        view = fleet.tick(0, True, [None] * len(ids))
        for rid in ids:
            check_in_range(cfg, rid, view.features[rid])
        longest = max(len(cfg.for_robot(r).actions) for r in ids)
        for k in range(longest):  # every robot runs each of its primitives for a few ticks
            acts = [cfg.for_robot(r).actions[k % len(cfg.for_robot(r).actions)] for r in ids]
            for _ in range(3):
                view = fleet.tick(0, False, acts)
                for rid in ids:
                    check_in_range(cfg, rid, view.features[rid])
                    assert all(math.isfinite(v) for v in view.facts[rid].values())


def test_worlds_sense_only_what_the_platform_offers(cfg):
    import numpy as np

    domain = load_domain(cfg.fleet.task)
    kind = domain.world()
    for e in cfg.robot_entries():
        w = kind.make(cfg, e.id)
        try:
            w.reset(0)
            values = w.sense(np.random.default_rng(0), Peers())
        finally:
            w.close()
        offered = {f.name for f in domain.platform(e.platform).features}
        assert set(values) <= offered, f"{e.id}: senses {sorted(set(values) - offered)} its platform does not offer"


def test_the_rules_answer_with_each_robots_own_actions_and_alone_finish_an_episode(cfg):
    for episode in (0, 1):
        done, seen = run_rules(cfg, episode)
        assert done is not None, f"{cfg.fleet.task}: the task's rules did not finish episode {episode}"
        for rid, f, best, ok, _ in seen:
            actions = set(cfg.for_robot(rid).actions)
            assert best in ok <= actions, (rid, f, best, ok)


def test_a_seed_gives_the_same_episode(cfg):
    a = run_rules(cfg, 0, max_ticks=40)[1]
    b = run_rules(cfg, 0, max_ticks=40)[1]
    assert [(r, f, best) for r, f, best, _, _ in a] == [(r, f, best) for r, f, best, _, _ in b]


def test_the_map_has_an_arena(cfg):
    a = load_domain(cfg.fleet.task).world().arena(cfg)
    assert a["half_size"] > 0
    for m in a["marks"]:
        assert {"x", "y", "colour", "label"} <= set(m)


def test_the_learning_parts_import_no_world_and_no_task_rules():
    for pkg in ("lci", "policy_service"):
        for path in (ROOT / pkg).rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module:
                    names = [node.module]
                for n in names:
                    assert not (
                        n == "sim"
                        or n.startswith("sim.")
                        or n.startswith("fleet.tasks")
                        or n.startswith("fleet.teacher")
                    ), f"{path}: imports {n}"
