"""Chaos: SIGKILL a random process of a training session every few seconds; does the session heal?

    .venv/bin/python benchmarks/chaos.py --kills 100 --every 2 --out runs/chaos

A 3-robot `flexmlfd run` (real processes, real Zenoh), and a thread that SIGKILLs one process of a
random role (robot, LCI, policy service, simulated teacher, clock, GUI, recorder) every ``--every`` seconds of
wall time until ``--kills`` kills or the session ends. For each kill it measures how long until the
fleet ticks again (a clock tick later than the last one before the kill, heard on Zenoh) and until the
killed process is up again (a new "up" line in its log) and until the fleet ticks on after that (the
clock two ticks further than when it was up: "back"). At the end: kills survived, acknowledged
commands, acknowledged commands missing from the robots' MCAP logs (lost; mode changes too), whether the summary's
counts equal the logs', whether it learned, and whether any process was left behind.

The session has to last for the kills: each kill waits for the fleet to be back (2-5 s) plus
``--every``, so 100 kills take 500 s or more of wall time, while the shipped config's session learns
within about a minute (3 clean episodes in a row). So during the kills the clock is not to end the
session by learning (``clock.clean_episodes`` = ``--clean-episodes``, a million by default) nor by its
simulated-time cap (``clock.max_training_s``: the shipped 4 h of simulated time go by in about 10
minutes of wall time, at ~25 ticks/s), and the
benchmark judges learning itself, by the clock's own rule: after the last kill it feeds what the clock
wrote (``events.jsonl``, ``clock.jsonl``) through the clock's episode judge
(``fleet.lockstep.episodes.Episodes``, as a restarted clock does) and, once ``--learned-after`` (3,
the shipped ``clean_episodes``) episodes in a row that started after the last kill were clean, it
has learned: the benchmark ends the session with SIGTERM, as ``timeout`` or ``docker stop`` would (the
session stops cleanly and writes its summary, ``"interrupted": "SIGTERM"``). Individual policies with 3
robots; the restart budget is raised (``supervision.max_restarts``) since random picks can hit one
process more than 5 times in a minute. Every role is a candidate: robot, LCI, policy service,
simulated teacher, clock, GUI (``gui.port = 0``) and the session recorder (``--record``: the
recording goes on in ``session.<n>.mcap`` after each kill; every part is checked to be readable and
the last one to be closed). Not part of the test suite
(tests/fleet/test_faults.py has the short version).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.bus.keys import Keys  # noqa: E402
from fleet.bus.node import Node  # noqa: E402
from fleet.config import SHIPPED, load_config  # noqa: E402
from fleet.launch.launcher import Interrupted, overrides_from, run  # noqa: E402
from fleet.launch.processes import Proc  # noqa: E402
from fleet.lockstep.clock_state import rebuild  # noqa: E402
from fleet.lockstep.episodes import Episodes  # noqa: E402
from fleet.logs.reader import read_mcap  # noqa: E402
from lci.log import read_log  # noqa: E402

UP = re.compile(r" up(?: \(|:| in )")
ROLES = ("robot", "lci", "policy", "teacher", "clock", "gui", "recorder")
RECORDING = re.compile(r"recorder \w+: recording ")
SERVING = re.compile(r"gui \w+ serving ")


def acks(out: Path) -> list[dict]:
    try:
        with open(out / "teacher-sim.jsonl") as f:
            return [json.loads(line) for line in f if line.endswith("\n")]
    except FileNotFoundError:
        return []


def lines(path: Path) -> list[dict]:
    """The complete JSON lines of a file another process is appending to (a last line in progress is left)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    out = []
    for line in data[: data.rfind(b"\n") + 1].decode("utf-8", "replace").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue
    return out


