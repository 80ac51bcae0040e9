"""What issue 26's signing costs a whole session: the 7-robot individual session of `make bench`
(beacon homing, seed 1, to learned) run alternately from two source trees, the issue-17 scheme (one
HMAC under the shared session token) and the issue-26 one (per-role keys, a header and a MAC vector,
freshness and owner checks), rounds interleaved so that the machine's load hits both alike. Prints
markdown: each run's wall and clock time, and the medians' ratio.

    .venv/bin/python benchmarks/trust_overhead.py [--rounds 3] [--robots 7] [--base COMMIT] [--head COMMIT]
    .venv/bin/python benchmarks/trust_overhead.py --unsigned [--head COMMIT]

The trees are exported from git (``git archive``): ``--base`` (default: the commit before issue 26's
first) with ``--head`` for every file issue 26 did not touch, and ``--head`` itself. That mix runs only
on heads up to 8aa3b1b (later commits need the newer files elsewhere). ``--unsigned`` instead runs
``--head`` against itself with every member keyless (nothing signed or checked): the whole cost of the
trust layer, an upper bound of issue 26's cost over issue 17's (which signed one HMAC per message).
Nothing of the working tree is used, so edits under way elsewhere do not count.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the files issue 26 changed that a session runs (its tests and tools aside)
TOUCHED = (
    "fleet/bus/trust.py",
    "fleet/bus/node.py",
    "fleet/bus/messages.py",
    "fleet/launch/launcher.py",
    "fleet/launch/processes.py",
    "policy_service/node.py",
    "lci/node.py",
)
SESSION = """
import json, sys
from fleet.config import SHIPPED
from fleet.launch.launcher import overrides_from, run
s = run(str(SHIPPED / "beacon_homing.toml"), sys.argv[1], overrides_from(int(sys.argv[2]), "individual", 1,
        extra={"clock.max_training_s": 14400.0}))
print(json.dumps(s))
"""


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=True).stdout


def export(tree: Path, head: str, base: str | None) -> None:
    tree.mkdir(parents=True)
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", head], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=tar, check=True)
    if base:
        for path in TOUCHED:
            (tree / path).write_text(git("show", f"{base}:{path}"))


UNSIGNED = "    return None  # trust_overhead.py --unsigned: no member has keys, nothing is signed or checked\n"


def unsign(tree: Path) -> None:
    """Make every member of ``tree`` keyless (``keyring_from_env`` returns None): the trust layer off."""
    path = tree / "fleet/bus/trust.py"
    text = path.read_text()
    head = text.index("def keyring_from_env(")
    doc_end = text.index('"""', text.index('"""', head) + 3) + 4  # past the docstring's closing line
    path.write_text(text[:doc_end] + UNSIGNED + text[doc_end:])


def session(tree: Path, out: Path, robots: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("FLEXMLFD_SESSION_TOKEN", None)
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    log = out.with_suffix(".stdout")
    with open(log, "w") as f:
        p = subprocess.Popen(
            [sys.executable, "-c", SESSION, str(out), str(robots)],
            cwd=tree,
            env=env,
            stdout=f,
            stderr=subprocess.STDOUT,
        )
        # the CPU of the launcher and every process it started and waited for (the whole fleet)
        _pid, status, usage = os.wait4(p.pid, 0)
    if status != 0:
        raise RuntimeError(log.read_text()[-2000:])
    s = json.loads(log.read_text().strip().splitlines()[-1])
    s["load"], s["elapsed"], s["cpu_s"] = load, time.monotonic() - t0, usage.ru_utime + usage.ru_stime
    return s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--robots", type=int, default=7)
    ap.add_argument("--base", default=None, help="the commit of the issue-17 scheme (default: before issue 26)")
    ap.add_argument("--head", default="HEAD", help="the commit of the issue-26 scheme (default HEAD)")
    ap.add_argument(
        "--newer", action="append", default=[], metavar="PATH=COMMIT", help="in both trees, PATH as of COMMIT"
    )
    ap.add_argument(
        "--unsigned",
        action="store_true",
        help="against --head with the trust layer off (every member keyless) instead of the issue-17 files: "
        "the whole cost of signing and checking, on one tree (the mixed trees run only up to 8aa3b1b)",
    )
    a = ap.parse_args()
    head = git("rev-parse", "--short", a.head).strip()
    work = Path(tempfile.mkdtemp(prefix="trust_overhead-"))
    if a.unsigned:
        base = f"{head} unsigned"
        trees = {"unsigned (no keys)": work / "old", "issue 26 (per-role keys)": work / "new"}
        export(trees["unsigned (no keys)"], head, None)
        unsign(trees["unsigned (no keys)"])
    else:
        first = git("log", "--reverse", "--format=%h", "--grep", "issue 26", a.head).split()[0]
        base = a.base or git("rev-parse", "--short", f"{first}^").strip()
        trees = {"issue 17 (shared token)": work / "old", "issue 26 (per-role keys)": work / "new"}
        export(trees["issue 17 (shared token)"], head, base)
    export(trees["issue 26 (per-role keys)"], head, None)
    for spec in a.newer:  # e.g. a later fleet/bus/trust.py on a head whose other files are known to run
        path, _, commit = spec.partition("=")
        (trees["issue 26 (per-role keys)"] / path).write_text(git("show", f"{commit}:{path}"))
    newer = f", {', '.join(a.newer)}" if a.newer else ""
    print(f"# trust overhead: {a.robots} robots, individual, seed 1, to learned; head {head}{newer}, base {base}\n")
    print("| round | scheme | wall | clock | CPU, all processes | ticks | demonstrations | load at start |")
    print("|---|---|---|---|---|---|---|---|")
    got: dict[str, list[dict]] = {k: [] for k in trees}
    for i in range(a.rounds):
        order = list(trees) if i % 2 == 0 else list(reversed(trees))
        for name in order:
            s = session(trees[name], work / f"out-{name[:8].replace(' ', '')}-{i}", a.robots)
            got[name].append(s)
            print(
                f"| {i + 1} | {name} | {s['wall_time_s']:.1f} s | {s['clock_wall_time_s']:.1f} s | "
                f"{s['cpu_s']:.1f} s | {s['ticks']} | "
                f"{s['demonstrations_total']} | {s['load']:.1f} |",
                flush=True,
            )
    old, new = (got[k] for k in trees)
    same = all(
        (o["ticks"], o["demonstrations_per_robot"]) == (n["ticks"], n["demonstrations_per_robot"])
        for o, n in zip(old, new)
    )
    for what in ("wall_time_s", "clock_wall_time_s", "cpu_s"):
        mo, mn = (statistics.median(s[what] for s in runs) for runs in (old, new))
        print(f"\n- median {what}: {list(trees)[0]} {mo:.1f} s, issue 26 {mn:.1f} s: ratio **{mn / mo:.3f}**")
    for what in ("wall_time_s", "cpu_s"):  # each round's pair ran back to back: its ratio sees one load
        pairs = sorted(n[what] / o[what] for o, n in zip(old, new))
        print(
            f"- {what}, each round's ratio: {', '.join(f'{r:.3f}' for r in pairs)}; "
            f"median **{statistics.median(pairs):.3f}**"
        )
    print(f"- the same session (ticks, demonstrations per robot) both ways: {same}")


if __name__ == "__main__":
    main()
