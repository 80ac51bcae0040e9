"""Policies from demonstration logs, and their evaluation in fresh episodes with no teacher.

``fit_from_logs`` builds individual policies (one per robot's log) or one common policy (all logs
pooled) with the policy service's own ``fit`` (same thresholds, same normalisation); undone
demonstrations and corrections are left out (``lci.log.effective``).

``evaluate`` runs the task's worlds in this one process (``fleet.inproc.worlds``: one PyBullet world per robot, each
with its teammates at their poses of the tick before, as the robot processes do),
every robot in autonomous mode (the policy's best action every tick, no requests, no teacher), and
scores: episodes finished (the task's ``episode_done``, as the clock decides it), ticks to finish, and
agreement with the task rules (the simulated teacher's oracle) on every visited state.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass, field
from pathlib import Path

from fleet.config import Config, parse_config
from fleet.domains import rules_of
from fleet.logs.reader import LogError


@dataclass
class Bundle:
    """Fitted policies and what they were fitted from (saved with joblib by ``policy fit``)."""

    mode: str  # individual | common
    models: dict  # pid -> policy_service.policy.Model
    params: object  # policy_service.policy.Params
    features: list[str]
    actions: list[str]
    classifier: str
    sources: list[str] = field(default_factory=list)
    counts: dict = field(default_factory=dict)  # pid -> {points, demonstrations, corrections, undone}
    format: str = "flexmlfd.policies/1"


def log_paths(items: list[str]) -> list[Path]:
    out: list[Path] = []
    for it in items:
        p = Path(it)
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise LogError(f"{p}: directory holds no *.mcap demonstration logs")
            out += found
        elif p.exists():
            out.append(p)
        else:
            raise LogError(f"{p}: no such file or directory")
    if not out:
        raise LogError("no demonstration logs given")
    return out


def load_logs(paths: list[Path]):
    """[(path, config, ReadResult)] of LCI demonstration logs; a session log or another MCAP is refused."""
    from fleet.logs.reader import read_mcap
    from lci.log import read_log

    out = []
    for p in paths:
        c = read_mcap(p)  # checks the magic and says what the file is
        if c.kind != "demonstrations":
            raise LogError(f"{p}: is a {c.kind} log, not an LCI demonstration log (OUT/logs/<robot>.mcap)")
        r = read_log(p)
        raw = r.metadata.get("config", {}).get("json")
        if not raw:
            raise LogError(f"{p}: demonstration log without config metadata")
        out.append((p, parse_config(json.loads(raw), f"{p} (config metadata)"), r))
    ref = out[0][1]
    for p, cfg, _ in out[1:]:
        if cfg.feature_names != ref.feature_names or cfg.actions != ref.actions:
            raise LogError(
                f"{p}: features {cfg.feature_names} / actions {cfg.actions} differ from those of "
                f"{out[0][0]} ({ref.feature_names} / {ref.actions}); logs of different tasks cannot be pooled"
            )
    return out


def fit_from_logs(
    items: list[str], mode: str, classifier: str | None = None, params: dict | None = None, first: int | None = None
) -> Bundle:
    """``first``: only each log's first N records (demonstrations and corrections, before undos are
    applied), i.e. the policies as they could have been after N answers per robot."""
    from lci.log import effective
    from policy_service.classifiers import make_classifier
    from policy_service.model import params_of
    from policy_service.policy import fit

    if mode not in ("individual", "common"):
        raise LogError(f"--policy {mode!r}: choose individual or common")
    logs = load_logs(log_paths(items))
    cfg = logs[0][1]
    dotted = classifier or cfg.policy.classifier
    cparams = params if params is not None else (cfg.policy.params if dotted == cfg.policy.classifier else {})
    try:
        est = make_classifier(dotted, cparams)
    except Exception as exc:
        raise LogError(f"--classifier {dotted!r}: {exc}") from None
    pparams = params_of(cfg)
    datasets: dict[str, dict] = {}
    counts: dict[str, dict] = {}
    seen_robots: dict[str, Path] = {}
    for p, _cfg, r in logs:
        recs = [rec for _, rec, _ in r.records]
        if first is not None:
            if first < 1:
                raise LogError(f"--first {first}: must be at least 1")
            idx = [i for i, rec in enumerate(recs) if rec.kind != "undo"]
            if len(idx) > first:
                recs = recs[: idx[first]]
        if not recs:
            continue
        robot = recs[0].robot
        if robot in seen_robots:
            raise LogError(f"{p}: robot {robot!r} also has the log {seen_robots[robot]}")
        seen_robots[robot] = p
        keep = effective(recs)
        pid = robot if mode == "individual" else "common"
        ds = datasets.setdefault(pid, {})
        for rec in keep:
            ds[rec.point_id] = (list(rec.state.vector), rec.action)
        c = counts.setdefault(pid, {"points": 0, "demonstrations": 0, "corrections": 0, "undone": 0, "robots": []})
        c["demonstrations"] += sum(x.kind == "demonstration" for x in keep)
        c["corrections"] += sum(x.kind == "correction" for x in keep)
        c["undone"] += sum(x.kind != "undo" for x in recs) - len(keep)
        c["robots"].append(robot)
    if not datasets:
        raise LogError(f"{', '.join(map(str, items))}: the logs hold no demonstrations")
    models = {}
    for pid, pts in sorted(datasets.items()):
        models[pid] = fit(pts, 1, pparams, est)
        counts[pid]["points"] = len(pts)
    return Bundle(
        mode, models, pparams, list(cfg.feature_names), list(cfg.actions), dotted, [str(p) for p, _, _ in logs], counts
    )


def save(bundle: Bundle, path: str | Path) -> None:
    import joblib

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    joblib.dump(bundle, path)


def load(path: str | Path) -> Bundle:
    """A bundle written by ``policy fit`` (joblib is pickle: load only files you made)."""
    import joblib

    try:
        b = joblib.load(path)
    except Exception as exc:
        raise LogError(
            f"{path}: not a policy file written by `flexmlfd policy fit` ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(b, Bundle):
        raise LogError(f"{path}: holds a {type(b).__name__}, not policies written by `flexmlfd policy fit`")
    return b


# ------------------------------------------------------------------ evaluation
def model_for(bundle: Bundle, rid: str):
    if bundle.mode == "common":
        return "common", bundle.models["common"]
    if rid not in bundle.models:
        raise LogError(
            f"robot {rid!r} has no individual policy in the logs (policies: {sorted(bundle.models)}); "
            "use fewer --robots or --policy common"
        )
    return rid, bundle.models[rid]


def autonomous_episodes(cfg: Config, bundle: Bundle, episodes: int, seed: int, on_step=None):
    """Fresh episodes, every robot acting on ``bundle``'s policy, no teacher, judged by the one episode
    judge. ``on_step(rid, features, answer)`` sees every step (answer: action, confidence, nn distance,
    confident?). Returns per episode {episode, completed, ticks} and the robots' states at its last tick."""
    from fleet.inproc.worlds import InProcessFleet
    from fleet.lockstep.episodes import Judge, robot_state

    judge, ids = Judge(cfg), cfg.robot_ids
    max_ticks = max(1, int(round(cfg.clock.max_episode_s / cfg.clock.tick_s)))
    pol = {rid: model_for(bundle, rid) for rid in ids}
    order = cfg.feature_names
    actions: list[str | None] = [None] * len(ids)
    per_ep, last = [], []
    with InProcessFleet(cfg, seed) as fleet:
        for ep in range(episodes):
            finished = None
            for t in range(max_ticks):
                view = fleet.tick(ep, t == 0, actions)
                flats = [view.features[rid] for rid in ids]
                answers = _query(bundle, pol, ids, [[f[k] for k in order] for f in flats])
                by_robot = {}
                for i, rid in enumerate(ids):
                    if on_step is not None:
                        on_step(rid, flats[i], answers[i])
                    actions[i] = answers[i][0]
                    by_robot[rid] = robot_state(flats[i], actions[i], view.facts[rid])
                if judge.done(None, by_robot):
                    finished = t + 1
                    break
            per_ep.append({"episode": ep, "completed": finished is not None, "ticks": finished or max_ticks})
            last.append(by_robot)
    return per_ep, last


