"""Issue 14's open option, measured: the in-process trainer as the same role code over an in-memory bus.

Every role's ``main`` runs unchanged as a thread of this one process (the policy service, one robot and
one LCI per robot, the simulated teacher; the clock on the main thread), and every ``Node`` uses one
shared Zenoh session with no endpoints, so Zenoh routes the puts, queries and liveliness tokens between
them in memory: no socket, but every message still encoded, signed, decoded and validated, every role's
shell and wait loop as in `flexmlfd run`. Three things differ from a process per role, and are patched
here, not in the product: ``Node.close`` leaves the shared session open, ``stop_on_signals`` installs no
handler (only the main thread may), and ``remote_only`` subscriptions (a robot's own passive-shared
values and handovers) are told apart by the publishing ``Node`` instead of by Zenoh's locality.

Prints, for one beacon-homing session: its wall time this way and with the in-process trainer
(``fleet.inproc.training``, the LCIs', teacher's and clock's cores wired with plain calls), and whether
both give every LCI event of every tick alike. Asserts nothing.

    .venv/bin/python benchmarks/roles_in_threads.py [--robots 7] [--seed 1] [--span S]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402
from fleet_scale import load  # noqa: E402

from fleet.bus import node as nodemod  # noqa: E402


def share_one_session() -> zenoh.Session:
    """One Zenoh session with no endpoints (and no scouting) for every Node of this process."""
    conf = zenoh.Config()
    for key, value in (
        ("mode", '"peer"'),
        ("listen/endpoints", "[]"),
        ("connect/endpoints", "[]"),
        ("scouting/multicast/enabled", "false"),
    ):
        conf.insert_json5(key, value)
    shared = zenoh.open(conf)
    nodemod.open_session = lambda _conf: shared
    close, publish, subscribe = nodemod.Node.close, nodemod.Node.publish, nodemod.Node.subscribe

    class Kept:  # what Node.close closes: everything but the shared session itself
        def __init__(self, s):
            self.s = s

        def close(self):
            pass

        def __getattr__(self, name):
            return getattr(self.s, name)

    def keep_open(self):
        self.session = Kept(self.session)
        close(self)

    publishing = threading.local()  # Zenoh runs a local subscriber's callback on the putting thread

    def publish_as(self, key, msg):
        publishing.node = self
        try:
            publish(self, key, msg)
        finally:
            publishing.node = None

    def subscribe_remote(self, key, tag, on_item=None, remote_only=False):
        if not remote_only:
            return subscribe(self, key, tag, on_item)
        sink = on_item or self.inbox.put
        return subscribe(self, key, tag, lambda item: None if getattr(publishing, "node", None) is self else sink(item))

    nodemod.Node.close = keep_open
    nodemod.Node.publish = publish_as
    nodemod.Node.subscribe = subscribe_remote
    nodemod.Node.stop_on_signals = lambda self, dump_after_s=0.0: self._stop
    return shared


def in_threads(cfg, out: str) -> float:
    from fleet.bus.zconfig import ZenohSettings
    from fleet.lockstep.clock import main as clock_main
    from fleet.teacher.process import main as teacher_main
    from lci.node import main as lci_main
    from policy_service.node import main as policy_main
    from sim.robot_node import main as robot_main

    s = ZenohSettings()
    roles = [(policy_main, (cfg, s))]
    for rid in cfg.robot_ids:
        roles += [(robot_main, (cfg, rid, s)), (lci_main, (cfg, rid, s, out))]
    roles.append((teacher_main, (cfg, "sim", s, out)))
    t0 = time.monotonic()
    threads = [threading.Thread(target=f, args=a, daemon=True) for f, a in roles]
    for t in threads:
        t.start()
    clock_main(cfg, s, out)
    wall = time.monotonic() - t0
    for t in threads:
        t.join(timeout=30)
    return wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=7)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--span", type=float, default=None, help="clock.max_training_s (default: to learned)")
    a = ap.parse_args()
    from fleet.config import SHIPPED, load_config
    from fleet.inproc.training import Session
    from fleet.launch.launcher import overrides_from
    from fleet.launch.summary import read_records

    logging.basicConfig(level=logging.WARNING)
    extra = {"clock.max_training_s": a.span} if a.span else None
    cfg = load_config(str(SHIPPED / "beacon_homing.toml"), overrides_from(a.robots, "individual", a.seed, extra=extra))
    share_one_session()
    keep, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    with tempfile.TemporaryDirectory(prefix="roles-in-threads-") as out:
        os.dup2(null, 1)  # pybullet's connect prints to the C stdout
        try:
            wall = in_threads(cfg, out)
            t0 = time.monotonic()
            inproc = Session(cfg, keep=True)
            ticks = inproc.run()
            wall_inproc = time.monotonic() - t0
        finally:
            os.dup2(keep, 1)
        episodes = json.loads((Path(out) / "episodes.json").read_text())
        same = inproc.records == read_records(Path(out)) and episodes["ticks"] == ticks
    print(
        json.dumps(
            {
                "robots": a.robots,
                "seed": a.seed,
                "ticks": ticks,
                "learned": episodes["learned"],
                "roles_in_threads_wall_s": round(wall, 1),
                "inproc_trainer_wall_s": round(wall_inproc, 1),
                "slower": round(wall / wall_inproc, 1),
                "every_event_alike": same,
                "load": load(),
            }
        )
    )


if __name__ == "__main__":
    main()
