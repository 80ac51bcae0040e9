"""The PyBullet world itself (real physics, one DIRECT client per world)."""

import math

import numpy as np

from sim.beacon_world import BeaconWorld, WorldParams


def test_forward_turn_and_walls():
    w = BeaconWorld(WorldParams(), 1, 0, 1, 0.25)
    try:
        w.reset(0)
        x0, y0, yaw0 = w.pose()
        w.step("Left")
        w.step("Left")
        turned = (w.pose()[2] - yaw0) % (2 * math.pi)
        expect = 2 * w.p.turn_rps * 0.25
        assert 0.7 * expect < turned < 1.3 * expect
        for _ in range(80):
            w.step("Forward")
        x, y, _ = w.pose()
        assert abs(x) < 2.0 and abs(y) < 2.0  # the walls hold
        assert math.hypot(x - x0, y - y0) > 1.0
    finally:
        w.close()


def test_teammate_occludes_a_beacon():
    p = WorldParams()
    w = BeaconWorld(p, 2, 0, 1, 0.25)
    try:
        bx, by = p.beacons[0]
        yaw = math.atan2(by, bx)
        w.bc.resetBasePositionAndOrientation(w.body, [0, 0, w.z], w.bc.getQuaternionFromEuler([0, 0, yaw]))
        w.set_teammates({1: (10, 10, 0)})
        seen, _ = w.sense_private(np.random.default_rng(0))
        assert seen["B1_d"] < 4000
        d = math.hypot(bx, by)
        w.set_teammates({1: (0.28 * bx / d, 0.28 * by / d, 0)})  # right in front of the camera
        hidden, _ = w.sense_private(np.random.default_rng(0))
        assert hidden["B1_d"] == 4000 and hidden["B1_a"] == 1.8
    finally:
        w.close()


def test_my_beacon_id_near_a_beacon():
    p = WorldParams()
    w = BeaconWorld(p, 1, 0, 1, 0.25)
    try:
        bx, by = p.beacons[2]
        w.bc.resetBasePositionAndOrientation(w.body, [bx - 0.3, by, w.z], [0, 0, 0, 1])
        _, mine = w.sense_private(np.random.default_rng(0))
        assert mine == 3
    finally:
        w.close()


def test_in_one_process_a_staggered_robot_waits_outside_the_arena_as_the_robot_process_has_it():
    # fleet/inproc/worlds.py, as sim/robot_node.py: until it joins no physics, teammates see it outside the
    # arena and its passive-shared myBeaconID is -1 (at no beacon); then it runs its actions
    from fleet.config import SHIPPED, load_config
    from fleet.inproc.worlds import InProcessFleet

    cfg = load_config(SHIPPED / "beacon_homing.toml", {"robots.count": 2, "robots.stagger_s": 3.0})
    with InProcessFleet(cfg) as fleet:
        late = fleet.worlds[1]
        view = fleet.tick(0, True, [None, None], 0.0)
        placed, first = late.pose(), fleet.worlds[0].pose()
        for t in (1.0, 2.0):
            view = fleet.tick(0, False, ["Forward", "Forward"], t)
            assert late.pose() == placed and fleet.poses[1] == late.hidden_pose()
            assert view.features["robot2"]["myBeaconID"] == -1.0 and fleet.shared[1] == {"myBeaconID": -1.0}
        assert fleet.worlds[0].pose() != first  # the first robot has moved all along
        fleet.tick(0, False, ["Forward", "Forward"], 3.0)  # the second joins
        assert late.pose() != placed and fleet.poses[1] == late.pose()