def clean_run_after(out: Path, cfg, tick: int) -> tuple[int, int]:
    """(clean episodes in a row at the end of the session so far, counting only episodes that started
    after ``tick``; the last tick judged): the clock's episode judge fed with what the clock wrote."""
    eps = Episodes(cfg.clock.tick_s, cfg.clock.max_episode_s, cfg.all_started_s, 1)
    rebuild(eps, lines(out / "events.jsonl"), lines(out / "clock.jsonl"), cfg.clock.tick_s)
    run_, last = 0, tick
    for rec in eps.list:
        if "clean" not in rec:  # its verdict comes with the next episode's first tick
            break
        run_ = run_ + 1 if rec["clean"] and rec["start_tick"] > tick else 0
        last = rec["end_tick"]
    return run_, last


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(SHIPPED / "beacon_homing.toml"))
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--policy", default="individual", choices=["individual", "common"])
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--kills", type=int, default=100)
    ap.add_argument("--every", type=float, default=2.0, help="wall seconds between kills")
    ap.add_argument("--chaos-seed", type=int, default=1, help="seeds the choice of victims")
    ap.add_argument("--max-restarts", type=int, default=30, help="supervision.max_restarts per 60 s")
    ap.add_argument(
        "--clean-episodes",
        type=int,
        default=1_000_000,
        help="clock.clean_episodes during the session (a million: the clock never ends it by learning)",
    )
    ap.add_argument(
        "--max-training-s",
        type=float,
        default=1e6,
        help="clock.max_training_s (simulated): the shipped 4 h cap ran out after 84 kills (~25 ticks/s)",
    )
    ap.add_argument(
        "--learned-after",
        type=int,
        default=3,
        help="learned: this many clean episodes in a row after the last kill (the shipped clean_episodes)",
    )
    ap.add_argument("--out", default="runs/chaos")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        ap.error(f"--out {out} is not empty")
    kills: list[dict] = []
    ended = threading.Event()
    cfg = load_config(args.config, overrides_from(args.robots, args.policy, args.seed))
    fleet = cfg.fleet.name
    judged: dict = {}  # the benchmark's verdict: learned after the kills, and when

    recorder: list = []

    def chaos(procs, settings):
        ticks = {"last": -1}
        candidates = [p for p in procs + recorder if p.role in ROLES]

        def listen() -> None:
            with Node(Keys(fleet), "gui", "chaos", settings) as node:
                node.subscribe(
                    node.keys.clock(),
                    "clock",
                    on_item=lambda item: ticks.__setitem__("last", max(ticks["last"], item.msg.tick)),
                )
                ended.wait()

        def loop() -> None:
            rng = random.Random(args.chaos_seed)
            while ticks["last"] < 1 and not ended.is_set():
                time.sleep(0.05)
            while len(kills) < args.kills and not ended.is_set():
                time.sleep(args.every)
                p = rng.choice(candidates)
                if p.popen.poll() is not None:
                    continue  # still being restarted from the last kill
                up_line = {"recorder": RECORDING, "gui": SERVING}.get(p.role, UP)
                ups = len(up_line.findall(p.log_path.read_text(errors="replace")))
                tick, t0 = ticks["last"], time.monotonic()
                os.kill(p.popen.pid, signal.SIGKILL)
                k = {
                    "process": f"{p.role} {p.ident}",
                    "tick": tick,
                    "ticking_s": None,
                    "up_s": None,
                    "load_1min": round(os.getloadavg()[0], 1),
                }  # the machine's load when it was killed
                kills.append(k)
                up_tick = None  # the last tick heard when the process was up again
                while not ended.is_set() and time.monotonic() - t0 < 60 and k["ticking_s"] is None:
                    if k["up_s"] is None and len(up_line.findall(p.log_path.read_text(errors="replace"))) > ups:
                        k["up_s"] = round(time.monotonic() - t0, 3)
                        up_tick = ticks["last"]
                    if up_tick is not None and ticks["last"] > up_tick + 1:
                        k["ticking_s"] = round(time.monotonic() - t0, 3)  # back, and the fleet ticks on
                    time.sleep(0.02)
                print(
                    f"kill {len(kills):3d}: {k['process']:<16} at tick {tick:6d}: up again in {k['up_s']} s, "
                    f"back and the fleet ticking on in {k['ticking_s']} s (load {k['load_1min']})",
                    flush=True,
                )
            after = ticks["last"]  # learning is judged on the episodes that start after this tick
            while not ended.is_set():
                time.sleep(0.5)
                run_, upto = clean_run_after(out, cfg, after)
                if run_ >= args.learned_after:
                    judged.update(
                        learned=True, after_tick=after, at_tick=upto, s_after_last_kill=round(time.monotonic() - t0, 1)
                    )
                    print(
                        f"learned: {run_} clean episodes in a row after the last kill (ticks {after}-{upto}); "
                        "ending the session with SIGTERM",
                        flush=True,
                    )
                    os.kill(os.getpid(), signal.SIGTERM)
                    return

        threading.Thread(target=listen, daemon=True).start()
        threading.Thread(target=loop, daemon=True).start()

    real_start = Proc.start

    def start(self, env):  # the launcher starts the recorder outside procs: keep a hand on it
        if self.role == "recorder" and not recorder:
            recorder.append(self)
        real_start(self, env)

    t0 = time.monotonic()
    interrupted = False
    Proc.start = start
    try:
        s = run(
            args.config,
            str(out),
            overrides_from(
                args.robots,
                args.policy,
                args.seed,
                extra={
                    "supervision.max_restarts": args.max_restarts,
                    "clock.clean_episodes": args.clean_episodes,
                    "clock.max_training_s": args.max_training_s,
                    "gui.port": 0,
                },
            ),
            on_started=chaos,
            gui=True,
            record=str(out / "session.mcap"),
        )
    except Interrupted as exc:
        s, interrupted = exc.summary, True
    finally:
        ended.set()
        Proc.start = real_start
    wall = time.monotonic() - t0
    ok = [a for a in acks(out) if a["ok"] and a["kind"] != "mode"]
    modes_ok = [a for a in acks(out) if a["ok"] and a["kind"] == "mode"]
    lost, modes_lost, agree = 0, 0, True
    for rid in (s or {}).get("demonstrations_per_robot", {}):
        got = read_log(out / "logs" / f"{rid}.mcap")
        recs = {r.seq: r for _, r, _ in got.records}
        lost += sum(
            1 for a in ok if a["robot"] == rid and (a["seq"] not in recs or recs[a["seq"]].action != a["action"])
        )
        switched = iter([m.mode for _, m, _ in got.modes])  # acknowledged mode changes: in the log, in order
        modes_lost += sum(1 for a in modes_ok if a["robot"] == rid and a["action"] not in switched)
        agree &= (
            sum(r.kind == "demonstration" for r in recs.values()) == s["demonstrations_per_robot"][rid]
            and sum(r.kind == "correction" for r in recs.values()) == s["corrections_per_robot"][rid]
        )
    back = [k["ticking_s"] for k in kills if k["ticking_s"] is not None]
    up = [k["up_s"] for k in kills if k["up_s"] is not None]
    left = []
    for d in Path("/proc").iterdir() if Path("/proc").is_dir() else []:
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if d.name.isdigit() and "fleet.cli" in cmd and str(out) in cmd:
            left.append(d.name)
    parts = sorted(out.glob("session*.mcap"), key=lambda f: int(f.stem.split(".")[1]) if "." in f.stem else 0)
    recorded = [read_mcap(f) for f in parts]
    cut = sum(1 for k in kills if k["process"].startswith("recorder"))
    loads = [k["load_1min"] for k in kills]
    ours = interrupted and judged.get("learned")  # the SIGTERM was the benchmark's, once it had learned
    report = {
        "kills": len(kills),
        "survived": bool(s) and (not interrupted or bool(ours)),
        "learned": bool(judged.get("learned") or (s and s["learned"])),
        "judged": judged,
        "summary": {"learned": s and s["learned"], "interrupted": s and s.get("interrupted")},
        "acknowledged": len(ok),
        "lost": lost,
        "mode_changes_acknowledged": len(modes_ok),
        "mode_changes_lost": modes_lost,
        "summary_agrees_with_logs": agree,
        "back_and_ticking_s": {
            "max": max(back, default=None),
            "mean": round(sum(back) / len(back), 3) if back else None,
            "over_5_s": sum(1 for b in back if b > 5),
        },
        "process_up_again_s": {"max": max(up, default=None), "mean": round(sum(up) / len(up), 3) if up else None},
        "left_behind": len(left),
        "wall_s": round(wall, 1),
        "load_1min_at_kills": {
            "min": min(loads, default=None),
            "mean": round(sum(loads) / len(loads), 1) if loads else None,
            "max": max(loads, default=None),
        },
        "cpus": os.cpu_count(),
        "kills_by_role": {r: sum(1 for k in kills if k["process"].split()[0] == r) for r in ROLES},
        "recording": {
            "parts": len(parts),
            "readable": sum(c.kind == "session" for c in recorded),
            "truncated": sum(bool(c.truncated) for c in recorded),
            "cut_by_a_kill": cut,
            "last_part_closed": bool(recorded) and not recorded[-1].truncated,
        },
        "demonstrations": s and s["demonstrations_total"],
        "episodes": s and s["episodes"],
    }
    (out / "chaos.json").write_text(json.dumps({"report": report, "kills": kills}, indent=1))
    print(json.dumps(report, indent=1))
    return (
        0
        if (
            report["survived"]
            and report["learned"]
            and not lost
            and not modes_lost
            and agree
            and not left
            and report["recording"]["last_part_closed"]
        )
        else 1
    )


if __name__ == "__main__":
    sys.exit(main())
