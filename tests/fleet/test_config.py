import re
import tomllib

import pytest

from fleet.config import ConfigError, load_config, parse_config
from fleet.validate import validate
from tests.conftest import CONFIG


def raw():
    return tomllib.loads(CONFIG.read_text())


def test_shipped_config_is_valid(cfg):
    validate(cfg, "beacon_homing.toml")
    assert cfg.robot_ids == ["robot1", "robot2", "robot3"]
    assert cfg.policy_ids == ["robot1", "robot2", "robot3"]
    assert cfg.feature_names[:2] == ["B1_d", "B1_a"]


def test_overrides_set_robots_and_common_policy():
    c = load_config(CONFIG, {"robots.count": 7, "policy.mode": "common"})
    assert len(c.robot_ids) == 7 and c.policy_ids == ["common"]


@pytest.mark.parametrize(
    "path,value,expect",
    [
        (("clock", "tick_s"), -1, "clock.tick_s = -1"),
        (("policy", "mode"), "shared", "policy.mode = 'shared'"),
        (("teacher", "kind"), "robot", "teacher.kind = 'robot'"),
        (("fleet", "name"), "a/b", "fleet.name = 'a/b'"),
        (("lci", "initial_mode"), "turbo", "lci.initial_mode = 'turbo'"),
        (("clock", "tikc_s"), 1, "clock.tikc_s"),
        # the person-like teacher and the staggered start
        (("teacher", "miss_probability"), 1.5, "teacher.miss_probability = 1.5"),
        (("teacher", "response"), "gamma", "teacher.response = 'gamma'"),
        (("teacher", "switch_cost_s"), -1, "teacher.switch_cost_s = -1"),
        (("robots", "stagger_s"), -5, "robots.stagger_s = -5"),
    ],
)
def test_bad_values_name_key_and_value(path, value, expect):
    r = raw()
    r.setdefault(path[0], {})[path[1]] = value
    with pytest.raises(ConfigError) as e:
        parse_config(r, "x.toml")
    assert expect in str(e.value) and "x.toml" in str(e.value)


def test_empty_feature_range_is_refused():
    r = raw()
    r["features"][0]["max"] = -5
    with pytest.raises(ConfigError, match="features.0"):
        parse_config(r, "x.toml")


def test_platform_and_task_checks_name_the_feature():
    r = raw()
    r["features"].append({"name": "laser", "kind": "private", "min": 0, "max": 1})
    with pytest.raises(
        ConfigError, match="'laser' .robot 'robot1', platform 'wheeled' of domain 'beacon_homing'. is not"
    ):
        validate(parse_config(r, "x.toml"), "x.toml")
    r = raw()
    r["robots"]["platform"] = "tank"
    with pytest.raises(ConfigError, match="platform = 'tank'"):
        validate(parse_config(r, "x.toml"), "x.toml")
    r = raw()
    r["actions"] = ["Forward", "Left", "Right", "Search"]
    with pytest.raises(ConfigError, match="Stop"):
        validate(parse_config(r, "x.toml"), "x.toml")


