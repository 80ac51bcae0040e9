"""Each robot's own certificate (issue 25, item 3; ``clock.certify_steps``): the fleet's clean episodes
end training only once every robot that acts has acted on its policy that many steps in a row with no
request, no demonstration and no correction. Plain data (``fleet.lockstep.episodes.Episodes``)."""

from fleet.bus.messages import LciEvent
from fleet.lockstep.episodes import Episodes


def ev(rid: str, tick: int, kind: str = "autonomous", mode: str = "cba", c: int = 0) -> LciEvent:
    return LciEvent(robot=rid, tick=tick, time=float(tick), episode=0, mode=mode, kind=kind, corrections=c)


def run(e: Episodes, episodes: list[list[dict[str, LciEvent]]]) -> list[bool]:
    """Feed episodes of ticks (the last tick of each ends it); learned after each verdict."""
    out, tick = [], 0
    for ep in episodes:
        for i, events in enumerate(ep):
            e.on_tick(
                tick, float(tick), {r: x.model_copy(update={"tick": tick}) for r, x in events.items()}, i == len(ep) - 1
            )
            tick += 1
        out.append(e.learned)
    return out


def test_without_certify_steps_clean_episodes_alone_end_training():
    quiet = [{"r1": ev("r1", 0)}] * 3
    assert run(Episodes(1.0, 100.0, clean_needed=2), [quiet, quiet, quiet]) == [False, False, True]


def test_a_robot_must_act_certify_steps_in_a_row_on_its_policy():
    e = Episodes(1.0, 100.0, clean_needed=2, certify_steps=8)
    quiet = [{"r1": ev("r1", 0)}] * 3  # episodes of 3 steps: 2 clean ones are 6 steps, short of 8
    got = run(e, [quiet, quiet, quiet, quiet])
    assert got == [False, False, False, True]
    assert e.list[1].get("uncertified") == {"r1": 6} and e.list[2].get("learned")


def test_a_request_a_demonstration_or_a_correction_starts_the_run_again_and_off_robots_do_not_hold_it_up():
    e = Episodes(1.0, 100.0, clean_needed=1, certify_steps=4)
    for t, kind in enumerate(["autonomous", "autonomous", "autonomous", "request", "waiting", "demonstrated"]):
        e.count_steps({"r1": ev("r1", t, kind)})
    assert e.streak["r1"] == 0
    e.count_steps({"r1": ev("r1", 6)})
    e.count_steps({"r1": ev("r1", 7, c=1)})  # a correction came in: the run starts again
    assert e.streak["r1"] == 0
    e.count_steps({"r1": ev("r1", 8, c=1), "r2": ev("r2", 8, "idle", mode="off")})
    assert e.uncertified() == {"r1": 1}  # r2 is off: it does not hold training up
    for t in range(9, 12):
        e.count_steps({"r1": ev("r1", t, c=1), "r2": ev("r2", t, "idle", mode="off")})
    assert e.uncertified() == {}
    e.count_steps({"r1": ev("r1", 12, c=1), "r2": ev("r2", 12, "autonomous", mode="autonomous")})
    assert e.uncertified() == {"r2": 1}  # switched on again: it shows its policy from the start
