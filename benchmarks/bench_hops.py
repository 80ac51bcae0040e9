"""Cost of each hop of a lockstep tick, measured on this machine. Prints its figures; asserts nothing.

.venv/bin/python benchmarks/bench_hops.py            # hops only (~20 s)
.venv/bin/python benchmarks/bench_hops.py --run 3    # and a whole 3-robot training run
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from fleet.config import SHIPPED  # noqa: E402


def pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p / 100 * len(xs)))]


def bench_zenoh(n=2000):
    from fleet.bus.keys import Keys
    from fleet.bus.messages import Undo
    from fleet.bus.node import Node
    from fleet.bus.zconfig import ZenohSettings, free_port

    port = free_port()
    server = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"""
import sys, time; sys.path.insert(0, {str(ROOT)!r})
from fleet.bus.keys import Keys; from fleet.bus.node import Node; from fleet.bus.zconfig import ZenohSettings
from fleet.bus.messages import Ack, Undo
with Node(Keys("bench"), "lci", "echo", ZenohSettings(listen=["tcp/127.0.0.1:{port}"])) as node:
    node.queryable(node.keys.undo("echo"), "q")
    t_end = time.time() + 60
    while time.time() < t_end:
        item = node.inbox.get()
        node.reply(item, Ack(ok=True))
""",
        ]
    )
    try:
        with Node(Keys("bench"), "gui", "client", ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"])) as node:
            node.wait_alive("lci", {"echo"}, timeout=20)
            key = node.keys.undo("echo")
            for _ in range(100):
                node.get(key, Undo())
            ts = []
            for _ in range(n):
                t0 = time.perf_counter()
                node.get(key, Undo())
                ts.append(time.perf_counter() - t0)
        print(
            f"zenoh get round trip (validated JSON both ways, inbox hand-off): p50 {pct(ts, 50) * 1e6:.0f} us, "
            f"p99 {pct(ts, 99) * 1e6:.0f} us"
        )
    finally:
        server.terminate()
        server.wait()


def bench_policy():
    from policy_service.classifiers import CalibratedSVC
    from policy_service.policy import Params, fit

    rng = np.random.default_rng(0)
    actions = ("Forward", "Left", "Right", "Search", "Stop")
    P = Params(actions=actions, lows=(0,) * 10, highs=(1,) * 10, min_points=10)
    for n in (100, 300, 1000):
        X = rng.random((n, 10))
        y = np.array(actions)[np.argmax(X[:, :5], axis=1)]
        pts = {str(i): (list(x), a) for i, (x, a) in enumerate(zip(X, y))}
        t0 = time.perf_counter()
        m = fit(pts, 1, P, CalibratedSVC())
        t_fit = time.perf_counter() - t0
        q = X[:1]
        for _ in range(50):
            m.query(q)
        t0 = time.perf_counter()
        for _ in range(500):
            m.query(q)
        t_q = (time.perf_counter() - t0) / 500
        print(f"policy with {n:>4} points: fit + thresholds {t_fit * 1e3:.0f} ms, query {t_q * 1e6:.0f} us")


def bench_physics():
    from sim.beacon_world import BeaconWorld, WorldParams

    for n in (1, 7):
        w = BeaconWorld(WorldParams(), n, 0, 1, 0.5)
        w.reset(0)
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for i in range(200):
            w.step("Forward" if i % 3 else "Left")
        t_step = (time.perf_counter() - t0) / 200
        t0 = time.perf_counter()
        for _ in range(200):
            w.sense_private(rng)
        t_sense = (time.perf_counter() - t0) / 200
        print(
            f"physics, {n} bodies in the world: one 0.5 s tick ({w.substeps} substeps) {t_step * 1e6:.0f} us, "
            f"sensing {t_sense * 1e6:.0f} us"
        )
        w.close()


def bench_run(robots: int):
    from fleet.launch.launcher import overrides_from, run

    with tempfile.TemporaryDirectory() as d:
        s = run(str(SHIPPED / "beacon_homing.toml"), d, overrides_from(robots, "individual", 1))
    print(
        f"{robots}-robot run: learned={s['learned']}, {s['ticks']} ticks, {s['ticks_per_s']} ticks/s, "
        f"wall {s['wall_time_s']} s, {s['demonstrations_total']} demonstrations"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", type=int, default=0, help="also time a whole training run with this many robots")
    a = ap.parse_args()
    bench_physics()
    bench_policy()
    bench_zenoh()
    if a.run:
        bench_run(a.run)


if __name__ == "__main__":
    main()
