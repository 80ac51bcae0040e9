"""``flexmlfd schemas --out DIR``: the wire contract as files (docs/robot-contract.md).

Writes one JSON Schema per message type (``DIR/flexmlfd.<Type>.json``, pydantic's validation schema:
what a receiver checks) and ``DIR/index.json``: every type with its schema name, its Zenoh encoding
string and the keys it travels on (who puts it, who takes it, put or query/reply), and what a robot
publishes and accepts. With ``--config`` also ``DIR/features.json``: each robot's features of that
config (kind, type, declared range: a value outside it is an error at its source) and its actions.

The key table is built by calling ``fleet.bus.keys.Keys`` itself, so the index says what the code does.
"""

from __future__ import annotations

import json
from pathlib import Path

from fleet.cli.common import add_set

# (Keys method, its arguments, who sends, who takes, how it travels). Placeholders are spelt as key
# chunks here (FLEET, RID, ...) and shown as <fleet>, <rid>, ... in the index.
_PLACEHOLDERS = {
    "FLEET": "<fleet>",
    "RID": "<rid>",
    "FEATURE": "<feature>",
    "TO": "<to>",
    "PID": "<pid>",
    "TID": "<tid>",
}
KEYS = (
    ("state", ("RID", "private"), "robot", "its LCI", "put, one per tick"),
    ("state", ("RID", "calculated"), "robot", "its LCI", "put, one per tick"),
    (
        "shared",
        ("RID", "FEATURE"),
        "robot",
        "everyone",
        "put only on change; a get of robot/<rid>/state/shared/* is answered with the current values (late joiners)",
    ),
    ("pose", ("RID",), "robot", "clock, GUI, recorder", "put, one per tick"),
    ("status", ("RID",), "robot", "clock, GUI", "put, one per tick"),
    ("handover", ("RID", "TO"), "robot", "the teammate <to>", "put, when an object leaves the sender's world"),
    ("action", ("RID",), "LCI", "its robot", "put, one per tick"),
    ("clock", (), "clock", "everyone", "put, one per tick (again while a lockstep tick stalls)"),
    ("teacher_tick", ("TID",), "simulated teacher", "clock, LCIs", "put, one per tick"),
    ("request", ("RID",), "LCI", "teachers, GUI", "put"),
    ("demonstration", ("RID",), "teacher", "LCI", "query; the LCI replies once the record is durable"),
    ("correction", ("RID",), "teacher", "LCI", "query; the LCI replies once the record is durable"),
    ("undo", ("RID",), "teacher", "LCI", "query"),
    ("mode", ("RID",), "teacher", "LCI", "query"),
    ("event", ("RID",), "LCI", "everyone", "put, one per tick and one per command made durable"),
    ("policy_query", ("PID",), "LCI", "policy service", "query"),
    ("policy_train", ("PID",), "LCI", "policy service", "query"),
    (
        "policy_model",
        ("PID",),
        "policy service",
        "the LCIs of a shared policy, recorder",
        "put after each fit of a shared policy (policy.shared_replica)",
    ),
)
# what a robot process puts and what it takes (docs/robot-contract.md)
ROBOT_PUBLISHES = ("FeatureValues", "SharedFeature", "Pose", "RobotStatus", "Handover")
ROBOT_ACCEPTS = ("ClockTick", "ActionCommand", "SharedFeature", "Handover")


def register(sub) -> None:
    p = sub.add_parser(
        "schemas", help="write the JSON Schemas of every wire message and an index of the keys (the robot contract)"
    )
    p.add_argument("--out", required=True, help="the folder to write the schemas into (made if missing)")
    p.add_argument(
        "--config",
        help="also write features.json: each robot's features (kind, type, range) and actions in this config",
    )
    add_set(p)
    p.set_defaults(func=main)


def shown(key: str) -> str:
    """A key built with placeholder chunks, as the index shows it (flexmlfd/<fleet>/robot/<rid>/pose)."""
    parts = [_PLACEHOLDERS.get(c, c) for c in str(key).split("/")]
    return "/".join(parts)


def key_table() -> list[dict]:
    from fleet.bus.keys import Keys

    keys = Keys("FLEET")
    rows = []
    for method, args, sender, takers, how in KEYS:
        topic = getattr(keys, method)(*args)
        rows.append(
            {
                "key": shown(topic),
                "message": topic.schema.__name__,
                "reply": topic.reply.__name__ if topic.reply is not None else None,
                "from": sender,
                "to": takers,
                "how": how,
            }
        )
    rows.append(
        {
            "key": shown(keys.alive("robot", "RID")),
            "message": None,
            "reply": None,
            "from": "every process (here a robot)",
            "to": "everyone",
            "how": "a Zenoh liveliness token, no payload; role one of robot, lci, policy, teacher, recorder, "
            "clock, launcher, gui",
        }
    )
    return rows


def schema_of(cls) -> dict:
    s = cls.model_json_schema(mode="validation")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": cls.schema_name(),
        **s,
        "x-flexmlfd-encoding": cls.encoding(),
    }


def features_of(config: str, sets: list[str]) -> dict:
    from fleet.config import load_config, parse_sets

    cfg = load_config(config, parse_sets(sets) or None)
    robots = []
    for entry in cfg.robot_entries():
        mine = cfg.for_robot(entry.id)
        robots.append(
            {
                "id": entry.id,
                "platform": entry.platform,
                "features": [f.model_dump() for f in mine.features],
                "actions": list(mine.actions),
            }
        )
    return {"fleet": cfg.fleet.name, "task": cfg.fleet.task, "robots": robots}


def write(out: Path, config: str | None = None, sets: list[str] | None = None) -> list[Path]:
    """Write every schema, the index (and features.json with ``config``); returns the files written."""
    from fleet.bus.messages import SCHEMAS

    out.mkdir(parents=True, exist_ok=True)
    written, types = [], []
    rows = key_table()
    for name, cls in sorted(SCHEMAS.items()):
        path = out / f"{name}.json"
        path.write_text(json.dumps(schema_of(cls), indent=1) + "\n")
        written.append(path)
        short = cls.__name__
        types.append(
            {
                "type": short,
                "schema": name,
                "encoding": cls.encoding(),
                "file": path.name,
                "keys": [r["key"] for r in rows if r["message"] == short or r["reply"] == short],
                "robot": [
                    w for w, names in (("publishes", ROBOT_PUBLISHES), ("accepts", ROBOT_ACCEPTS)) if short in names
                ],
            }
        )
    index = {
        "contract": "docs/robot-contract.md",
        "encoding": "application/json;<schema>: the payload is the message as JSON (UTF-8), the schema name "
        "after the ';' of the Zenoh encoding",
        "signature": "with a session token: the Zenoh attachment is HMAC-SHA256(token as UTF-8, key as UTF-8 + "
        "b'\\x00' + payload), 32 bytes",
        "robot_publishes": list(ROBOT_PUBLISHES),
        "robot_accepts": list(ROBOT_ACCEPTS),
        "keys": rows,
        "types": types,
    }
    path = out / "index.json"
    path.write_text(json.dumps(index, indent=1) + "\n")
    written.append(path)
    if config:
        path = out / "features.json"
        path.write_text(json.dumps(features_of(config, sets or []), indent=1) + "\n")
        written.append(path)
    return written


def main(args) -> int:
    written = write(Path(args.out), args.config, args.set)
    print(f"wrote {len(written)} files to {args.out} (index.json lists them)")
    return 0
