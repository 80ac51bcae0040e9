"""One training session in one process (``fleet.inproc.training``): the same demonstrations, episodes
and simulated time as ``flexmlfd run`` for the same config and seed, several times faster, for
parameter studies. Prints one JSON line; with ``--why FROM_S``, also the requests made from FROM_S
simulated seconds on, by (teacher's best action, policy's answer, answer acceptable, state novel).

    .venv/bin/python benchmarks/inproc_train.py fleet/configs/beacon_homing.toml robots.count=7 \\
        policy.mode=individual fleet.seed=2 [clock.max_training_s=6000] [policy.params.gamma=5 ...] [--why 2000]
"""

import collections
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.bus.messages import flat
from fleet.config import load_config, parse_sets
from fleet.domains import load_domain
from fleet.inproc.training import train


def main() -> None:
    args = sys.argv[1:]
    why_from = None
    if "--why" in args:
        i = args.index("--why")
        why_from = float(args[i + 1])
        del args[i : i + 2]
    path, *sets = args
    cfg = load_config(path, parse_sets(sets))
    task = load_domain(cfg.fleet.task).rules()
    ctx = task.context(cfg)
    why = collections.Counter()

    def observe(tick, rid, step, model):
        if step.new_request is None or tick * cfg.clock.tick_s < why_from:
            return
        best, ok = task.oracle(flat(step.new_request.state), ctx)
        a = step.answer
        why[
            (best, a.action if a else None, bool(a and a.action in ok), bool(a and a.nn_distance > model.tau_dist))
        ] += 1

    r = train(cfg, observe=observe if why_from is not None else None)
    print(
        json.dumps(
            {
                "sets": sets,
                "learned": r.learned,
                "demonstrations": r.demonstrations_total,
                "corrections": sum(r.corrections.values()),
                "training_time_s": r.training_time_s,
                "episodes": r.episodes,
                "ticks": r.ticks,
                "wall_time_s": round(r.wall_time_s, 1),
                "fit_s": round(r.fit_s, 1),
                "demonstrations_per_robot": r.demonstrations,
            }
        ),
        flush=True,
    )
    if why_from is not None:
        print(f"requests from {why_from:g} s: {sum(why.values())}  (best, answer, acceptable, novel): count")
        for k, n in why.most_common(15):
            print(f"  {k}: {n}")


if __name__ == "__main__":
    main()
