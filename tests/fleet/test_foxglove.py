"""The session recording's Foxglove channel: Foxglove's published JSON schema (tests/data/foxglove/, see
SOURCE.md there), messages that validate against it, one whole scene per tick of the poses."""

import json
from pathlib import Path

import jsonschema

from fleet.bus.keys import Keys
from fleet.bus.messages import ClockTick, DemoRequest, Pose, StateSnapshot, encode
from fleet.logs import foxglove
from fleet.logs.reader import read_mcap
from fleet.logs.recorder import arena_of
from fleet.logs.replay import remapped
from fleet.logs.writer import SessionWriter, session_metadata

PUBLISHED = Path(__file__).parents[1] / "data" / "foxglove" / "SceneUpdate.json"
K = Keys("beacon")
ARENA = {"half_size": 1.9, "marks": [{"x": 1.0, "y": -1.0, "colour": "#ff8800", "label": "B1"}]}


def test_the_embedded_schema_is_foxglove_s_published_one():
    assert foxglove.scene_schema() == PUBLISHED.read_bytes()
    assert json.loads(PUBLISHED.read_text())["title"] == foxglove.SCENE_SCHEMA


def test_a_scene_validates_and_places_robots_and_marks():
    u = foxglove.scene_update(
        {
            "robot2": {"x": 0.5, "y": -0.25, "yaw": 1.0, "r": 0.1, "tick": 3},
            "robot1": {"x": 0.0, "y": 0.0, "yaw": 0.0, "r": 0.1, "tick": 3},
        },
        ARENA,
        1_765_000_000_123_456_789,
        {"robot2": "waiting"},
    )
    jsonschema.validate(u, json.loads(PUBLISHED.read_text()))
    arena, r1, r2 = u["entities"]
    assert [e["id"] for e in u["entities"]] == ["arena", "robot/robot1", "robot/robot2"]
    assert arena["timestamp"] == {"sec": 1_765_000_000, "nsec": 123_456_789}
    assert arena["spheres"][0]["pose"]["position"]["x"] == 1.0 and arena["texts"][0]["text"] == "B1"
    assert len(arena["lines"][0]["points"]) == 4 and arena["lines"][0]["points"][2] == {"x": 1.9, "y": 1.9, "z": 0.0}
    c = r2["cylinders"][0]
    assert c["pose"]["position"]["x"] == 0.5 and c["size"]["x"] == 0.2
    assert c["color"]["r"] > 0.8 and c["color"]["g"] < 0.2  # red: waiting for a demonstration
    q = r2["arrows"][0]["pose"]["orientation"]
    assert abs(q["z"] ** 2 + q["w"] ** 2 - 1) < 1e-9 and q["z"] > 0  # yaw 1 rad about z
    assert foxglove.colour("#abc") == foxglove.colour("#aabbcc")


def test_the_session_recording_has_the_scene_channel(tmp_path, cfg):
    p = tmp_path / "s.mcap"
    w = SessionWriter(p, session_metadata(cfg, [K.all()]), cfg.clock.tick_s, flush_s=1e9, arena=arena_of(cfg))
    t_wall = 1_765_000_000_000_000_000
    for t in range(3):
        w.add(K.clock(), ClockTick.encoding(), encode(ClockTick(tick=t, time=t * 0.5, episode=0)), t_wall + t)
        for i, rid in enumerate(("robot1", "robot2")):
            pose = Pose(tick=t, time=t * 0.5, episode=0, x=0.1 * t, y=float(i), yaw=0.0, radius=0.1)
            w.add(K.pose(rid), Pose.encoding(), encode(pose), t_wall + t * 1000 + i)
        if t == 1:
            req = DemoRequest(
                robot="robot1", request_id=1, tick=t, time=0.5, pending=True, state=StateSnapshot(vector=[0.0])
            )
            w.add(K.request("robot1"), DemoRequest.encoding(), encode(req), t_wall + 1500)
    w.close({"written": w.written})
    c = read_mcap(p)
    assert c.metadata["recorder"] == {"written": "10", "scenes": "3"}  # the last scene, written at close, too
    scenes = [m for m in c.messages if m.topic == foxglove.SCENE_TOPIC]
    assert len(scenes) == 3  # one per tick of the poses, the last one written at close
    ch = next(ch for ch in c.channels.values() if ch.topic == foxglove.SCENE_TOPIC)
    sc = c.schemas[ch.schema_id]
    assert (sc.name, sc.encoding, ch.message_encoding) == ("foxglove.SceneUpdate", "jsonschema", "json")
    assert sc.data == PUBLISHED.read_bytes()  # the channel's schema is the published one, byte for byte
    schema = json.loads(sc.data)
    for m in scenes:
        jsonschema.validate(json.loads(m.data), schema)
    last = json.loads(scenes[-1].data)
    assert [e["id"] for e in last["entities"]] == ["arena", "robot/robot1", "robot/robot2"]
    assert last["entities"][1]["cylinders"][0]["pose"]["position"]["x"] == 0.2
    assert scenes[-1].log_time >= t_wall and scenes[-1].publish_time == int(1.0 * 1e9)
    assert [m.sequence for m in scenes] == [1, 2, 3]
    assert all(m.schema != "foxglove.SceneUpdate" for _, m in remapped(c.messages, None))  # not replayed


def test_a_task_without_arena_records_without_the_scene(tmp_path, cfg):
    w = SessionWriter(tmp_path / "s.mcap", {}, cfg.clock.tick_s)
    w.add(K.pose("robot1"), Pose.encoding(), encode(Pose(tick=0, time=0.0, episode=0, x=0, y=0, yaw=0, radius=0.1)), 5)
    w.close()
    assert all(m.topic != foxglove.SCENE_TOPIC for m in read_mcap(tmp_path / "s.mcap").messages)
