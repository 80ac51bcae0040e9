"""How long episodes take when every robot acts by the task's own rules (no learning, no teacher): the
world's dynamics alone. Each robot keeps its own PyBullet world (``fleet.inproc.InProcessFleet``, the
robot process's timing). A long tail here is time a learning fleet loses too, whatever it learns.

    .venv/bin/python benchmarks/oracle_episodes.py configs/beacon_homing.toml 30 robots.count=7 [KEY=VALUE ...]
"""
import collections
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.cli import parse_sets
from fleet.config import load_config
from fleet.inproc import InProcessFleet
from fleet.tasks import get_task


def main() -> None:
    path, n_eps, *sets = sys.argv[1:]
    cfg = load_config(path, parse_sets(sets))
    task = get_task(cfg.fleet.task)
    ctx = task.context(cfg)
    ids = cfg.robot_ids
    ctxs = {r: (task.for_robot(ctx, r) if hasattr(task, "for_robot") else ctx) for r in ids}
    max_ticks = int(round(cfg.clock.max_episode_s / cfg.clock.tick_s))
    durations, actions_taken = [], collections.Counter()
    with InProcessFleet(cfg) as fleet:
        for ep in range(int(n_eps)):
            actions: list = [None] * len(ids)
            view = fleet.tick(ep, True, actions)
            for t in range(max_ticks):
                states = {}
                for i, r in enumerate(ids):
                    f = view.features[r]
                    actions[i] = task.oracle(f, ctxs[r])[0]
                    actions_taken[actions[i]] += 1
                    states[r] = {**f, "action": actions[i], "world": view.facts.get(r, {})}
                if task.episode_done(states, ctx):
                    break
                view = fleet.tick(ep, False, actions)
            durations.append((t + 1) * cfg.clock.tick_s)
    d = sorted(durations)
    print(f"{len(d)} episodes, {len(ids)} robots: mean {sum(d) / len(d):.1f} s, median {d[len(d) // 2]:.1f} s, "
          f"max {d[-1]:.1f} s, over 60 s: {sum(x > 60 for x in d)}, timed out: {sum(x >= cfg.clock.max_episode_s for x in d)}")
    print("durations (s):", durations)
    print("actions:", dict(actions_taken))


if __name__ == "__main__":
    main()
