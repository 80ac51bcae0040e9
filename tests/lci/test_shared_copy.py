"""An LCI's copy of a shared policy (lci/shared_copy.py): it decides exactly as the policy service
would, and only while it is the version the service holds; and the pieces of the wire that tell it so
(the service puts the model after each fit before any train reply, a query's reply brings it when
asked, each teacher's done names the versions its commands trained), on plain data without Zenoh."""

import io

import pytest

from fleet.bus.keys import Keys
from fleet.bus.messages import Ack, PolicyModel, PolicyQuery, TrainReply, TrainRequest, decode, encode
from fleet.bus.node import Item
from fleet.config import load_config
from lci.shared_copy import SharedCopy
from policy_service.model import decide, params_of
from policy_service.node import PolicyService, ServiceShell
from tests.conftest import CONFIG


def wire(msg: PolicyModel) -> PolicyModel:
    """As a receiver decodes it."""
    return decode(encode(msg), PolicyModel.encoding(), PolicyModel, "policy/common/model")


def common(robots: int = 3, **extra):
    return load_config(CONFIG, {"robots.count": robots, "policy.mode": "common", **extra})


def point(i: int, label: str) -> dict:
    x = [(400.0 + 97 * i) % 4000.0, 0.1 * (i % 7) - 0.3, 900.0, -0.5, 2500.0, 1.2, float(i % 3), 0.0, float(i % 2), 0.0]
    return {"id": f"robot1:{i}", "x": x, "label": label}


def trained(svc: PolicyService, n: int, pid: str = "common"):
    labels = ["Forward", "Left", "Right", "Search", "Stop"]
    svc.apply(pid, TrainRequest.model_validate({"add": [point(i, labels[i % 5]) for i in range(n)]}))
    ds = svc.datasets[pid]
    svc.models[pid] = svc.refit(pid, dict(ds.points), ds.version)
    return svc.models[pid]


def test_the_copy_decides_exactly_as_the_service_answers():
    cfg = common()
    svc = PolicyService(cfg)
    model = trained(svc, 25)
    assert model.wire is not None and model.replica is not None
    copy = SharedCopy(params_of(cfg.for_policy("common")))
    assert copy.take(wire(model.wire)) is None and copy.current().version == model.version
    states = [point(i, "Stop")["x"] for i in range(40, 80)] + [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 1.0, 1.0, 1.0]]
    reply = svc.answer("common", PolicyQuery(states=states))
    mine = decide(copy.current(), copy.params, states)
    assert [(a.action, a.confidence, a.nn_distance, a.autonomous) for a in reply.answers] == mine
    assert reply.version == copy.current().version and reply.model is None


def test_the_copy_is_used_only_while_it_is_the_version_the_service_holds():
    cfg = common()
    svc = PolicyService(cfg)
    copy = SharedCopy(params_of(cfg.for_policy("common")))
    assert copy.current() is None  # nothing heard: ask
    v1 = trained(svc, 12)
    copy.take(wire(v1.wire))
    assert copy.current() is not None  # nothing says the service holds more
    copy.must_have(v1.version + 1)  # a teacher's done: its commands trained a newer one
    assert copy.current() is None
    assert copy.want_model() is True and copy.want_model() is False  # the query brings it, once per version
    v2 = trained(svc, 14)
    assert v2.version == v1.version + 1
    copy.take(wire(v2.wire))
    assert copy.current().version == v2.version
    copy.take(wire(v1.wire))  # an older one heard late is not taken
    assert copy.current().version == v2.version
    copy.must_have(v1.version)  # versions only grow: an older must-have changes nothing
    assert copy.current().version == v2.version
    copy.must_have(v2.version + 5)
    assert copy.current() is None
    copy.service_has(v2.version)  # the service's own word replaces a stale count (a restart)
    assert copy.current().version == v2.version
    copy.reset()
    assert copy.current() is None and copy.must == 0 and copy.want_model() is True


def test_a_model_that_does_not_fit_the_policy_is_refused_and_the_copy_kept():
    cfg = common()
    svc = PolicyService(cfg)
    copy = SharedCopy(params_of(cfg.for_policy("common")))
    good = trained(svc, 12).wire
    copy.take(wire(good))
    narrow = good.model_copy(update={"version": good.version + 1})
    narrow.arrays = dict(good.arrays, X=type(good.arrays["X"]).of([[0.0, 1.0]]))
    why = copy.take(narrow)
    assert why and "'X'" in why
    assert copy.current().version == good.version


def test_a_query_brings_the_current_model_when_asked():
    cfg = common()
    svc = PolicyService(cfg)
    assert svc.answer("common", PolicyQuery(states=[point(0, "Stop")["x"]], model=True)).model.version == 0
    m = trained(svc, 12)
    r = svc.answer("common", PolicyQuery(states=[point(0, "Stop")["x"]], model=True))
    assert r.model == m.wire and r.version == m.version


class FakeNode:
    def __init__(self, keys):
        self.keys, self.sent = keys, []

    def publish(self, key, msg):
        self.sent.append(("put", str(key), msg))

    def reply(self, item, msg):
        self.sent.append(("reply", str(item.key), msg))


def shell_of(cfg):
    svc = PolicyService(cfg)
    shell = ServiceShell.__new__(ServiceShell)  # no fit thread: fits are handed in as the worker would
    shell.cfg, shell.svc, shell.keys = cfg, svc, Keys(cfg.fleet.name)
    shell.node = FakeNode(shell.keys)
    from policy_service.node import FitQueue

    shell.fits = FitQueue()
    return shell, svc


