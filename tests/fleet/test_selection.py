import numpy as np

from fleet.teacher.selection import (
    Pending,
    SelectionState,
    fifo,
    longest_wait,
    lowest_confidence,
    random_,
    round_robin,
    settle_most,
    settles,
)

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


def test_longest_wait_takes_the_robot_that_has_waited_most_in_all():
    s = state()
    s.now = 5.0
    s.waited = {"r1": 10.0}  # r1 waited long on its earlier requests
    assert longest_wait(D, s) == "r1"  # 10 + 1 s against r3's 4 s
    s.waited = {}
    assert longest_wait(D, s) == "r3"  # nothing answered yet: the oldest request, as fifo


def test_settle_most_takes_the_request_with_most_neighbours_of_the_same_policy():
    near = [
        Pending("r1", 1, 3.0, 0.5, 0, (0.50, 0.50), "common"),
        Pending("r2", 1, 2.0, 0.5, 1, (0.10, 0.90), "common"),  # oldest, but alone
        Pending("r3", 1, 4.0, 0.5, 2, (0.55, 0.52), "common"),
        Pending("r4", 1, 5.0, 0.5, 3, (0.52, 0.47), "common"),
    ]
    s = state()
    s.robots = ["r1", "r2", "r3", "r4"]
    s.radius = 0.1
    assert settles(near[0], near, 0.1) == 2 and settles(near[1], near, 0.1) == 0
    assert settle_most(near, s) == "r1"  # r1, r3, r4 each settle two; r1 asked first
    # individual policies: a neighbour of another policy settles nothing, so it is fifo
    indiv = [Pending(p.robot, p.request_id, p.time, p.confidence, p.order, p.vector, p.robot) for p in near]
    assert settle_most(indiv, s) == "r2"
