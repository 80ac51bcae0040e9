import pytest

from fleet.bus.messages import StateSnapshot
from lci.cba import Answer, LciCore, Refused, find_step, needs_query

S = StateSnapshot(vector=[1.0, 2.0], private={"a": 1.0}, shared={"b": 2.0})
SURE = Answer("Forward", 0.95, 0.01, True, version=3)
UNSURE = Answer("Left", 0.4, 0.5, False, version=3)


def core(mode="cba"):
    return LciCore("r1", "r1", ("Forward", "Left", "Stop"), mode=mode)


def test_confident_execution_acts_or_requests():
    c = core()
    assert c.step(0, 0.0, 0, S, SURE).kind == "autonomous"
    st = c.step(1, 0.25, 0, S, UNSURE)
    assert st.kind == "request" and st.action is None and c.pending.recommendation == "Left"
    assert c.step(2, 0.5, 0, S, UNSURE).kind == "waiting"


def test_demonstration_is_applied_only_when_committed():
    c = core()
    c.step(0, 0.0, 0, S, UNSURE)
    rec = c.plan_demonstration("Stop", c.pending.id, 0, "t")
    assert c.pending is not None and rec.action == "Stop" and rec.state == S  # not yet durable
    answered = c.commit(rec)
    assert answered is not None and c.pending is None and c.demonstrations == 1
    st = c.step(1, 0.25, 0, S, None)
    assert st.kind == "demonstrated" and st.action == "Stop"


def test_refusals_name_the_reason():
    c = core()
    with pytest.raises(Refused, match="no pending request"):
        c.plan_demonstration("Stop", None, 0, "t")
    c.step(0, 0.0, 0, S, UNSURE)
    with pytest.raises(Refused, match="'Jump'"):
        c.plan_demonstration("Jump", None, 0, "t")
    with pytest.raises(Refused, match="no longer pending"):
        c.plan_demonstration("Stop", 99, 0, "t")
    with pytest.raises(Refused, match="nothing to undo"):
        c.plan_undo(0, 0.0, 0, "t")


def test_withdraws_when_another_demonstration_settled_it():
    c = core()
    c.step(0, 0.0, 0, S, Answer("Left", 0.4, 0.5, False, version=1))
    st = c.step(1, 0.25, 0, S, Answer("Left", 0.9, 0.01, True, version=2))
    assert st.kind == "autonomous" and st.withdrawn is not None and c.pending is None


def test_correction_relabels_the_autonomous_step_and_undo_removes_it():
    c = core()
    c.step(4, 1.0, 0, S, SURE)
    rec = c.plan_correction("Left", None, "t")
    assert rec.kind == "correction" and rec.tick == 4 and rec.action == "Left"
    c.commit(rec)
    u = c.plan_undo(5, 1.25, 0, "t")
    assert u.undoes == rec.seq
    c.commit(u)
    with pytest.raises(Refused):
        c.plan_undo(6, 1.5, 0, "t")
    with pytest.raises(Refused, match="tick 99"):
        c.plan_correction("Left", 99, "t")


def test_modes():
    c = core("manual")
    assert c.plan_demonstration("Left", None, 0, "t") is None  # manual: drive, learn nothing
    assert c.step(0, 0, 0, S, None).action == "Left"
    assert c.step(1, 0, 0, S, None).kind == "idle"
    c.set_mode("non_interactive")
    assert c.step(2, 0, 0, S, None).kind == "request"
    c.set_mode("autonomous")
    assert c.pending is None  # withdrawn
    assert c.step(3, 0, 0, S, UNSURE).action == "Left"
    c.set_mode("off")
    assert c.step(4, 0, 0, S, SURE).action is None
    with pytest.raises(Refused):
        c.set_mode("warp")
    assert needs_query("cba", None) and not needs_query("cba", "Left") and not needs_query("manual", None)
    assert needs_query("cba", None, pending=True, shared_policy=True)
    assert not needs_query("cba", None, pending=True, shared_policy=False)


def test_new_episode_withdraws_the_pending_request():
    c = core()
    c.step(0, 0, 0, S, UNSURE)
    assert c.new_episode() is not None and c.pending is None


def test_a_correction_under_a_pending_request_is_noted():
    c = core()
    c.step(0, 0.0, 0, S, SURE)
    c.step(1, 0.25, 0, S, UNSURE)
    assert not c.changed_while_pending
    c.commit(c.plan_correction("Left", 0, "t"))
    assert c.changed_while_pending


