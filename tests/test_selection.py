import numpy as np

from fleet.teacher.selection import Pending, SelectionState, fifo, lowest_confidence, random_, round_robin

D = [Pending("r2", 5, 3.0, 0.4, 1), Pending("r1", 7, 4.0, 0.2, 0), Pending("r3", 2, 1.0, 0.9, 2)]


def state(last=None):
    return SelectionState(rng=np.random.default_rng(0), last=last, robots=["r1", "r2", "r3"])


def test_fifo_takes_the_oldest():
    assert fifo(D, state()) == "r3"


def test_round_robin_takes_the_next_robot_after_the_last_served():
    assert round_robin(D, state("r1")) == "r2"
    assert round_robin(D, state("r3")) == "r1"
    assert round_robin(D, state()) == "r1"


def test_lowest_confidence_first():
    assert lowest_confidence(D, state()) == "r1"


def test_random_is_seeded():
    a = [random_(D, s) for s in [state()] for _ in range(5)]
    b = [random_(D, s) for s in [state()] for _ in range(5)]
    assert a == b and set(a) <= {"r1", "r2", "r3"}
