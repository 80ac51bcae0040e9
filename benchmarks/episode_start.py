"""Stale state at an episode's first tick (issue 25, item 2): how many of the states a robot senses, asks
about and is taught at an episode's first tick carry calculated features that are not that episode's.

Beacon homing. At an episode's first tick every robot stands at its start pose
(``sim.sensing.start_poses``), so the truth is known without the session: each robot's myBeaconID is
``my_beacon`` of its start pose, and each robot's calculated features (B<b>_nr, B<b>_full) are
``calculated`` of its teammates' true myBeaconID. A state whose calculated features (or its own
myBeaconID) differ from that is stale: it describes an episode that is over.

Two sources:

    # in-process sessions (fleet.inproc.training: the same session as `flexmlfd run`), every state seen
    .venv/bin/python benchmarks/episode_start.py --robots 3 --seeds 1,2
    # finished `flexmlfd run` folders (the real lockstep fleet): the demonstrations and corrections in
    # OUT/logs/*.mcap, against OUT/episodes.json
    .venv/bin/python benchmarks/episode_start.py --run runs/a --run runs/b

For each source it prints, over the first ticks of episodes 1, 2, ... (episode 0 has no earlier episode):
the states sensed (in-process only), the requests and the labels (demonstrations and corrections) given
there, how many of each disagree with the truth, and, for comparison, how many labels of the next three
ticks have any "full" flag set (robots start near the centre, so a set flag there is rare).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


class Truth:
    """Every robot's true passive-shared and calculated beacon features at an episode's first tick."""

    def __init__(self, cfg):
        from sim.beacon_world import WorldParams
        from sim.sensing import default_capacity

        self.cfg, self.ids = cfg, cfg.robot_ids
        self.p = WorldParams.from_dict(cfg.world)
        self.capacity = default_capacity(cfg.task, len(self.ids))
        self.at = self.p.at_beacon_m if self.p.at_beacon_m is not None else 0.35 + 0.25 * self.capacity

    def at_start(self, episode: int) -> dict[str, dict[str, float]]:
        from sim.sensing import calculated, my_beacon, start_poses

        starts = start_poses(len(self.ids), episode, self.cfg.fleet.seed)
        mine = [my_beacon(s, list(self.p.beacons), self.at) for s in starts]
        out = {}
        for i, rid in enumerate(self.ids):
            mates = [b for j, b in enumerate(mine) if j != i]
            out[rid] = {"myBeaconID": float(mine[i]), **calculated(mates, len(self.p.beacons), self.capacity)}
        return out

    @staticmethod
    def wrong(state: dict[str, float], truth: dict[str, float]) -> list[str]:
        """The features of ``state`` (flat) that differ from the truth."""
        return sorted(k for k, v in truth.items() if k in state and abs(float(state[k]) - v) > 1e-9)


def flagged(state: dict[str, float]) -> bool:
    return any(k.endswith("_full") and v >= 0.5 for k, v in state.items())


def flat(snap) -> dict[str, float]:
    return {**snap.private, **snap.shared, **snap.calculated}


def tally(labels, starts: dict[int, int], truth: Truth) -> dict:
    """Labels (tick, episode, flat state) at the first ticks of episodes >= 1, and flags at the next three."""
    out = {"labels_first": 0, "labels_first_stale": 0, "labels_first_flagged": 0, "labels_next3": 0}
    out["labels_next3_flagged"] = 0
    examples = []
    for tick, episode, state, what in labels:
        s = starts.get(episode)
        if s is None or episode == 0:
            continue
        if tick == s:
            out["labels_first"] += 1
            bad = Truth.wrong(state, truth.at_start(episode)[what])
            out["labels_first_stale"] += bool(bad)
            out["labels_first_flagged"] += flagged(state)
            if bad and len(examples) < 3:
                examples.append({"robot": what, "episode": episode, "tick": tick, "wrong": bad})
        elif s < tick <= s + 3:
            out["labels_next3"] += 1
            out["labels_next3_flagged"] += flagged(state)
    out["examples"] = examples
    return out


def inproc(config: str, robots: int, seed: int, policy: str) -> dict:
    """One in-process session: every state sensed at a first tick, every request and label there."""
    import fleet.inproc.training as it
    from fleet.config import load_config

    cfg = load_config(config, {"robots.count": robots, "fleet.seed": seed, "policy.mode": policy})
    truth = Truth(cfg)
    firsts: list[tuple[int, int, dict]] = []  # (tick, episode, {robot: features}) of every reset tick
    base = it.InProcessFleet

    class Watched(base):
        def tick(self, episode, reset, actions, now=None):
            view = super().tick(episode, reset, actions, now)
            if reset and episode > 0:
                firsts.append((episode, dict(view.features)))
            return view

    requests: list[tuple[int, int, dict, str]] = []

    def observe(tick, rid, step, model):
        if step.new_request is not None:
            r = step.new_request
            requests.append((r.tick, None, flat(r.state), rid))

    it.InProcessFleet = Watched
    try:
        s = it.Session(cfg, observe, keep=True)
        s.run()
    finally:
        it.InProcessFleet = base
    starts = {e["episode"]: e["start_tick"] for e in s.judge.episodes.list}
    starts[s.judge.episodes.episode] = s.judge.episodes.start_tick
    sensed = sum(len(f) for _, f in firsts)
    sensed_stale = sum(bool(Truth.wrong(v, truth.at_start(ep)[r])) for ep, f in firsts for r, v in f.items())
    ep_of = {t: e for e, t in starts.items()}
    req_first = [(t, ep_of[t], st, r) for t, _, st, r in requests if t in ep_of and ep_of[t] > 0]
    labels = [
        (rec.tick, rec.episode, flat(rec.state), rid)
        for rid, core in s.cores.items()
        for rec in core.records
        if rec.kind in ("demonstration", "correction") and rec.state is not None
    ]
    out = {
        "source": f"inproc n={robots} seed={seed} {policy}",
        "episodes": len(s.judge.episodes.list),
        "learned": s.judge.episodes.learned,
        "first_ticks_sensed": sensed,
        "first_ticks_sensed_stale": sensed_stale,
        "requests_first": len(req_first),
        "requests_first_stale": sum(bool(Truth.wrong(st, truth.at_start(e)[r])) for _, e, st, r in req_first),
    }
    out.update(tally(labels, starts, truth))
    return out


def from_run(run: Path) -> dict:
    """A finished `flexmlfd run` folder: its demonstration logs against its episodes."""
    from fleet.config import parse_config
    from lci.log import read_log

    logs = sorted((run / "logs").glob("*.mcap"))
    if not logs:
        raise SystemExit(f"{run}: no logs/*.mcap")
    first = read_log(logs[0])
    cfg = parse_config(json.loads(first.metadata["config"]["json"]), str(logs[0]))
    truth = Truth(cfg)
    eps = json.loads((run / "episodes.json").read_text())["episodes"]
    starts = {e["episode"]: e["start_tick"] for e in eps}
    starts[len(eps)] = eps[-1]["end_tick"] + 1 if eps else 0
    labels = []
    for path in logs:
        for _topic, rec, _t in read_log(path).records:
            if rec.kind in ("demonstration", "correction") and rec.state is not None:
                labels.append((rec.tick, rec.episode, flat(rec.state), rec.robot))
    out = {"source": str(run), "episodes": len(eps), "learned": any(e.get("learned") for e in eps)}
    out.update(tally(labels, starts, truth))
    return out


def show(r: dict) -> None:
    line = f"{r['source']}: {r['episodes']} episodes, learned {r['learned']}"
    if "first_ticks_sensed" in r:
        line += (
            f"; first ticks: states sensed {r['first_ticks_sensed']} (stale {r['first_ticks_sensed_stale']}), "
            f"requests {r['requests_first']} (stale {r['requests_first_stale']})"
        )
    line += (
        f"; labels at a first tick {r['labels_first']} (stale {r['labels_first_stale']}, a full flag set "
        f"{r['labels_first_flagged']}); labels at the next 3 ticks {r['labels_next3']} "
        f"(a full flag set {r['labels_next3_flagged']})"
    )
    print(line, flush=True)
    for ex in r["examples"]:
        print(f"    e.g. {json.dumps(ex)}", flush=True)


def main() -> None:
    from fleet.config import SHIPPED

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(SHIPPED / "beacon_homing.toml"))
    ap.add_argument("--robots", default="3", help="in-process: fleet sizes, comma-separated")
    ap.add_argument("--seeds", default="1,2", help="in-process: seeds, comma-separated")
    ap.add_argument("--policy", default="individual")
    ap.add_argument("--run", action="append", default=[], help="a finished `flexmlfd run` folder (repeatable)")
    ap.add_argument("--json", help="also write the rows here")
    a = ap.parse_args()
    rows = []
    if a.run:
        for d in a.run:
            rows.append(from_run(Path(d)))
            show(rows[-1])
    else:
        for n in map(int, a.robots.split(",")):
            for seed in map(int, a.seeds.split(",")):
                rows.append(inproc(a.config, n, seed, a.policy))
                show(rows[-1])
    keys = [k for k in rows[0] if isinstance(rows[0][k], int) and not isinstance(rows[0][k], bool)]
    print("total: " + ", ".join(f"{k} {sum(r[k] for r in rows)}" for k in keys if k != "episodes"))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
