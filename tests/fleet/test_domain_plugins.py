"""Domains as plug-ins (issue 24): every interface fault stops validation before any process starts,
in one line naming the plug-in; a value outside its declared range is an error at its source that
``run`` names in its first line; the shipped domains are found by entry point like any other."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fleet.config import ConfigError, parse_config
from fleet.domains import installed, load_domain
from fleet.validate import validate

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def line_config(task="tests.fleet.toy_domains:LINE", x=(-5.0, 5.0), unit=None, teacher="simulated", **more):
    feature = {"name": "x", "kind": "private", "min": x[0], "max": x[1]}
    if unit is not None:
        feature["unit"] = unit
    raw = {
        "fleet": {"name": "line", "task": task, "seed": 1},
        "robots": {"count": 1, "platform": "cart"},
        "features": [feature],
        "actions": ["Left", "Right", "Stop"],
        "teacher": {"kind": teacher},
        "clock": {"mode": "wall" if teacher == "human" else "lockstep"},
    }
    raw.update(more)
    return parse_config(raw, "line.toml")


def test_the_shipped_domains_are_installed_entry_points():
    found = installed()
    assert {"beacon_homing", "ball_sorting", "playground"} <= set(found)
    assert all(found[n].dist == "flexmlfd" for n in ("beacon_homing", "ball_sorting", "playground"))
    assert load_domain("beacon_homing").world() is load_domain("beacon_homing").world()  # made once


def test_a_domain_by_dotted_path_validates():
    d = validate(line_config(), "line.toml")
    assert d.name == "line" and d.origin == "dotted path tests.fleet.toy_domains:LINE"


@pytest.mark.parametrize(
    "task,more,expect",
    [
        # a missing method, and one that takes the wrong arguments
        ("no_context", {}, r"rules NoContext has no context\(cfg\)"),
        ("oracle_one_arg", {}, r"oracle\(features\) cannot be called as oracle\(features, ctx\)"),
        # the world's own members, checked on a world made once at validation
        ("world_no_sense", {}, r"world WorldWithoutSense: sense is a NoneType, not a method sense\(rng, peers\)"),
        ("missing_world", {}, r"world = 'tests.fleet.no_such_module:Kind': cannot import module"),
        # an unknown unit
        ("bad_unit", {}, r"platform 'cart': feature 'x': unit = 'furlong' is not a known unit"),
        # no rules, but a simulated teacher
        ("no_rules", {}, r"teacher.kind = 'simulated', but domain 'no_rules' .* has no task rules"),
        # no world, and robots flexmlfd would have to start
        ("no_world", {"teacher": "human"}, r"has no world, so robots \['robot1'\] cannot be started by flexmlfd"),
    ],
)
def test_each_interface_fault_is_one_line_naming_the_plugin(task, more, expect):
    upper = task.upper()
    with pytest.raises(ConfigError, match=expect) as err:
        validate(line_config(f"tests.fleet.toy_domains:{upper}", **more), "line.toml")
    assert len(str(err.value).splitlines()) == 1
    assert str(err.value).startswith("line.toml: ")


def test_a_feature_the_platform_lacks_or_a_range_or_unit_it_does_not_declare_is_refused():
    with pytest.raises(ConfigError, match=r"range \[-9.0, 5.0\] is wider than the platform's \[-5.0, 5.0\]"):
        validate(line_config(x=(-9.0, 5.0)), "line.toml")
    with pytest.raises(ConfigError, match=r"unit = 'mm', but the platform measures it in 'm'"):
        validate(line_config(unit="mm"), "line.toml")
    validate(line_config(unit="m"), "line.toml")
    cfg = line_config()
    cfg = cfg.model_copy(update={"features": [*cfg.features, cfg.features[0].model_copy(update={"name": "laser"})]})
    with pytest.raises(
        ConfigError, match=r"'laser' \(robot 'robot1', platform 'cart' of domain 'line'\) is not offered"
    ):
        validate(cfg, "line.toml")


def test_a_world_that_senses_outside_the_configured_range_at_the_start_is_refused():
    with pytest.raises(ConfigError, match=r"robot 'robot1' senses feature 'x' = 3.0 .* outside its declared range"):
        validate(line_config(x=(-1.0, 1.0), world={"start": 3.0}), "line.toml")


def test_an_unknown_domain_or_one_that_is_not_a_domain_is_named():
    with pytest.raises(ConfigError, match=r"fleet.task = 'light_seekin': no installed domain of that name"):
        validate(line_config("light_seekin"), "line.toml")
    with pytest.raises(ConfigError, match=r"is a dict, not a fleet.domains.interface.Domain"):
        validate(line_config("tests.fleet.toy_domains:NOT_A_DOMAIN"), "line.toml")


@pytest.mark.integration
def test_a_value_outside_its_range_stops_run_with_its_first_line_naming_robot_feature_value_range(tmp_path):
    """The config narrows x to [-1, 1]; the rules drive right, 0.5 m a tick: at tick 3 the robot senses
    x = 1.5. Its process stops with that (not restarted) and ``run`` says so in its first line, instead
    of a fleet that sits at tick 0 while the LCI drops the message."""
    cfg = tmp_path / "line.toml"
    cfg.write_text(
        "features = [{ name = 'x', kind = 'private', min = -1.0, max = 1.0 }]\n"
        "actions = ['Left', 'Right', 'Stop']\n"
        "[fleet]\nname = 'line'\ntask = 'tests.fleet.toy_domains:LINE'\n"
        "[robots]\ncount = 1\nplatform = 'cart'\n"
        "[teacher]\ndemo_response_s = 0.0\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(
        [str(BIN / "flexmlfd"), "run", str(cfg), "--out", str(tmp_path / "out"), "-q"],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tmp_path,
    )
    assert r.returncode == 3, r.stderr[-3000:]
    first = next(line for line in r.stderr.splitlines() if line.startswith("flexmlfd:"))
    assert "robot robot1 exited with 4" in first, r.stderr[-3000:]
    assert "robot robot1 (platform 'cart' of domain 'line')" in first
    assert "feature 'x' = 1.5 is outside its declared range [-1.0, 1.0]" in first
    assert "restarting it" not in r.stderr
