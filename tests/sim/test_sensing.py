import math

import numpy as np
import pytest

from sim.sensing import (
    FAR_MM,
    FAR_RAD,
    SensorSpec,
    beacon_counts,
    beacon_full,
    in_view,
    joined_beacon,
    my_beacon,
    observe,
    relative,
    start_poses,
)


def test_relative_distance_and_bearing():
    d, a = relative((0.0, 0.0, 0.0), (1.0, 1.0))
    assert d == pytest.approx(1000 * math.sqrt(2)) and a == pytest.approx(math.pi / 4)
    _, a = relative((0.0, 0.0, math.pi / 2), (1.0, 0.0))
    assert a == pytest.approx(-math.pi / 2)


def test_out_of_view_gives_paper_defaults():
    spec = SensorSpec()
    assert not in_view(1000, 1.0, spec) and in_view(1000, 0.5, spec)
    assert observe(1000, 0.1, False, spec, np.random.default_rng(0)) == (FAR_MM, FAR_RAD)
    d, a = observe(1000, 0.1, True, spec, np.random.default_rng(0))
    assert abs(d - 1000) < 200 and abs(a - 0.1) < 0.2


def test_my_beacon_and_counts():
    beacons = [(0, 2), (-2, -1), (2, -1)]
    assert my_beacon((0, 1.6, 0), beacons, 0.5) == 1
    assert my_beacon((0, 0, 0), beacons, 0.5) == -1
    assert beacon_counts([1, 1, 3, -1], 3) == [2, 0, 1]
    assert beacon_full([2, 0, 1], 2) == [1, 0, 0]


def test_start_poses_are_deterministic_and_apart():
    a, b = start_poses(7, 3, 1), start_poses(7, 3, 1)
    assert a == b and start_poses(7, 4, 1) != a
    for i in range(7):
        for j in range(i):
            assert math.hypot(a[i][0] - a[j][0], a[i][1] - a[j][1]) > 0.24


def test_calculated_features_from_teammates_beacons():
    from sim.sensing import calculated, default_capacity

    assert calculated([1, 1, 3, -1], 3, 2) == {
        "B1_nr": 2.0,
        "B1_full": 1.0,
        "B2_nr": 0.0,
        "B2_full": 0.0,
        "B3_nr": 1.0,
        "B3_full": 0.0,
    }
    assert default_capacity({}, 7) == 3 and default_capacity({}, 3) == 1 and default_capacity({"capacity": 5}, 7) == 5


def test_a_robot_behind_the_crowd_at_a_beacon_joins_it():
    beacons = [(0.0, 1.7), (-1.6, -0.9)]
    r, touch = 0.8, 0.28
    # A stopped on the rim of beacon 1; B right behind it, outside r, in A's way to the beacon
    a = (0.0, 1.7 - 0.79)
    b = (0.0, 1.7 - 0.79 - 0.25, 0.0)
    assert my_beacon(b, beacons, r) == -1
    assert joined_beacon(b, beacons, r, [(a[0], a[1], 1)], touch, capacity=3) == 1
    # not if the teammate it touches is at no beacon, or too far from the beacon for a crowd of 3
    assert joined_beacon(b, beacons, r, [(a[0], a[1], -1)], touch, capacity=3) == -1
    far = (0.0, 1.7 - r - 2 * touch - 0.1, 0.0)
    assert joined_beacon(far, beacons, r, [(0.0, far[1] + 0.25, 1)], touch, capacity=3) == -1
    # capacity 1: nobody joins (the rim is the crowd); a teammate out of touch does not count
    assert joined_beacon(b, beacons, r, [(a[0], a[1], 1)], touch, capacity=1) == -1
    assert joined_beacon(b, beacons, r, [(0.5, a[1], 1)], touch, capacity=3) == -1
    # within r of a beacon: that beacon, whatever the teammates
    assert joined_beacon((0.0, 1.2, 0.0), beacons, r, [(0.0, 1.0, 2)], touch, capacity=3) == 1
