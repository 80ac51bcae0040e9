"""Each role's lockstep readiness, and the policy service's fit coalescing, on plain data (no Zenoh)."""

import threading

from fleet.bus.keys import Keys
from fleet.bus.messages import LciEvent, Pose, SharedFeature, StateSnapshot
from fleet.bus.node import Item
from fleet.lockstep.clock_inputs import ClockInputs
from fleet.lockstep.loop import Waiter
from policy_service.node import FitQueue
from sim.robot_state import RobotState

K = Keys("t")
IDS = ["r1", "r2"]


def event(rid, tick, kind="autonomous"):
    return LciEvent(
        robot=rid,
        tick=tick,
        time=float(tick),
        episode=0,
        mode="cba",
        kind=kind,
        action="Stop",
        state=StateSnapshot(vector=[0.0]),
    )


def pose(tick, shared_version=0, handovers=0):
    return Pose(
        tick=tick,
        time=float(tick),
        episode=0,
        x=0.0,
        y=0.0,
        yaw=0.0,
        radius=0.1,
        shared_version=shared_version,
        handovers=handovers,
    )


def test_the_clock_waits_for_every_live_lci_event_and_robot_pose_of_the_tick():
    c = ClockInputs(IDS, K, facts_needed=False)
    c.take(Item("event", K.event("r1"), event("r1", 4)), 4)
    c.take(Item("pose", K.pose("r1"), pose(4)), 4)
    c.take(Item("pose", K.pose("r2"), pose(4)), 4)
    assert not c.ready(4) and c.missing(4) == ["lci/r2"]
    c.take(Item("alive_lci", K.alive("lci", "r2"), False), 4)  # r2's LCI went away: not waited for
    assert c.ready(4)
    c.take(Item("alive_lci", K.alive("lci", "r2"), True), 4)
    c.take(Item("event", K.event("r2"), event("r2", 4)), 4)
    assert c.ready(4) and not c.ready(5)
    assert c.missing(5) == ["lci/r1", "lci/r2", "robot/r1", "robot/r2"]


def test_a_stalled_tick_is_announced_again_often_while_a_peer_that_came_back_has_not_put_its_part():
    from fleet.lockstep.clock_inputs import REANNOUNCE_S, REJOIN_REANNOUNCE_S, REJOIN_S, STALL_FACTOR

    c = ClockInputs(IDS, K, facts_needed=False)
    for r in IDS:
        c.take(Item("alive_lci", K.alive("lci", r), True), 4, now=0.0)  # up from the start: not "back"
    c.take(Item("pose", K.pose("r1"), pose(4)), 4)
    assert c.reannounce_s(4, now=1.0) == REANNOUNCE_S  # r2's pose, r1's and r2's events missing: the usual pace
    c.take(Item("alive_lci", K.alive("lci", "r2"), False), 4, now=2.0)  # killed
    c.take(Item("alive_lci", K.alive("lci", "r2"), True), 4, now=3.0)  # restarted: it may have missed tick 4
    assert c.reannounce_s(4, now=3.5) == REJOIN_REANNOUNCE_S
    c.take(Item("event", K.event("r2"), event("r2", 4)), 4)  # it heard the tick and put its event
    assert c.reannounce_s(4, now=3.6) == REANNOUNCE_S
    assert c.reannounce_s(5, now=3.7) == REJOIN_REANNOUNCE_S  # still rejoining for the next tick ...
    assert c.reannounce_s(5, now=3.0 + REJOIN_S + 1) == REANNOUNCE_S and not c.back  # ... not for ever
    # a fleet whose ticks take seconds (100 robots on 2 cores) is not re-sent every second: only a tick
    # that takes STALL_FACTOR times longer than they do now is announced again
    assert c.reannounce_s(5, now=20.0, typical_s=2.5) == STALL_FACTOR * 2.5
    assert c.reannounce_s(5, now=20.0, typical_s=0.05) == REANNOUNCE_S


def test_the_clock_keeps_a_late_event_as_a_record_and_relays_the_last_pose_of_a_silent_robot():
    c = ClockInputs(IDS, K, facts_needed=False)
    assert c.take(Item("event", K.event("r1"), event("r1", 2)), 3) is not None  # tick 2 is decided: a record
    c.take(Item("pose", K.pose("r1"), pose(3)), 3)
    c.take(Item("pose", K.pose("r2"), pose(1)), 1)
    poses = c.poses_for(4, lockstep=True)
    assert poses["r1"].tick == 3 and poses["r2"].tick == 1  # r2 said nothing at 3: its last pose


def test_the_clock_needs_world_facts_only_for_tasks_that_read_them():
    c = ClockInputs(IDS, K, facts_needed=True)
    for r in IDS:
        c.take(Item("event", K.event(r), event(r, 0)), 0)
        c.take(Item("pose", K.pose(r), pose(0)), 0)
    assert not c.ready(0) and c.missing(0) == ["robot/r1 status", "robot/r2 status"]


