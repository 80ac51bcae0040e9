"""One training session in one process (``fleet.inproc_training``): the same demonstrations, episodes
and simulated time as ``flexmlfd run`` for the same config and seed, several times faster, for
parameter studies. Prints one JSON line.

    .venv/bin/python benchmarks/inproc_train.py configs/beacon_homing.toml robots.count=7 policy.mode=individual \
        fleet.seed=2 [clock.max_training_s=6000] [policy.params.gamma=5 ...]
"""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.cli import parse_sets
from fleet.config import load_config
from fleet.inproc_training import train


def main() -> None:
    path, *sets = sys.argv[1:]
    r = train(load_config(path, parse_sets(sets)))
    print(json.dumps({"sets": sets, "learned": r.learned, "demonstrations": r.demonstrations_total,
                      "corrections": sum(r.corrections.values()), "training_time_s": r.training_time_s,
                      "episodes": r.episodes, "ticks": r.ticks, "wall_time_s": round(r.wall_time_s, 1),
                      "fit_s": round(r.fit_s, 1), "demonstrations_per_robot": r.demonstrations}), flush=True)


if __name__ == "__main__":
    main()
