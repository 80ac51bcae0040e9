"""A member whose numbers someone else holding its keys used first (issue 26): its next query is refused
as a replay, and its node sends it again numbered past the taken ones, so nothing of its own is lost.
Real Zenoh sessions on loopback."""

import itertools
import logging
import queue
import threading
import time

import zenoh

from fleet.bus.keys import Keys
from fleet.bus.messages import TrainPoint, TrainReply, TrainRequest, encode
from fleet.bus.node import Node
from fleet.bus.trust import KEYS_ENV, Keyring, Signer, session_roster
from fleet.bus.zconfig import ZenohSettings, free_port

ROSTER = session_roster(["robot1"])
POLICIES = {"robot1": "robot1"}


def ring(who: str) -> Keyring:
    return Keyring.derive("taken-numbers-test", ROSTER, who, POLICIES)


def request(n: int) -> TrainRequest:
    return TrainRequest(add=[TrainPoint(id=f"p{n}", x=[0.0], label="Forward")], source="robot1", extends=n - 1)


def test_a_query_whose_number_another_holder_of_its_keys_took_is_sent_again_past_it(monkeypatch, caplog):
    keys, port = Keys("taken"), free_port()
    monkeypatch.setenv(KEYS_ENV, ring("policy/service").to_json())
    service = Node(keys, "policy", "service", ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"]))
    monkeypatch.setenv(KEYS_ENV, ring("lci/robot1").to_json())
    lci = Node(keys, "lci", "robot1", ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"]))
    taken: list[int] = []
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            try:
                item = service.inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            taken.append(item.auth.seq)
            service.reply(item, TrainReply(ok=True, points=len(taken), version=len(taken)))

    try:
        service.queryable(keys.policy_train("robot1"), "train")
        server = threading.Thread(target=serve, daemon=True)
        server.start()
        k = keys.policy_train("robot1")
        deadline = time.monotonic() + 30  # until the two sessions have linked and the queryable is known
        first = lci.get(k, request(1), timeout=2)
        while not first and time.monotonic() < deadline:
            first = lci.get(k, request(1), timeout=2)
        assert [m.ok for _, m in first] == [True]
        # an insider with lci/robot1's keys, in its incarnation, sends the next two numbers first
        insider = Signer(ring("lci/robot1"))
        insider.incarnation = lci.signer.incarnation
        mine = next(lci.signer._seq)  # the number lci/robot1 would use next: the insider's first
        insider._seq = iter([mine, mine + 1])
        for n in (2, 3):
            body = encode(request(n))
            att, _ = insider.query(k, body)
            enc = zenoh.Encoding(TrainRequest.encoding())
            list(lci.session.get(k, payload=body, encoding=enc, attachment=att, timeout=5))
        lci.signer._seq = itertools.count(mine)  # lci/robot1 numbers on as if it had not seen the insider
        with caplog.at_level(logging.WARNING):
            got = lci.get(k, request(4), timeout=5)
        assert [m.ok for _, m in got] == [True], got  # refused once as a replay, then taken
        assert taken[-3:] == [mine, mine + 1, mine + 2], taken  # sent again numbered past the insider's
        assert "the query was refused" in caplog.text and f"number {mine}, latest {mine + 1}" in caplog.text
    finally:
        stop.set()
        lci.close()
        service.close()
