"""How long episodes take when every robot acts by the task's own rules (no learning, no teacher): the
world's dynamics alone. Each robot keeps its own PyBullet world (``fleet.inproc.worlds.InProcessFleet``, the
robot process's timing). A long tail here is time a learning fleet loses too, whatever it learns.

    .venv/bin/python benchmarks/oracle_episodes.py fleet/configs/beacon_homing.toml 30 robots.count=7 [KEY=VALUE ...]
"""

import collections
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.config import load_config, parse_sets
from fleet.inproc.worlds import InProcessFleet, run_rules


def main() -> None:
    path, n_eps, *sets = sys.argv[1:]
    cfg = load_config(path, parse_sets(sets))
    cap = cfg.clock.max_episode_s
    durations, actions_taken = [], collections.Counter()
    with InProcessFleet(cfg) as fleet:
        for ep in range(int(n_eps)):
            ticks, seen = run_rules(fleet, ep)
            durations.append(cap if ticks is None else ticks * cfg.clock.tick_s)
            actions_taken.update(best for _, _, best, _, _ in seen)
    d = sorted(durations)
    print(
        f"{len(d)} episodes, {len(cfg.robot_ids)} robots: mean {sum(d) / len(d):.1f} s, median {d[len(d) // 2]:.1f} s, "
        f"max {d[-1]:.1f} s, over 60 s: {sum(x > 60 for x in d)}, timed out: {sum(x >= cap for x in d)}"
    )
    print("durations (s):", durations)
    print("actions:", dict(actions_taken))


if __name__ == "__main__":
    main()
