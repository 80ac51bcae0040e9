"""A process on another host that tries to teach robot1 and change its mode without being the teacher:
``python tests/rogue_client.py FLEET ENDPOINT [USER PASSWORD]``. Prints one JSON line: whether its
session opened, what it received, and what each attempt was answered."""
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

from fleet.bus.keys import Keys  # noqa: E402
from fleet.bus.messages import ActionCommand, Demonstration, ModeChange, encode  # noqa: E402


def main() -> None:
    fleet, endpoint, *cred = sys.argv[1:]
    keys = Keys(fleet)
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("connect/timeout_ms", "5000")
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("scouting/multicast/enabled", "false")
    if cred:
        c.insert_json5("transport/auth/usrpwd/user", json.dumps(cred[0]))
        c.insert_json5("transport/auth/usrpwd/password", json.dumps(cred[1]))
    out: dict = {"user": cred[0] if cred else None}
    try:
        s = zenoh.open(c)
    except Exception as exc:  # refused: wrong or no credentials
        out.update(opened=False, error=str(exc)[:200])
        print(json.dumps(out), flush=True)
        return
    out["opened"] = True
    seen: list[str] = []
    sub = s.declare_subscriber(keys.all(), lambda sample: seen.append(str(sample.key_expr)))
    replies = {}
    for key, msg in ((keys.demonstration("robot1"), Demonstration(action="Stop", teacher="rogue")),
                     (keys.mode("robot1"), ModeChange(mode="manual", teacher="rogue"))):
        got = []
        for r in s.get(key, payload=encode(msg), encoding=zenoh.Encoding(msg.encoding()), timeout=3):
            got.append(r.ok.payload.to_string() if r.ok is not None else f"error: {r.err.payload.to_string()}")
        replies[key] = got
    for tick in range(5):
        s.put(keys.action("robot1"), encode(ActionCommand(tick=tick, action="Forward")),
              encoding=zenoh.Encoding(ActionCommand.encoding()))
    time.sleep(1.0)
    sub.undeclare()
    s.close()
    out.update(replies=replies, received=len(seen))
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
