"""An episode's first tick, as the real fleet runs it (issue 25, item 2): every component its own OS
process, real Zenoh peers on loopback, the whole session recorded. At every episode's first tick, what
each robot puts (its passive-shared and calculated features) and what its LCI decides with (and a teacher
is shown) are that episode's: every robot stands at its start pose, so the truth is known
(``tests/sim/test_episode_start.py``: ``truth``). Lockstep and wall clock."""

import json

import pytest

from fleet.config import load_config
from fleet.launch.launcher import overrides_from, run
from fleet.logs.reader import read_mcap
from tests.conftest import CONFIG
from tests.sim.test_episode_start import truth

pytestmark = pytest.mark.integration


def first_ticks(msgs: list[tuple[str, dict]], ids: list[str]) -> dict[tuple[str, int], int]:
    """(robot, episode) -> the first tick that robot ran of that episode, from its poses (episode >= 1)."""
    out: dict[tuple[str, int], int] = {}
    for topic, m in msgs:
        parts = topic.split("/")
        if parts[-1] == "pose" and parts[-2] in ids and m["episode"] >= 1:
            key = (parts[-2], m["episode"])
            out[key] = min(out.get(key, m["tick"]), m["tick"])
    return out


def check_session(out, cfg) -> int:
    """Every robot's features at every episode's first tick against the truth; returns how many were checked."""
    ids = cfg.robot_ids
    msgs = [(m.topic, json.loads(m.data)) for m in read_mcap(out / "session.mcap").messages]
    firsts = first_ticks(msgs, ids)
    checked = 0
    for (rid, episode), tick in sorted(firsts.items()):
        want = truth(cfg, episode)[rid]
        calc = [m for t, m in msgs if t.endswith(f"/robot/{rid}/state/calculated") and m["tick"] == tick]
        assert calc, (rid, episode, tick)
        got = {k: v for k, v in calc[-1]["values"].items() if k in want}
        assert got == {k: want[k] for k in got}, f"{rid} episode {episode} tick {tick}: calculated {got}"
        # its own passive-shared value as of that tick: the last put at or before it
        puts = [m for t, m in msgs if t.endswith(f"/robot/{rid}/state/shared/myBeaconID") and m["tick"] <= tick]
        assert puts and puts[-1]["value"] == want["myBeaconID"], (rid, episode, tick)
        # what the LCI decided with at that tick, and any request it put (what a teacher is shown)
        told = [
            m["state"]
            for t, m in msgs
            if (t.endswith(f"/lci/{rid}/event") or t.endswith(f"/lci/{rid}/request"))
            and m.get("tick") == tick
            and m.get("state")
        ]
        for state in told:
            seen = {**state["shared"], **state["calculated"]}
            assert {k: seen[k] for k in want if k in seen} == {k: want[k] for k in want if k in seen}, (rid, tick)
        checked += 1
    return checked


@pytest.mark.parametrize("mode", ["lockstep", "wall"])
def test_every_episode_starts_with_that_episodes_shared_and_calculated_features(tmp_path, mode):
    # 3 robots, one per beacon: every completed episode ends with every beacon full, which the first tick
    # of the next episode carried before (issue 25: 11 of 11 such labels in two sessions)
    extra = {"clock.max_training_s": 200.0}
    if mode == "wall":  # 30 s of wall time; how many episodes the robots complete in it depends on the
        # machine's load (under a load of 17 on 2 cores, none: one 240 s episode), so episodes are capped at
        # 60 s and at least 4 begin whatever the load; a capped episode's end is a start to check too
        extra.update(
            {"clock.mode": "wall", "clock.speed": 10.0, "clock.max_training_s": 300.0, "clock.max_episode_s": 60.0}
        )
    over = overrides_from(3, "individual", 1, extra=extra)
    s = run(str(CONFIG), str(tmp_path), over, record=str(tmp_path / "session.mcap"))
    assert s["episodes"] >= 2
    n = check_session(tmp_path, load_config(CONFIG, over))
    assert n >= 3 * (s["episodes"] - 1)  # every robot, every episode begun after the first
