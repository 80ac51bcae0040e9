"""An episode's first tick senses that episode only (issue 25, item 2): what a robot was told at the
tick before belongs to the episode that ended. Pure logic (``sim.robot_state``) and the in-process
fleet's worlds (``fleet.inproc.worlds``), no Zenoh."""

from fleet.bus.messages import ClockTick, Pose
from fleet.config import load_config
from fleet.inproc.worlds import InProcessFleet, run_rules
from sim.beacon_world import WorldParams
from sim.robot_state import RobotState, starts_episode
from sim.sensing import calculated, default_capacity, my_beacon, start_poses
from tests.conftest import CONFIG

IDS = ["r1", "r2", "r3"]


def pose(tick: int, episode: int, x: float = 0.0) -> Pose:
    return Pose(tick=tick, time=float(tick), episode=episode, x=x, y=0.0, yaw=0.0, radius=0.1)


def heard(st: RobotState, tick: int, episode: int, beacon: float) -> None:
    """Teammates r2 and r3 at ``beacon`` by their passive-shared puts and poses of ``tick``."""
    for r in ("r2", "r3"):
        st.shared[r].setdefault("myBeaconID", []).append((tick, beacon))
        st.poses[r][tick] = pose(tick, episode, x=1.5)


def test_a_tick_starts_an_episode_at_a_reset_at_tick_0_and_when_a_robot_missed_the_reset():
    assert starts_episode(ClockTick(tick=0, time=0.0, episode=0), 0, None)
    assert starts_episode(ClockTick(tick=40, time=40.0, episode=2, reset=True), 40, 1)
    assert not starts_episode(ClockTick(tick=41, time=41.0, episode=2), 41, 2)
    # wall clock: the robot's link was down over the reset tick 40; its next tick 43 is of episode 2
    assert starts_episode(ClockTick(tick=43, time=43.0, episode=2), 43, 1)
    # a restarted robot rejoining in the middle of an episode does not start it over (rejoin sets the episode)
    assert not starts_episode(ClockTick(tick=43, time=43.0, episode=2), 43, 2)


def test_at_an_episodes_first_tick_a_robot_senses_nothing_of_the_episode_that_ended():
    st = RobotState("r1", IDS)
    heard(st, 39, episode=1, beacon=2.0)  # the last tick of episode 1: both teammates at beacon 2
    reset = ClockTick(tick=40, time=40.0, episode=2, reset=True, poses={r: st.poses[r][39] for r in ("r2", "r3")})
    assert st.peers(40, reset, new_episode=True) == ({}, {})
    # the same tick read as if it were not a first tick would carry episode 1's values: what the fix removes
    assert st.peers(40, ClockTick(tick=40, time=40.0, episode=1, poses=reset.poses), False)[0] == {
        "r2": {"myBeaconID": 2.0},
        "r3": {"myBeaconID": 2.0},
    }
    # tick 41: the teammates' puts and poses of tick 40, episode 2's first tick, at no beacon
    heard(st, 40, episode=2, beacon=-1.0)
    nxt = ClockTick(tick=41, time=41.0, episode=2, poses={r: st.poses[r][40] for r in ("r2", "r3")})
    shared, poses = st.peers(41, nxt, new_episode=False)
    assert shared == {"r2": {"myBeaconID": -1.0}, "r3": {"myBeaconID": -1.0}}
    assert set(poses) == {"r2", "r3"} and all(p.episode == 2 for p in poses.values())


def test_wall_clock_a_teammate_that_has_not_started_the_episode_yet_is_not_heard():
    st = RobotState("r1", IDS)
    heard(st, 39, episode=1, beacon=3.0)
    st.shared["r2"]["myBeaconID"].append((40, -1.0))
    st.poses["r2"][40] = pose(40, 2)  # r2 ran episode 2's first tick; r3 (lagging) has not
    clk = ClockTick(tick=41, time=41.0, episode=2, poses={"r2": st.poses["r2"][40], "r3": st.poses["r3"][39]})
    shared, poses = st.peers(41, clk, new_episode=False)
    assert shared == {"r2": {"myBeaconID": -1.0}} and set(poses) == {"r2"}
    st.gone_robots.add("r2")  # a teammate gone is absent
    assert st.peers(41, clk, new_episode=False) == ({}, {})


def truth(cfg, episode: int) -> dict[str, dict[str, float]]:
    """Every robot's myBeaconID and calculated beacon features at the start poses of ``episode``."""
    p, n = WorldParams.from_dict(cfg.world), len(cfg.robot_ids)
    cap = default_capacity(cfg.task, n)
    at = p.at_beacon_m if p.at_beacon_m is not None else 0.35 + 0.25 * cap
    mine = [my_beacon(s, list(p.beacons), at) for s in start_poses(n, episode, cfg.fleet.seed)]
    return {
        rid: {
            "myBeaconID": float(mine[i]),
            **calculated([b for j, b in enumerate(mine) if j != i], len(p.beacons), cap),
        }
        for i, rid in enumerate(cfg.robot_ids)
    }


def test_the_in_process_fleet_starts_each_episode_with_that_episodes_calculated_features():
    cfg = load_config(CONFIG, {"robots.count": 3, "fleet.seed": 2})
    with InProcessFleet(cfg) as fleet:
        ticks, _ = run_rules(fleet, 0)  # the rules finish episode 0: every robot at a beacon, every beacon full
        assert ticks is not None
        end = fleet.tick(0, False, [None] * 3)  # the last state of episode 0, as its teammates left it
        assert all(any(f[f"B{b}_full"] for b in (1, 2, 3)) for f in end.features.values())
        for episode in (1, 2):
            first = fleet.tick(episode, True, [None] * 3)
            want = truth(cfg, episode)
            for rid, f in first.features.items():
                assert {k: f[k] for k in want[rid] if k in f} == {k: v for k, v in want[rid].items() if k in f}, rid