def test_bad_classifier_and_selection_are_refused():
    r = raw()
    r["policy"]["classifier"] = "sklearn.nothing.Here"
    with pytest.raises(ConfigError, match="policy.classifier = 'sklearn.nothing.Here'"):
        validate(parse_config(r, "x.toml"), "x.toml")
    r = raw()
    r["teacher"]["selection"] = "loudest"
    with pytest.raises(ConfigError, match="teacher.selection = 'loudest'"):
        validate(parse_config(r, "x.toml"), "x.toml")


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    p = tmp_path / "bad.toml"
    p.write_text("[fleet\nname=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)


def test_shipped_configs_are_found_by_name_or_path_and_an_unknown_name_lists_them(tmp_path, monkeypatch):
    from fleet.config import SHIPPED, shipped_configs

    monkeypatch.chdir(tmp_path)  # not the repository: the name is looked up in the installed package
    assert {"beacon_homing", "ball_sorting", "playground"} <= set(shipped_configs())
    by_name = load_config("beacon_homing")
    assert by_name == load_config("beacon_homing.toml") == load_config(SHIPPED / "beacon_homing.toml")
    with pytest.raises(ConfigError, match=r"no installed domain ships a config of that name \(shipped: .*beacon_hom"):
        load_config("beacon_homin")
    (tmp_path / "beacon_homing.toml").write_text((SHIPPED / "ball_sorting.toml").read_text())
    assert load_config("beacon_homing.toml").fleet.task == "ball_sorting"  # a file of that name comes first


def test_cli_stops_on_bad_config_before_starting_anything(tmp_path, capsys):
    from fleet.cli import main

    p = tmp_path / "c.toml"
    text = CONFIG.read_text()
    assert "\ntick_s = " in text
    p.write_text(re.sub(r"\ntick_s = [0-9.]+", "\ntick_s = 0", text))
    assert main(["run", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "clock.tick_s = 0" in err
    assert not (tmp_path / "out").exists()
    # run --set: the same check, naming the key and the value that came from the command line
    assert main(["run", str(CONFIG), "--set", "policy.dist_multiplier=-1", "--out", str(tmp_path / "out")]) == 2
    assert "policy.dist_multiplier = -1" in capsys.readouterr().err
    assert main(["run", str(CONFIG), "--set", "oops", "--out", str(tmp_path / "out")]) == 2
    assert "--set 'oops'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_human_teacher_needs_the_wall_clock():
    r = raw()
    r["teacher"]["kind"] = "human"
    with pytest.raises(ConfigError, match="clock.mode = 'lockstep' with teacher.kind = 'human'"):
        validate(parse_config(r, "x.toml"), "x.toml")
    r["clock"]["mode"] = "wall"
    validate(parse_config(r, "x.toml"), "x.toml")


def test_a_gui_port_in_use_stops_the_run_before_anything_starts(tmp_path):
    import socket

    from fleet.launch.launcher import overrides_from, run

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = busy.getsockname()[1]
    try:
        with pytest.raises(ConfigError, match=f"gui.host/gui.port = 127.0.0.1:{port}"):
            run(str(CONFIG), str(tmp_path / "out"), overrides_from(1, None, None, "human", {"gui.port": port}))
    finally:
        busy.close()
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("key,value", [("clock.speed", 0), ("clock.speed", 1000), ("gui.port", 70000)])
def test_bad_gui_and_speed_values_name_the_key(key, value):
    with pytest.raises(ConfigError, match=re.escape(f"{key} = {value}")):
        load_config(CONFIG, {key: value})


def test_run_refuses_an_out_dir_that_holds_logs(tmp_path):
    from fleet.launch.launcher import run

    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "robot1.mcap").write_bytes(b"x")
    with pytest.raises(ConfigError, match="--resume"):
        run(str(CONFIG), str(tmp_path))
    assert (tmp_path / "logs" / "robot1.mcap").read_bytes() == b"x"  # nothing lost


def test_stagger_start_times():
    c = load_config(CONFIG, {"robots.count": 3, "robots.stagger_s": 20.0})
    assert [c.start_time(r) for r in c.robot_ids] == [0.0, 20.0, 40.0] and c.all_started_s == 40.0


def hetero_raw():
    """Two kinds of robot, each with its own state and action set, one policy per kind."""
    r = raw()
    r["fleet"]["task"] = "playground"  # its platforms are the playground's
    r.pop("features"), r.pop("actions")
    r["spaces"] = {
        "humanoid": {
            "features": [
                {"name": "Bell", "kind": "private", "type": "bool", "min": 0, "max": 1},
                {"name": "CalledAIBOs", "kind": "shared", "type": "bool", "min": 0, "max": 1},
            ],
            "actions": ["Talk", "CallAIBOs", "Wait"],
        },
        "quadruped": {
            "features": [
                {"name": "Q1d", "kind": "private", "min": 0, "max": 4000},
                {"name": "RecvdQRIOCall", "kind": "calculated", "type": "bool", "min": 0, "max": 1},
            ],
            "actions": ["Forward", "Stop", "Play"],
        },
    }
    r["robots"] = {
        "entries": [
            {"id": "q1", "platform": "humanoid", "policy": "humanoids"},
            {"id": "a1", "platform": "quadruped", "policy": "quadrupeds"},
            {"id": "a2", "platform": "quadruped", "policy": "quadrupeds"},
        ]
    }
    return r


def test_spaces_give_each_robot_its_own_features_and_actions():
    c = parse_config(hetero_raw())
    assert c.heterogeneous and c.policy_ids == ["humanoids", "quadrupeds"]
    assert c.space_of("q1") == "humanoid" and c.space_of("a2") == "quadruped"
    q, a = c.for_robot("q1"), c.for_robot("a1")
    assert q.feature_names == ["Bell", "CalledAIBOs"] and q.actions == ["Talk", "CallAIBOs", "Wait"]
    assert a.feature_names == ["Q1d", "RecvdQRIOCall"] and [f.name for f in a.features_of("calculated")] == [
        "RecvdQRIOCall"
    ]
    assert c.for_policy("quadrupeds").actions == ["Forward", "Stop", "Play"]
    # the policy service builds each policy on its own space
    from policy_service.node import PolicyService

    svc = PolicyService(c)
    assert svc.params_by["humanoids"].actions == ("Talk", "CallAIBOs", "Wait")
    assert len(svc.params_by["quadrupeds"].lows) == 2


@pytest.mark.parametrize(
    "change,needle",
    [
        (
            lambda r: r["robots"]["entries"][1].update(policy="humanoids"),
            "policy 'humanoids' is learned by robots of different spaces",
        ),
        (lambda r: r["robots"]["entries"][0].update(space="flying"), "space = 'flying': no such space"),
        (lambda r: r["robots"]["entries"][0].update(platform="wheeled"), "top-level features"),
        (lambda r: r["spaces"]["humanoid"].update(actions=["Talk", "Talk"]), "spaces.humanoid.actions"),
    ],
)
def test_bad_spaces_name_the_robot_and_the_value(change, needle):
    r = hetero_raw()
    change(r)
    with pytest.raises(ConfigError, match=re.escape(needle)):
        parse_config(r, "hetero.toml")


def test_what_a_summary_calls_the_policy():
    assert load_config(CONFIG).policy_kind == "individual"
    assert load_config(CONFIG, {"policy.mode": "common"}).policy_kind == "common"
    assert parse_config(hetero_raw()).policy_kind == "groups"


def test_version_and_an_out_that_is_a_file(tmp_path, capsys):
    import importlib.metadata

    from fleet.cli import main

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and importlib.metadata.version("flexmlfd") in capsys.readouterr().out
    f = tmp_path / "a-file"
    f.write_text("")
    assert main(["run", str(CONFIG), "--out", str(f / "sub")]) == 2  # nothing started
    err = capsys.readouterr().err
    assert f"{f} is a file, not a folder" in err


def test_a_classifier_without_predict_proba_or_with_wrong_params_is_refused_before_anything_starts():
    r = raw()
    r["policy"]["classifier"] = "sklearn.svm.LinearSVC"
    r["policy"]["params"] = {}
    with pytest.raises(ConfigError, match="policy.classifier = 'sklearn.svm.LinearSVC'.*no predict_proba"):
        validate(parse_config(r, "x.toml"), "x.toml")
    r = raw()
    r["policy"]["classifier"] = "sklearn.neighbors.KNeighborsClassifier"
    r["policy"]["params"] = {"no_such_param": 1}
    with pytest.raises(ConfigError, match="policy.params = .*no_such_param.*does not take parameters"):
        validate(parse_config(r, "x.toml"), "x.toml")