def test_an_action_driven_in_manual_mode_survives_an_episode_reset():
    c = core("manual")
    c.plan_demonstration("Stop", None, 0, "t")
    c.new_episode()  # the person's click came just before the reset: the robot still does it
    assert c.step(0, 0, 1, S, None).action == "Stop"
    d = core()
    d.step(0, 0, 0, S, UNSURE)
    d.commit(d.plan_demonstration("Left", d.pending.id, 0, "t"))
    d.new_episode()  # a demonstrated action is about the last episode's state: dropped
    assert d.queued is None


def state_at(t):
    return StateSnapshot(vector=[float(t), 0.0], private={"a": float(t)})


def test_a_correction_relabels_the_step_it_names_not_the_latest():
    c = core()
    for t in range(10, 15):
        c.step(t, t * 0.25, 0, state_at(t), SURE)
    rec = c.plan_correction("Left", 11, "person")  # judged at t11; the robot is at t14 by now
    assert rec.tick == 11 and rec.state == state_at(11) and rec.time == 11 * 0.25


def test_the_lci_keeps_a_window_of_steps_and_says_why_it_refuses_one():
    c = LciCore("r1", "r1", ("Forward", "Left", "Stop"), window=3)
    with pytest.raises(Refused, match="no autonomous step yet"):
        c.plan_correction("Left", 5, "t")
    c.step(1, 0.0, 0, state_at(1), SURE)
    c.step(2, 0.0, 0, state_at(2), UNSURE)  # a request: not an autonomous step
    c.step(3, 0.0, 0, state_at(3), None)  # waiting
    c.commit(c.plan_demonstration("Left", c.pending.id, 0, "t"))
    c.step(4, 0.0, 0, state_at(4), None)  # demonstrated
    for t in (5, 6, 7):
        c.step(t, 0.0, 0, state_at(t), SURE)
    with pytest.raises(Refused, match=r"no longer holds tick 1: it keeps its last 3 autonomous steps \(t5..t7\)"):
        c.plan_correction("Left", 1, "t")
    with pytest.raises(Refused, match="after its last autonomous step"):
        c.plan_correction("Left", 8, "t")
    c.step(9, 0.0, 0, state_at(9), UNSURE)
    c.commit(c.plan_demonstration("Stop", c.pending.id, 0, "t"))
    c.step(10, 0.0, 0, state_at(10), None)
    c.step(11, 0.0, 0, state_at(11), SURE)
    with pytest.raises(Refused, match="no autonomous step at tick 9"):
        c.plan_correction("Left", 9, "t")
    assert c.plan_correction("Left", 6, "t").state == state_at(6)
    assert c.plan_correction("Left", None, "t").tick == 11  # no tick: the last step


def test_find_step_is_plain():
    h = [(3, 0.0, 0, "s3", "Forward"), (5, 0.0, 0, "s5", "Left")]
    assert find_step(h, 5, "r1")[3] == "s5" and find_step(h, None, "r1")[0] == 5
    with pytest.raises(Refused, match="t3..t5"):
        find_step(h, 4, "r1")


def test_a_step_is_corrected_once_until_its_correction_is_undone():
    c = core()
    c.step(4, 1.0, 0, S, SURE)
    first = c.plan_correction("Left", 4, "t")
    c.commit(first)
    with pytest.raises(Refused, match=r"already corrected to Left \(#1\)"):
        c.plan_correction("Stop", 4, "t")
    c.commit(c.plan_undo(5, 1.25, 0, "t"))
    assert c.plan_correction("Stop", 4, "t").action == "Stop"


def test_a_request_carries_the_recommendation_s_tau_conf():
    c = core()
    c.step(0, 0.0, 0, S, Answer("Left", 0.31, 0.1, False, version=1, tau_conf=0.62))
    msg = c.request_message(c.pending, True)
    assert msg.recommendation == "Left" and msg.confidence == 0.31 and msg.tau_conf == 0.62
    assert c.event(1, 0.0, 0, "correction", "Left", step=0).step == 0


def test_a_held_robot_holds_still_until_let_go_and_keeps_its_steps_to_correct():
    c = core("autonomous")
    c.step(1, 0.0, 0, state_at(1), SURE)
    c.set_hold("autonomous", True)
    st = c.step(2, 0.0, 0, state_at(2), SURE)
    assert st.action is None and st.kind == "idle" and c.event(2, 0.0, 0, st.kind, None).held
    assert c.plan_correction("Left", 1, "t").state == state_at(1)  # the step judged is still there
    with pytest.raises(Refused, match="not 'cba'"):
        c.set_hold("cba", False)  # the page saw another mode: nothing is let go
    c.set_hold("autonomous", False)
    assert c.step(3, 0.0, 0, state_at(3), SURE).action == "Forward"
    c.set_hold("autonomous", True)
    c.set_mode("cba")  # a mode switch lets go
    assert not c.held
    with pytest.raises(Refused, match="acts on nothing"):
        core("manual").set_hold("manual", True)