def test_a_robot_steps_once_it_has_its_action_and_every_teammates_puts_of_the_tick_before():
    st = RobotState("r1", IDS)
    st.poses["r2"][4] = pose(4, shared_version=3, handovers=1)
    assert not st.ready_to_step(5, first=0)  # no action of tick 4 yet
    st.actions[4] = "Forward"
    assert not st.ready_to_step(5, first=0)  # r2's pose of 4 announces shared version 3 and 1 handover
    st.shared_version["r2"] = 3
    assert st.ready_to_sense(5) and not st.ready_to_step(5, first=0)
    st.handovers_seen["r2"] = 1
    assert st.ready_to_step(5, first=0)


def test_a_robot_does_not_wait_for_a_gone_teammate_nor_for_the_action_before_its_restart():
    st = RobotState("r1", IDS)
    st.poses["r2"][9] = pose(9, shared_version=5)
    st.gone_robots.add("r2")
    assert st.ready_to_step(10, first=10)  # restarted at 10: its LCI put the action of 9 before it listened
    assert not st.ready_to_step(11, first=10)


def test_two_robots_restarted_at_once_do_not_wait_for_each_other_at_their_first_tick():
    """r2 restarted too: the passive-shared version its pose of 9 announces is gone with its old process
    and it puts nothing before its own first tick, which waited for r1's (issue 27: both gave up after
    peer_timeout_s). From the next tick on, r1 waits for r2's puts as ever."""
    st = RobotState("r1", IDS)
    st.poses["r2"][9] = pose(9, shared_version=5)
    assert st.ready_to_step(10, first=10)
    st.poses["r2"][10] = pose(10, shared_version=6)
    st.actions[10] = "Forward"
    assert not st.ready_to_step(11, first=10)
    st.shared_version["r2"] = 6
    assert st.ready_to_step(11, first=10)


def test_fits_are_coalesced_one_at_a_time_per_policy():
    q = FitQueue()
    assert q.train("p", "a") is True  # no fit running: start one
    assert q.train("p", "b") is False and q.train("p", "c") is False  # wait for the running fit
    assert q.train("other", "x") is True  # another policy fits on its own
    done, again = q.fitted("p")
    assert done == ["a"] and again  # one more fit, for both waiting requests
    assert q.train("p", "d") is False
    done, again = q.fitted("p")
    assert done == ["b", "c"] and again
    assert q.fitted("p") == (["d"], False) and q.train("p", "e") is True


class _Inbox:
    def __init__(self, items):
        self.items = list(items)

    def get(self, timeout):
        import queue

        if not self.items:
            raise queue.Empty
        return self.items.pop(0)


class _Node:
    def __init__(self, items):
        self.inbox = _Inbox(items)


def test_the_wait_loop_feeds_items_until_ready_and_stops_on_take_stop_or_deadline():
    seen = []
    items = [Item("shared", K.shared("r1", "f"), SharedFeature(tick=0, value=1.0, version=1)), Item("x", "k")]
    assert Waiter(_Node(items), lambda i: seen.append(i.tag), ready=lambda: len(seen) == 2, poll_s=0.01).run()
    assert seen == ["shared", "x"]
    assert not Waiter(_Node([Item("stop", "")]), lambda i: i.tag == "stop", ready=lambda: False, poll_s=0.01).run()
    stop = threading.Event()
    stop.set()
    assert not Waiter(_Node([]), lambda i: None, ready=lambda: False, stop=stop, poll_s=0.01).run()
    assert not Waiter(_Node([]), lambda i: None, ready=lambda: False, deadline=0.0, poll_s=0.01).run()


def test_a_stalled_teacher_names_what_its_tick_waits_for():
    """The teacher waits all along; it says what is late only when its tick is stalled: an LCI's event
    of the tick, or a request an event says is pending that the teacher never heard."""
    from fleet.bus.messages import ClockTick
    from fleet.config import load_config
    from fleet.teacher.process import TeacherShell
    from fleet.teacher.simulated import TeacherCore
    from tests.conftest import CONFIG

    cfg = load_config(CONFIG, {"robots.count": 2})
    keys = Keys(cfg.fleet.name)

    class Node:
        def __init__(self):
            self.keys, self.put = keys, []

        def publish(self, key, msg):
            self.put.append((key, msg))

    shell = TeacherShell(cfg, "sim", Node(), TeacherCore.from_config(cfg), acks=None)
    assert shell.missing() == ["the clock's first tick"]
    shell.take(Item("clock", keys.clock(), ClockTick(tick=0, time=0.0, episode=0)))
    assert shell.missing() == ["lci/robot1's event of tick 0", "lci/robot2's event of tick 0"]
    asked = event("robot1", 0, kind="request").model_copy(update={"pending": True, "request_id": 3})
    shell.take(Item("event", keys.event("robot1"), asked))
    assert shell.missing() == [
        "lci/robot2's event of tick 0",
        "lci/robot1's request 3 (its event of tick 0 says it is pending; heard up to 0)",
    ]
    assert shell.missing(stalled_s=60.0) == []  # at this tick for less than a minute: not news
