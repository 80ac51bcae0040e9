"""Does Zenoh drop well-formed puts on loopback when a subscriber is slow? (issue 15: a 100-robot run
stalled at tick 1 for good, its simulated teacher never done with tick 0 although the clock had every
LCI's event of it.)

A burst like tick 0 of a big fleet: ``--publishers`` publishers in one process (a client of a router
in this process, as a fleet of 40+ processes is) each put ``--each`` messages of ``--size`` bytes at
once, to one subscriber in another process whose callback takes ``--work-ms`` per message (a loaded
teacher). Once with Zenoh's default congestion control (DROP: a put whose transmission queue stays
full for wait_before_drop, 1 ms, is dropped) and once with BLOCK (fleet/bus/node.py's choice).
Prints how many arrived. Asserts nothing.

    PYTHONPATH=. .venv/bin/python benchmarks/zenoh_drops.py
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.bus.zconfig import ZenohSettings, build_config  # noqa: E402

KEY = "drops/bench"


def config(mode: str, connect: list[str], listen: list[str]) -> zenoh.Config:
    """As every process of the fleet builds its config (fleet.bus.zconfig), with no $ZENOH_CONFIG."""
    return build_config(ZenohSettings(mode=mode, connect=connect, listen=listen or ["tcp/127.0.0.1:0"]))


def subscriber(endpoint: str, work_ms: float, expect: int, out: str) -> None:
    got = []

    def cb(sample):
        got.append(1)
        end = time.perf_counter() + work_ms / 1000
        while time.perf_counter() < end:  # busy, as a process on a loaded core
            pass

    with zenoh.open(config("client", [endpoint], [])) as s:
        sub = s.declare_subscriber(KEY, cb)
        open(out + ".ready", "w").close()
        deadline = time.monotonic() + 60
        last, quiet = 0, time.monotonic()
        while len(got) < expect and time.monotonic() < deadline:
            time.sleep(0.2)
            if len(got) != last:
                last, quiet = len(got), time.monotonic()
            elif time.monotonic() - quiet > 5:
                break  # nothing new for 5 s: the rest is not coming
        sub.undeclare()
    with open(out, "w") as f:
        f.write(str(len(got)))


def burst(cc, publishers: int, each: int, size: int, work_ms: float, port: int) -> int:
    endpoint = f"tcp/127.0.0.1:{port}"
    with zenoh.open(config("router", [], [endpoint])) as _router, zenoh.open(config("client", [endpoint], [])) as s:
        out = f"/tmp/zenoh_drops.{os.getpid()}.{port}"
        for p in (out, out + ".ready"):
            if os.path.exists(p):
                os.unlink(p)
        child = subprocess.Popen(
            [
                sys.executable,
                __file__,
                "--sub",
                endpoint,
                "--work-ms",
                str(work_ms),
                "--expect",
                str(publishers * each),
                "--out",
                out,
            ]
        )
        while not os.path.exists(out + ".ready"):
            time.sleep(0.05)
        time.sleep(1.0)  # the subscription reaches the router
        pubs = [s.declare_publisher(KEY, congestion_control=cc) for _ in range(publishers)]
        body = b"x" * size
        for _ in range(each):
            for p in pubs:
                p.put(body)
        child.wait()
        n = int(open(out).read())
        os.unlink(out)
        os.unlink(out + ".ready")
        return n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--publishers", type=int, default=100)
    ap.add_argument("--each", type=int, default=10)
    ap.add_argument("--size", type=int, default=1500)
    ap.add_argument("--work-ms", type=float, default=2.0)
    ap.add_argument("--sub")
    ap.add_argument("--expect", type=int)
    ap.add_argument("--out")
    a = ap.parse_args()
    if a.sub:
        subscriber(a.sub, a.work_ms, a.expect, a.out)
        return
    sent = a.publishers * a.each
    print(
        f"{a.publishers} publishers x {a.each} puts of {a.size} B to one subscriber taking {a.work_ms} ms each; "
        f"load {' '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )
    for i, cc in enumerate((zenoh.CongestionControl.DROP, zenoh.CongestionControl.BLOCK)):
        t0 = time.monotonic()
        got = burst(cc, a.publishers, a.each, a.size, a.work_ms, 17447 + i)
        print(f"  {str(cc):28s} arrived {got} of {sent} ({sent - got} lost) in {time.monotonic() - t0:.1f} s")


if __name__ == "__main__":
    main()