def evaluate(cfg: Config, bundle: Bundle, episodes: int, seed: int) -> dict:
    """Fresh episodes, every robot autonomous with ``bundle``'s policies, no teacher. Without task rules
    (a domain a person teaches) it reports what it can: completion from the world's ``episode_done``
    fact, the policy's confidence and the requests CBA would have made; agreement with the rules is
    None, and ``cannot`` says why."""
    if cfg.heterogeneous:
        raise LogError("evaluate: robots with different spaces (a heterogeneous fleet) are not supported yet")
    if cfg.feature_names != bundle.features:
        raise LogError(f"config features {cfg.feature_names} differ from the policies' {bundle.features}")
    if episodes < 1:
        raise LogError(f"--episodes {episodes}: must be at least 1")
    task = rules_of(cfg)
    ctx = task.context(cfg) if task is not None else None
    for_robot = getattr(task, "for_robot", None)
    ctxs = {r: (for_robot(ctx, r) if for_robot else ctx) for r in cfg.robot_ids}
    ids = cfg.robot_ids
    n = len(ids)
    tick_s = cfg.clock.tick_s
    max_ticks = max(1, int(round(cfg.clock.max_episode_s / tick_s)))
    counts = {"states": 0, "agree": 0, "agree_best": 0, "confident": 0}
    per_robot = {r: [0, 0] for r in ids}

    def step(rid: str, features: dict, answer) -> None:
        a, _c, _d, conf_ok = answer
        counts["states"] += 1
        counts["confident"] += bool(conf_ok)
        per_robot[rid][0] += 1
        if task is None:
            return
        best, ok = task.oracle(features, ctxs[rid])
        counts["agree"] += a in ok
        counts["agree_best"] += a == best
        per_robot[rid][1] += a in ok

    per_ep, _last = autonomous_episodes(cfg, bundle, episodes, seed, step)
    states, agree, agree_best, confident_n = (counts[k] for k in ("states", "agree", "agree_best", "confident"))
    done = [e["ticks"] for e in per_ep if e["completed"]]
    judged = task is not None
    return {
        "robots": n,
        "policy": bundle.mode,
        "classifier": bundle.classifier,
        "points": {pid: c["points"] for pid, c in bundle.counts.items()},
        "seed": seed,
        "episodes": episodes,
        "completed": len(done),
        "success_rate": len(done) / episodes,
        "max_episode_ticks": max_ticks,
        "tick_s": tick_s,
        "steps_to_finish": (
            {"mean": statistics.fmean(done), "median": statistics.median(done), "min": min(done), "max": max(done)}
            if done
            else None
        ),
        "states": states,
        "agreement": (agree / states if states else 0.0) if judged else None,
        "agreement_best": (agree_best / states if states else 0.0) if judged else None,
        "confident_fraction": confident_n / states if states else 0.0,
        "would_request": states - confident_n,  # the steps at which CBA would have asked for a demonstration
        "agreement_per_robot": {r: (v[1] / v[0] if v[0] else 0.0) for r, v in per_robot.items()} if judged else None,
        "per_episode": per_ep,
        "cannot": None
        if judged
        else (
            f"domain {cfg.fleet.task!r} has no task rules: whether each action was right cannot be judged; "
            "an episode completes only when a robot's world reports episode_done"
        ),
    }


