"""What one received message costs the receiving process, in CPU, by thread (issue 15: the distributed
fleet is bound by its per-message work). A child process puts N messages, one every GAP seconds (as a
lockstep tick spaces them: each arrives alone and wakes the receiver), and this process receives them:

- ``zenoh``: a bare Zenoh subscriber with an empty Python callback (Zenoh's own floor per message);
- ``node``: ``fleet.bus.node.Node.subscribe`` as every role receives, with a main thread taking the
  inbox: the callback checks the signature, decodes and validates the message and enqueues it.

Prints CPU microseconds per message for each thread of the receiver (Zenoh's ``rx``, ``acc`` and the
main thread), from /proc/<pid>/task/*/stat. Asserts nothing; prints the load.

    .venv/bin/python benchmarks/rx_cost.py [--n 3000] [--gap 0.001]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402
from fleet_scale import load  # noqa: E402

from fleet.bus.keys import Keys  # noqa: E402
from fleet.bus.messages import FeatureValues  # noqa: E402
from fleet.bus.node import Node  # noqa: E402
from fleet.bus.zconfig import ZenohSettings, build_config  # noqa: E402

HZ = os.sysconf("SC_CLK_TCK")
KEYS = Keys("bench")
KEY = KEYS.state("robot1", "private")


def thread_cpu() -> dict[str, float]:
    out: dict[str, float] = {}
    for t in Path(f"/proc/{os.getpid()}/task").iterdir():
        st = (t / "stat").read_text()
        comm = st[st.index("(") + 1 : st.rindex(")")]
        name = "main" if t.name == str(os.getpid()) else comm.split("-")[0]
        fields = st.rsplit(")", 1)[1].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / HZ
    return out


def message(i: int) -> FeatureValues:
    return FeatureValues(tick=i, time=float(i), values={f"B{j}_{c}": 1234.5 for j in range(1, 4) for c in "da"})


def publish(n: int, gap: float, endpoint: str) -> None:
    with Node(KEYS, "robot", "publisher", ZenohSettings(connect=[endpoint], listen=[])) as node:
        time.sleep(1.0)
        for i in range(n):
            node.publish(KEY, message(i))
            time.sleep(gap)
        time.sleep(0.5)


def receive(how: str, n: int, gap: float) -> dict[str, int]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    settings = ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"])
    got = [0]
    if how == "zenoh":
        session = zenoh.open(build_config(settings))
        sub = session.declare_subscriber(str(KEY), zenoh.handlers.Callback(lambda _s: got.__setitem__(0, got[0] + 1)))
        node = None
    else:
        node = Node(KEYS, "lci", "receiver", settings)
        node.subscribe(KEY, "m")
    child = subprocess.Popen(
        [sys.executable, __file__, "--publish", f"tcp/127.0.0.1:{port}", "--n", str(n), "--gap", str(gap)]
    )
    time.sleep(0.8)
    before = thread_cpu()
    deadline = time.monotonic() + 10 + n * gap * 3
    while got[0] < n and time.monotonic() < deadline:
        if node is None:
            time.sleep(0.01)
        else:
            try:
                node.inbox.get(timeout=1.0)
                got[0] += 1
            except Exception:  # noqa: BLE001 - queue.Empty: the publisher is late or gone
                if child.poll() is not None:
                    break
    after = thread_cpu()
    child.wait()
    if node is None:
        sub.undeclare()
        session.close()
    else:
        node.close()
    per = {k: round(1e6 * (after[k] - before.get(k, 0.0)) / max(got[0], 1)) for k in after}
    return {"received": got[0], **{k: v for k, v in per.items() if v > 0}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--gap", type=float, default=0.001, help="seconds between two puts")
    ap.add_argument("--publish", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.publish:
        publish(a.n, a.gap, a.publish)
        return
    print(f"{a.n} messages, one every {a.gap * 1e3:.1f} ms; load {load()}")
    print()
    print("| receiver | received | CPU per message, by thread (us) |")
    print("|---|---|---|")
    for how in ("zenoh", "node"):
        r = receive(how, a.n, a.gap)
        got = r.pop("received")
        what = "bare Zenoh subscriber, empty callback" if how == "zenoh" else "`Node.subscribe` + main thread"
        print(f"| {what} | {got} | {', '.join(f'{k} {v}' for k, v in sorted(r.items()))} |", flush=True)


if __name__ == "__main__":
    main()