@pytest.mark.parametrize("mode, robots", [("common", 3), ("individual", 3), ("common", 1)])
def test_the_service_puts_a_shared_policys_model_before_it_answers_the_trains(mode, robots):
    cfg = load_config(CONFIG, {"robots.count": robots, "policy.mode": mode, "policy.shared_replica": True})
    shell, svc = shell_of(cfg)
    pid = cfg.policy_id("robot1")
    train = Item("train", shell.keys.policy_train(pid), TrainRequest(source="robot1"))
    assert shell.fits.train(pid, train)
    model = trained(PolicyService(cfg), 12, pid)
    shell.fitted(Item("fitted", pid, model))
    kinds = [(k, key.rsplit("/", 1)[1]) for k, key, _ in shell.node.sent]
    if mode == "common" and robots > 1:
        assert kinds == [("put", "model"), ("reply", "train")]
        assert shell.node.sent[0][2] == model.wire and svc.models[pid] is model
    else:  # an individual policy (or a fleet of one): its train reply carries it, nothing is put
        assert kinds == [("reply", "train")]
    assert isinstance(shell.node.sent[-1][2], TrainReply) and shell.node.sent[-1][2].version == model.version


def test_no_model_is_put_with_the_switch_off():
    for extra in ({"policy.shared_replica": False}, {"policy.replica": False}):
        shell, svc = shell_of(common(**extra))
        assert svc.published == set()


def test_a_teachers_done_names_the_versions_its_commands_trained():
    from fleet.teacher.process import TeacherShell
    from fleet.teacher.simulated import Command, TeacherCore

    cfg = common()
    keys = Keys(cfg.fleet.name)
    acks = iter(
        [Ack(ok=True, seq=1, trained=True, policy_version=7), Ack(ok=True, seq=2, trained=True, policy_version=5)]
    )

    class Node:
        def __init__(self):
            self.keys = keys

        def get(self, key, msg, timeout):
            return [(str(key), next(acks))]

    shell = TeacherShell(cfg, "sim", Node(), TeacherCore.from_config(cfg), acks=io.StringIO())
    shell.command(Command("demonstration", "robot1", "Stop", request_id=1), 0, 0.0)
    shell.command(Command("demonstration", "robot2", "Left", request_id=2), 0, 0.0)
    done = shell.done_of(0)
    assert done.policies == {"common": 7}
    assert decode(encode(done), done.encoding(), type(done), keys.teacher_tick("sim")).policies == {"common": 7}


def test_only_the_policy_service_puts_a_model_and_its_lcis_and_the_recorder_take_it():
    from fleet.bus.trust import PUT, audience, owns

    key = Keys("f").policy_model("common")
    assert owns("policy/service", PUT, key) is None
    for other in ("lci/robot1", "robot/robot1", "teacher/sim", "clock/main"):
        assert "may not put" in owns(other, PUT, key), other
    takes = audience(PUT, key)
    assert takes("lci/robot1") and takes("recorder/session")
    assert not takes("robot/robot1") and not takes("clock/main") and not takes("gui/main")


def test_the_lci_shell_decides_with_its_copy_and_asks_while_it_is_behind(tmp_path):
    """lci/node.py's Lci around its SharedCopy, with a node that answers queries from a PolicyService."""
    from fleet.bus.messages import ClockTick, PolicyReply, TeacherTick
    from lci.node import Lci

    cfg = common(**{"policy.shared_replica": True})
    svc = PolicyService(cfg)
    keys = Keys(cfg.fleet.name)

    class Node:
        def __init__(self):
            self.keys, self.asked, self.refused = keys, [], []

        def get(self, key, msg, timeout):
            self.asked.append(msg)
            body = encode(svc.answer("common", msg))
            return [(str(key), decode(body, PolicyReply.encoding(), PolicyReply, str(key)))]

        def publish(self, key, msg):
            pass

        def refuse(self, key, why, what="rejected"):
            self.refused.append(why)

    node = Node()
    lci = Lci(cfg, "robot1", node, str(tmp_path))
    assert lci.shared_copy is not None and lci.model is None
    x = point(3, "Stop")["x"]
    first = lci.ask_policy(x)  # nothing heard: a query, which brings the current model (the empty one)
    assert node.asked[-1].model is True and first.version == 0 and lci.local == 0
    lci.ask_policy(x)
    assert len(node.asked) == 1 and lci.local == 1  # its copy is the service's: decided here
    m = trained(svc, 12)
    lci.take(Item("clock", keys.clock(), ClockTick(tick=1, time=1.0, episode=0)))
    lci.take(Item("teacher_done", keys.teacher_tick("sim"), TeacherTick(tick=0, teacher="sim", policies={"common": 1})))
    a = lci.ask_policy(x)  # behind the version the teacher's done names: asked, and the reply brings it
    assert len(node.asked) == 2 and node.asked[-1].model is True and a.version == m.version
    b = lci.ask_policy(x)
    assert len(node.asked) == 2 and b == a  # decided here, with the same answer the service gave
    m2 = trained(svc, 14)
    lci.take(Item("model", keys.policy_model("common"), wire(m2.wire)))  # the service's put after its fit
    assert lci.ask_policy(x).version == m2.version and len(node.asked) == 2
    lci.policy_alive(False)  # the service went: nothing heard of it holds
    assert lci.shared_copy.current() is None and not node.refused
