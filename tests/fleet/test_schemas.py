"""``flexmlfd schemas --out DIR``: the wire contract's JSON Schemas, one file per message type, and an
index of the keys that says what the code does (docs/robot-contract.md)."""

import json

import jsonschema
import pytest

from fleet.bus import messages as m
from fleet.bus.keys import Keys
from fleet.cli import main
from fleet.cli.schemas import ROBOT_ACCEPTS, ROBOT_PUBLISHES


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("schemas")
    assert main(["schemas", "--out", str(d), "--config", "beacon_homing"]) == 0
    return d


def test_one_schema_per_message_type_and_an_index(out):
    index = json.loads((out / "index.json").read_text())
    assert {t["schema"] for t in index["types"]} == set(m.SCHEMAS)
    for t in index["types"]:
        schema = json.loads((out / t["file"]).read_text())
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["$id"] == t["schema"] == m.SCHEMAS[t["schema"]].schema_name()
        assert t["encoding"] == schema["x-flexmlfd-encoding"] == f"application/json;{t['schema']}"
    robot = {t["type"]: t["robot"] for t in index["types"]}
    assert {k for k, v in robot.items() if "publishes" in v} == set(ROBOT_PUBLISHES)
    assert {k for k, v in robot.items() if "accepts" in v} == set(ROBOT_ACCEPTS)


def test_the_index_names_the_keys_as_fleet_bus_keys_builds_them(out):
    index = json.loads((out / "index.json").read_text())
    rows = {r["key"]: r for r in index["keys"]}
    k = Keys("FLEET")
    for key, msg in (
        (k.pose("RID"), "Pose"),
        (k.state("RID", "private"), "FeatureValues"),
        (k.shared("RID", "FEATURE"), "SharedFeature"),
        (k.action("RID"), "ActionCommand"),
        (k.clock(), "ClockTick"),
        (k.status("RID"), "RobotStatus"),
    ):
        shown = str(key).replace("FLEET", "<fleet>").replace("RID", "<rid>").replace("FEATURE", "<feature>")
        assert rows[shown]["message"] == msg
    assert "flexmlfd/<fleet>/alive/robot/<rid>" in rows
    assert rows["flexmlfd/<fleet>/lci/<rid>/demonstration"]["reply"] == "Ack"


def test_a_message_the_code_builds_validates_against_its_schema_and_a_bad_one_does_not(out):
    pose = m.Pose(tick=3, time=3.0, episode=0, x=0.1, y=-0.2, yaw=1.0, radius=0.12, shared_version=2)
    clock = m.ClockTick(tick=4, time=4.0, episode=0, poses={"robot1": pose})
    for msg in (pose, clock, m.FeatureValues(tick=3, time=3.0, values={"B1_d": 4000.0}), m.ActionCommand(tick=3)):
        schema = json.loads((out / f"{msg.schema_name()}.json").read_text())
        jsonschema.validate(json.loads(m.encode(msg)), schema)
    schema = json.loads((out / "flexmlfd.Pose.json").read_text())
    bad = {**json.loads(m.encode(pose)), "x": 1e6}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**json.loads(m.encode(pose)), "extra": 1}, schema)


def test_features_json_gives_each_robots_declared_ranges(out):
    f = json.loads((out / "features.json").read_text())
    assert f["fleet"] == "beacon" and [r["id"] for r in f["robots"]] == ["robot1", "robot2", "robot3"]
    feats = {x["name"]: x for x in f["robots"][0]["features"]}
    assert (feats["B1_a"]["min"], feats["B1_a"]["max"], feats["B1_a"]["kind"]) == (-1.8, 1.8, "private")
    assert feats["myBeaconID"]["kind"] == "shared"
    assert f["robots"][0]["actions"] == ["Forward", "Left", "Right", "Search", "Stop"]