def _query(bundle: Bundle, pol: dict, ids: list[str], rows: list[list[float]]):
    """One batched query per policy; [(action, confidence, nn distance, confident?)] in robot order."""
    out: list = [None] * len(ids)
    groups: dict[str, list[int]] = {}
    for i, rid in enumerate(ids):
        groups.setdefault(pol[rid][0], []).append(i)
    for idx in groups.values():
        model = pol[ids[idx[0]]][1]
        res = model.query(bundle.params.normalise([rows[i] for i in idx]))
        for i, r in zip(idx, res):
            out[i] = r
    return out


def format_report(r: dict) -> str:
    s = r["steps_to_finish"]
    rows = [
        ("robots", r["robots"]),
        ("policy", r["policy"]),
        ("classifier", r["classifier"]),
        ("points", " ".join(f"{k}:{v}" for k, v in r["points"].items())),
        ("seed", r["seed"]),
        ("episodes", r["episodes"]),
        ("completed", f"{r['completed']} ({100 * r['success_rate']:.0f} %)"),
        (
            "ticks to finish",
            f"mean {s['mean']:.1f}, median {s['median']}, min {s['min']}, max {s['max']} "
            f"(of at most {r['max_episode_ticks']})"
            if s
            else f"- (none finished in {r['max_episode_ticks']})",
        ),
        ("visited states", r["states"]),
        (
            "agreement",
            f"{100 * r['agreement']:.1f} % acceptable to the task rules, "
            f"{100 * r['agreement_best']:.1f} % their best action"
            if r["agreement"] is not None
            else "- (no task rules to judge the actions by)",
        ),
        ("confident", f"{100 * r['confident_fraction']:.1f} % of states (CBA would not have asked)"),
        ("would request", f"{r['would_request']} demonstrations (the states CBA was not confident in)"),
    ]
    if r.get("cannot"):
        rows.append(("cannot judge", r["cannot"]))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
