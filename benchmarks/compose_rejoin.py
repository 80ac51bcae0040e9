"""How fast a crashed robot container is back in the lockstep, on a real Docker engine (issue 27).

    .venv/bin/python benchmarks/compose_rejoin.py --robots 3 --kill robot2,robot3 --rounds 2

Brings up the engine (``../shared/tools/docker-sandbox up``, stopped again at the end only if this
started it), builds ``flexmlfd:latest`` from the checkout (``--no-build``: use the one there is), and
runs the generated compose fleet (``flexmlfd credentials`` + ``flexmlfd compose``, simulated teacher).
Each round, once the clock has decided ``--after`` more ticks, it SIGKILLs the ``--kill`` robots'
processes from the host at once (as a crash would; Docker's restart policy starts them again) and
times, from the kill, per robot: its container started again, its "up" log line, its "rejoined at
tick T" line, and when the clock decided tick T + 1 (the fleet ticking again with it: "back"); and
the longest time in the round with no tick decided. The clock's decisions are read from the runs
volume on the host (``clock.jsonl``), polled every 50 ms. At the end: whether the session learned.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.docker_engine import Engine, Project, build, image_size_mb  # noqa: E402

REJOINED = re.compile(r"robot (\S+) rejoined at tick (\d+)")


def ticks(out: Path) -> int:
    try:
        with open(out / "clock.jsonl", "rb") as f:
            return sum(1 for _ in f)
    except OSError:
        return 0


def generate(folder: Path, robots: int, seed: int) -> None:
    flex = [sys.executable, "-m", "fleet.cli"]
    common = ["beacon_homing", "--robots", str(robots), "--seed", str(seed)]
    subprocess.run([*flex, "credentials", *common, "--out", "secrets"], cwd=folder, check=True, capture_output=True)
    with open(folder / "docker-compose.yml", "w") as f:
        subprocess.run([*flex, "compose", *common], cwd=folder, check=True, stdout=f)


def one_round(p: Project, out: Path, kill: list[str], after: int, timeout: float) -> dict | None:
    start = ticks(out)
    deadline = time.monotonic() + timeout
    while ticks(out) < start + after:
        if time.monotonic() > deadline or "exited" in p.states()["clock"]:
            return None
        time.sleep(0.1)
    at_kill = ticks(out)
    t_kill = {r: p.crash(r) for r in kill}
    t0 = min(t_kill.values())
    progress = [(t0, at_kill)]
    rejoined: dict[str, tuple[float, int]] = {}
    back: dict[str, float] = {}
    while len(back) < len(kill) and time.time() - t0 < timeout:
        n = ticks(out)
        if n != progress[-1][1]:
            progress.append((time.time(), n))
        for r in kill:
            if r not in rejoined:
                for t, line in p.logs(r):
                    m = REJOINED.search(line)
                    if m and t > t_kill[r]:
                        rejoined[r] = (t, int(m.group(2)))
                        break
            elif r not in back and n >= rejoined[r][1] + 2:  # clock.jsonl has tick T + 1 decided
                back[r] = time.time()
        time.sleep(0.05)
    progress.append((time.time(), ticks(out)))
    ev = p.events(t0 - 1)
    res = {}
    for r in kill:
        starts = [t for t, s, a in ev if s == r and a == "start" and t > t_kill[r]]
        ups = [t for t, line in p.logs(r) if t > t_kill[r] and re.search(rf"robot {r} up \(", line)]
        res[r] = {
            "container_started_s": round(starts[0] - t_kill[r], 2) if starts else None,
            "up_s": round(ups[0] - t_kill[r], 2) if ups else None,
            "rejoined_s": round(rejoined[r][0] - t_kill[r], 2) if r in rejoined else None,
            "back_s": round(back[r] - t_kill[r], 2) if r in back else None,
        }
    gaps = [b[0] - a[0] for a, b in zip(progress, progress[1:])]
    res["longest_stall_s"] = round(max(gaps), 2) if gaps else None
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--kill", default="robot2,robot3", help="robots crashed at once, comma-separated")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--after", type=int, default=40, help="ticks decided before each round's kill")
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--keep", action="store_true", help="leave the project up (its folder is printed)")
    a = ap.parse_args()
    eng = Engine()
    why = eng.up()
    if why:
        print(f"no engine: {why}", file=sys.stderr)
        return 1
    try:
        if not a.no_build:
            print(f"build: {build():.1f} s, image {image_size_mb():.0f} MB", flush=True)
        folder = Path(tempfile.mkdtemp(prefix="compose-rejoin-"))
        generate(folder, a.robots, a.seed)
        p = Project(folder, f"rejoin{a.robots}")
        p.down()
        p.watch()
        t_up = time.time()
        p.compose("up", "-d", "--no-build")
        out = p.volume() / "compose"
        kill = [r.strip() for r in a.kill.split(",") if r.strip()]
        for i in range(a.rounds):
            res = one_round(p, out, kill, a.after, timeout=300)
            if res is None:
                print(f"round {i + 1}: the session ended (or stalled) before the kill")
                break
            print(f"round {i + 1}: kill {', '.join(kill)} at once: {res}", flush=True)
        print("healthy after start (s):", {s: round(v, 1) for s, v in sorted(p.healthy_after(t_up - 1).items())})
        p.compose("wait", "clock", timeout=900, check=False)
        summary = (out / "summary.json").read_text() if (out / "summary.json").exists() else ""
        learned = '"learned": true' in summary
        print(f"session: learned={learned}, {ticks(out)} ticks, {time.time() - t_up:.0f} s from up")
        if not a.keep:
            p.down()
        else:
            print(f"project {p.name} left up in {folder}")
        return 0 if learned else 1
    finally:
        eng.down()


if __name__ == "__main__":
    sys.exit(main())
