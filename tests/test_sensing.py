import math

import numpy as np
import pytest

from sim.sensing import (FAR_MM, FAR_RAD, SensorSpec, beacon_counts, beacon_full, in_view, my_beacon, observe,
                         relative, start_poses)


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
    assert calculated([1, 1, 3, -1], 3, 2) == {"B1_nr": 2.0, "B1_full": 1.0, "B2_nr": 0.0, "B2_full": 0.0,
                                                "B3_nr": 1.0, "B3_full": 0.0}
    assert default_capacity({}, 7) == 3 and default_capacity({}, 3) == 1 and default_capacity({"capacity": 5}, 7) == 5
