"""Where the teacher's corrections and the fresh episodes' unacceptable steps come from (issue 13):
which states, which actions, which boundary. Used by ``teacher_burden.py --why``.

``category(f, ctx, action)`` names the mistake of one step (None if the rules accept the action):

- ``steer:<best><-<action>@<bin>``: the rules say Left/Right/Forward, the policy did another move;
  ``bin`` is |angle of the target beacon| in 0.1 rad steps (the alignment boundary is 0.2 rad)
- ``crowd:<action>``: at a beacon that is full without this robot (it must leave), the policy did not
- ``stop:<action>``: at a beacon with room (Stop), the policy did something else
- ``search:<action>``: no beacon with room in view (Search), the policy moved towards one
- ``go:<best><-<action>``: a beacon with room in view, the policy searched or stopped
"""

from __future__ import annotations

from collections import Counter

from fleet.tasks.beacon_homing import _room, _visible, oracle


def target_angle(f: dict, ctx) -> float | None:
    mine = int(round(f.get("myBeaconID", -1)))
    cands = [b for b in range(1, ctx.n_beacons + 1) if b != mine and _visible(f, b) and _room(f, b, ctx)]
    if not cands:
        return None
    t = min(cands, key=lambda b: (abs(f[f"B{b}_a"]), b))
    return f[f"B{t}_a"]


def category(f: dict, ctx, action: str | None) -> str | None:
    best, ok = oracle(f, ctx)
    if action in ok:
        return None
    mine = int(round(f.get("myBeaconID", -1)))
    if best == "Stop":
        return f"stop:{action}"
    if mine >= 1 and not _room(f, mine, ctx) and action == "Stop":
        return "crowd:Stop"
    if best == "Search":
        return f"search:{action}"
    if action in ("Left", "Right", "Forward"):
        a = abs(target_angle(f, ctx) or 0.0)
        return f"steer:{best}<-{action}@{min(int(a / 0.1), 9) / 10:.1f}"
    return f"go:{best}<-{action}"


def spy_teacher(log: list):
    """A TeacherCore subclass that records (kind, state dict, the robot's action or recommendation,
    the label) for every demonstration and correction it starts."""
    from fleet.teacher.simulated import TeacherCore, flat

    class Spy(TeacherCore):
        def _start(self, now, events):
            self._events = events
            return super()._start(now, events)

        def _job(self, kind, rid, now, action, **kw):
            if kind == "correction":
                ev = self._events[rid]
                log.append(("correction", rid, flat(ev.state), ev.action, action))
            elif kind == "demonstration":
                req = self.pending[rid]
                log.append(("demonstration", rid, flat(req.state), req.recommendation, action))
            return super()._job(kind, rid, now, action, **kw)

    return Spy


def fresh_mistakes(cfg, bundle, episodes: int, seed: int) -> dict:
    """The fresh episodes of ``fleet.offline.evaluate``, again, with every unacceptable step named by
    ``category`` and each unfinished episode's last tick described (robots per beacon, their actions)."""
    from fleet.domains import load_domain
    from fleet.inproc.offline import autonomous_episodes

    ctx = load_domain(cfg.fleet.task).rules().context(cfg)
    cats: Counter = Counter()
    stuck: Counter = Counter()
    examples: dict[str, list] = {}
    steps = 0

    def step(rid: str, features: dict, answer) -> None:
        nonlocal steps
        steps += 1
        c = category(features, ctx, answer[0])
        if c:
            cats[c] += 1
            if len(examples.setdefault(c, [])) < 2:
                examples[c].append({k: round(v, 2) for k, v in features.items()} | {"action": answer[0]})

    per_ep, last = autonomous_episodes(cfg, bundle, episodes, seed, step)
    for e, by_robot in zip(per_ep, last):
        if not e["completed"]:
            per = Counter(int(round(f.get("myBeaconID", -1))) for f in by_robot.values())
            acts = Counter(f["action"] for f in by_robot.values())
            stuck[f"beacons {dict(sorted(per.items()))} actions {dict(sorted(acts.items()))}"] += 1
    return {
        "steps": steps,
        "mistakes": dict(cats.most_common()),
        "unfinished": dict(stuck.most_common()),
        "examples": examples,
    }


def summarise_labels(log: list, ctx) -> dict:
    """The teacher's corrections by ``category`` of the corrected action; demonstrations by what the
    rules say (best action) and whether the robot's recommendation was already acceptable."""
    corr: Counter = Counter()
    demo: Counter = Counter()
    for kind, _rid, f, a, label in log:
        if kind == "correction":
            corr[category(f, ctx, a) or "accepted?"] += 1
        else:
            ok = oracle(f, ctx)[1]
            demo[f"{label}{'' if a is None else (' (rec ok)' if a in ok else ' (rec wrong)')}"] += 1
    return {"corrections": dict(corr.most_common()), "demonstrations": dict(demo.most_common())}


def coarse(c: str) -> str:
    """steer:Left<-Forward@0.2 -> steer:Left<-Forward (the bin dropped)."""
    return c.split("@")[0]
