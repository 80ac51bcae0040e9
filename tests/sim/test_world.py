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
