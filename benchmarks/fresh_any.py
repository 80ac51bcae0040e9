"""Fresh episodes for any fleet, a heterogeneous one included: ``fleet.inproc.offline.evaluate`` judges
policies of one state and action set only (it refuses a config with ``spaces``, e.g. the playground's
humanoids and quadrupeds). This does the same judgement with each robot's own feature order and each
policy's own ``Params``: every robot autonomous on its policy's best action (no requests, no teacher),
an episode completed when the one episode judge (``fleet.lockstep.episodes.Judge``) says so within
``clock.max_episode_s``, a step acceptable when the task's rules (the simulated teacher's oracle, with
the robot's own context) accept its action. Used by ``teacher_burden.py`` for heterogeneous configs;
for a homogeneous one it gives ``evaluate``'s figures (``--check``).

    .venv/bin/python benchmarks/fresh_any.py --check fleet/configs/ball_sorting.toml --seed 1
    .venv/bin/python benchmarks/fresh_any.py --single-vs-batch fleet/configs/playground.toml --seed 102 --episodes 20

``--single-vs-batch``: a shared policy (common, a group) asked for several robots' states in one batch
can answer a state otherwise than asked for it alone, where the state is at an exact tie of two
classes (a one-against-one decision value of 0 in exact arithmetic: which side rounding puts it on
depends on the batch's matrix product). The LCIs ask one state each; ``evaluate`` asks one batch per
policy. This trains once and judges the same policies both ways.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def evaluate_fleet(cfg, models: dict, params: dict, episodes: int, seed: int, single: bool = False) -> dict:
    """``models`` / ``params``: policy id -> the trained Model / its Params (``train(...).models``,
    ``.params``). Returns success_rate, agreement (acceptable steps), per robot agreement, per episode.
    ``single``: each robot's state is decided alone, as its LCI asks (else one batch per policy, as
    ``evaluate``); ``differ`` counts the steps where the other way gives another action."""
    from fleet.domains import rules_of
    from fleet.inproc.worlds import InProcessFleet
    from fleet.lockstep.episodes import Judge, robot_state
    from policy_service.model import decide

    task = rules_of(cfg)
    if task is None:
        raise ValueError(f"domain {cfg.fleet.task!r} has no task rules: steps cannot be judged")
    ctx = task.context(cfg)
    for_robot = getattr(task, "for_robot", None)
    ids = cfg.robot_ids
    ctxs = {r: (for_robot(ctx, r) if for_robot else ctx) for r in ids}
    pids = {r: cfg.policy_id(r) for r in ids}
    orders = {r: list(cfg.for_robot(r).feature_names) for r in ids}
    judge = Judge(cfg)
    max_ticks = max(1, int(round(cfg.clock.max_episode_s / cfg.clock.tick_s)))
    per_robot = {r: [0, 0] for r in ids}  # steps, acceptable
    actions: list[str | None] = [None] * len(ids)
    per_ep = []
    differ = 0
    with InProcessFleet(cfg, seed) as fleet:
        for ep in range(episodes):
            finished = None
            for t in range(max_ticks):
                view = fleet.tick(ep, t == 0, actions)
                groups: dict[str, list[int]] = {}
                for i, r in enumerate(ids):
                    groups.setdefault(pids[r], []).append(i)
                for pid, idx in groups.items():
                    rows = [[view.features[ids[i]][k] for k in orders[ids[i]]] for i in idx]
                    batch = [a[0] for a in decide(models[pid], params[pid], rows)]
                    alone = [decide(models[pid], params[pid], [row])[0][0] for row in rows] if len(rows) > 1 else batch
                    differ += sum(x != y for x, y in zip(batch, alone))
                    for i, a in zip(idx, alone if single else batch):
                        actions[i] = a
                by_robot = {}
                for i, r in enumerate(ids):
                    f = view.features[r]
                    _best, ok = task.oracle(f, ctxs[r])
                    per_robot[r][0] += 1
                    per_robot[r][1] += actions[i] in ok
                    by_robot[r] = robot_state(f, actions[i], view.facts[r])
                if judge.done(None, by_robot):
                    finished = t + 1
                    break
            per_ep.append({"episode": ep, "completed": finished is not None, "ticks": finished or max_ticks})
    steps = sum(v[0] for v in per_robot.values())
    good = sum(v[1] for v in per_robot.values())
    return {
        "episodes": episodes,
        "completed": sum(e["completed"] for e in per_ep),
        "success_rate": sum(e["completed"] for e in per_ep) / episodes,
        "agreement": good / steps if steps else 0.0,
        "agreement_per_robot": {r: (v[1] / v[0] if v[0] else 0.0) for r, v in per_robot.items()},
        "per_episode": per_ep,
        "differ": differ,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", help="a homogeneous config: train once, compare with evaluate")
    ap.add_argument("--single-vs-batch", help="any config: train once, judge each state alone and in batches")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=5)
    a = ap.parse_args()
    from fleet.config import load_config
    from fleet.inproc.offline import Bundle, evaluate
    from fleet.inproc.training import train

    if a.single_vs_batch:
        cfg = load_config(a.single_vs_batch, {"fleet.seed": a.seed})
        r = train(cfg)
        print(f"learned {r.learned}, {r.episodes} episodes, demonstrations {r.demonstrations}")
        for single in (False, True):
            e = evaluate_fleet(cfg, r.models, r.params, a.episodes, 1000 + a.seed, single=single)
            per = {k: round(v, 3) for k, v in e["agreement_per_robot"].items()}
            print(
                f"{'alone' if single else 'batched':<8} completed {e['success_rate']:.3f} acceptable "
                f"{e['agreement']:.4f} (per robot {per}); steps where the other way answers otherwise: {e['differ']}"
            )
        return
    if not a.check:
        ap.error("give --check CONFIG or --single-vs-batch CONFIG")
    cfg = load_config(a.check, {"fleet.seed": a.seed})
    r = train(cfg)
    pid0 = next(iter(r.params))
    bundle = Bundle(
        cfg.policy.mode, r.models, r.params[pid0], list(cfg.feature_names), list(cfg.actions), cfg.policy.classifier
    )
    ev = evaluate(cfg, bundle, a.episodes, seed=1000 + a.seed)
    mine = evaluate_fleet(cfg, r.models, r.params, a.episodes, seed=1000 + a.seed)
    for name, e in (("evaluate", ev), ("evaluate_fleet", mine)):
        print(f"{name:<15} completed {e['success_rate']:.3f} acceptable {e['agreement']:.4f} {e['per_episode']}")
    same = ev["per_episode"] == mine["per_episode"] and abs(ev["agreement"] - mine["agreement"]) < 1e-12
    print("same" if same else "DIFFERENT")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
