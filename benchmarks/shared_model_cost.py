"""What the LCI's copy of a shared policy costs on the wire (``policy.shared_replica``, lci/shared_copy.py):
per fit, the model the policy service puts once and every LCI of the policy receives, against the
queries it saves. In one process, no Zenoh: the bytes, and the CPU of each step a message goes through
in our code (encode; the receiver's SHA-256 of the payload for its MAC check, decode and validation,
``from_wire``), not Zenoh's own per-message floor (~180 us per delivery on this machine,
benchmarks/rx_cost.py), which the figures name separately.

The policy: beacon homing's common policy (the shipped config's symmetries and classifier), fitted on
N states a 7-robot common session visited (``fleet.inproc.training``, seed 1), each labelled with the
task's rules (the simulated teacher's label): N = 140 is what the 100-robot common session of
docs/results/scalability-100 learned with, 1000 the size issue 28 asks about. Prints markdown.

    .venv/bin/python benchmarks/shared_model_cost.py [--sizes 140,1000] [--robots 100]
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from fleet_scale import load  # noqa: E402


def visited_states(cfg) -> list[list[float]]:
    """Every state the LCIs of an in-process session decided on, in order."""
    from fleet.inproc import training

    seen: list[list[float]] = []
    orig = training.Session.lci_tick

    def spy(self, rid, tick, now, episode, reset, values):
        seen.append([float(v) for v in values.values()])
        return orig(self, rid, tick, now, episode, reset, values)

    training.Session.lci_tick = spy
    keep, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)  # pybullet's connect prints to the C stdout
    try:
        training.train(cfg)
    finally:
        os.dup2(keep, 1)
        os.close(null)
        os.close(keep)
        training.Session.lci_tick = orig
    return seen


def best(f, n=5) -> float:
    """The fastest of n runs of f, in seconds (a warm core: the floor, not the fleet's tail)."""
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return min(out)


def row(cfg, pool: list, n: int, robots: int, task, ctx) -> str:
    """One size's line: the model of n labelled points, its bytes and what each step costs."""
    from fleet.bus.messages import PolicyModel, PolicyQuery, PolicyReply, TrainPoint, TrainRequest, decode, encode
    from policy_service.model import decide, from_wire, params_of
    from policy_service.node import PolicyService

    names = list(cfg.feature_names)
    params = params_of(cfg.for_policy("common"))
    chosen = pool[:: max(1, len(pool) // n)][:n]
    svc = PolicyService(cfg)
    pts = [TrainPoint(id=f"p{i}", x=x, label=task.oracle(dict(zip(names, x)), ctx)[0]) for i, x in enumerate(chosen)]
    svc.apply("common", TrainRequest(add=pts))
    ds = svc.datasets["common"]
    t0 = time.perf_counter()
    model = svc.refit("common", dict(ds.points), ds.version)
    t_fit = time.perf_counter() - t0
    svc.models["common"] = model
    wire = model.wire
    body = encode(wire)
    t_enc = best(lambda: encode(wire))
    t_hash = best(lambda: hashlib.sha256(body).digest())
    t_dec = best(lambda: decode(body, PolicyModel.encoding(), PolicyModel, "policy/common/model"))
    msg = decode(body, PolicyModel.encoding(), PolicyModel, "policy/common/model")
    t_from = best(lambda: from_wire(msg, params))
    copy = from_wire(msg, params)
    t_decide = best(lambda: decide(copy, params, [chosen[0]]), 50)
    qb = encode(PolicyQuery(states=[chosen[0]]))

    def one_query():
        qq = decode(qb, PolicyQuery.encoding(), PolicyQuery, "policy/common/query")
        rb = encode(svc.answer("common", qq))
        decode(rb, PolicyReply.encoding(), PolicyReply, "policy/common/query")

    t_query = best(one_query, 50)
    receive = t_hash + t_dec + t_from
    parts = f"{t_hash * 1e3:.2f} / {t_dec * 1e3:.2f} / {t_from * 1e3:.2f}"
    per_fit = t_enc + robots * receive
    sv = len(copy.replica.rbf.sv) if copy.replica is not None else 0
    return (
        f"| {len(chosen)} | {len(copy.X)} | {sv} | {t_fit * 1e3:.0f} ms | {len(body) / 1e3:.0f} kB | "
        f"{t_enc * 1e3:.2f} ms | {receive * 1e3:.2f} ms ({parts}) | "
        f"{per_fit * 1e3:.0f} ms CPU, {robots * len(body) / 1e6:.1f} MB delivered | {t_decide * 1e3:.2f} ms | "
        f"{t_query * 1e3:.2f} ms | {per_fit / t_query:.0f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="140,1000")
    ap.add_argument("--robots", type=int, default=100)
    a = ap.parse_args()
    from fleet.config import SHIPPED, load_config
    from fleet.domains import load_domain
    from fleet.launch.launcher import overrides_from

    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M UTC}, commit {rev.stdout.strip()}, load {load()}")
    print()
    cfg = load_config(str(SHIPPED / "beacon_homing.toml"), overrides_from(7, "common", 1))
    task = load_domain(cfg.fleet.task).rules()
    ctx = task.context(cfg)
    states, uniq = visited_states(cfg), {}
    for s in states:
        uniq.setdefault(tuple(s), s)
    pool = list(uniq.values())
    print(f"{len(states)} states visited, {len(pool)} distinct")
    print()
    print(
        "| labelled points | rows (with images) | support vectors | fit | model on the wire | encode (once per fit) | "
        f"receive, per LCI (hash / decode / from_wire) | per fit, {a.robots} LCIs | decide with the copy | "
        "a query, our code (both ends) | queries per fit that cost as much |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in [int(x) for x in a.sizes.split(",")]:
        print(row(cfg, pool, n, a.robots, task, ctx), flush=True)
    print()
    print(f"load at the end {load()}")


if __name__ == "__main__":
    main()
