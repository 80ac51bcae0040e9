"""Aggregation of run summaries into the papers' figures: plain functions on plain data (no disk, no
plotting). A summary is the dict ``flexmlfd run`` writes to OUT/summary.json; an experiment adds a
``variant`` to it (policy, features, selection, stagger, teacher) and groups by (variant, robots).
"""

from __future__ import annotations

import bisect
import math
from collections import defaultdict
from collections.abc import Callable, Iterable

from fleet.metrics import return_on_human_effort

# --------------------------------------------------------------------------------------------------
# the papers' numbers (human teacher, Sony AIBOs), where the text gives them; see shared/DESIGN.md.
# keyed by policy, then number of robots, then our metric name.
PAPER = {
    "individual": {
        1: {"mean_wait_s": 2.0},
        5: {"time_with_several_requests_s": 3 * 60.0},
        7: {
            "training_time_s": 95 * 60.0,
            "demonstrations_total": 300.0,
            "demonstrations_per_robot": 300.0 / 7,
            "mean_wait_s": 12.0,
            "longest_request_period_s": 3.5 * 60.0,
            "time_with_several_requests_s": 13 * 60.0,
        },
    },
    "common": {
        7: {
            "training_time_s": 23 * 60.0,
            "demonstrations_total": 140.0,
            "mean_wait_s": 1.2,
            "demonstrations_per_robot": 140.0 / 7,
        }
    },
}
PAPER_NOTES = {
    ("individual", 7, "demonstrations_per_robot"): "derived: ~300 total / 7",
    ("common", 7, "demonstrations_total"): "the extracted text says 440, contradicting 'far fewer'; read as ~140",
    ("common", 7, "demonstrations_per_robot"): "derived: ~140 total / 7",
    ("individual", 5, "time_with_several_requests_s"): "'over 3 minutes' with several requests pending",
    ("individual", 7, "time_with_several_requests_s"): "'over 13 minutes' with several requests pending",
}


def paper_value(policy: str, robots: int, metric: str) -> float | None:
    return PAPER.get(policy, {}).get(robots, {}).get(metric)


# --------------------------------------------------------------------------------------------------
def mean_spread(values: Iterable[float]) -> dict:
    """Mean, sample standard deviation (0 for one value), min, max and n of ``values`` (None skipped)."""
    xs = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    n = len(xs)
    if n == 0:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    m = sum(xs) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1)) if n > 1 else 0.0
    return {"mean": m, "std": sd, "min": min(xs), "max": max(xs), "n": n}


def linear_fit(xs: list[float], ys: list[float]) -> dict:
    """Least-squares line y = slope x + intercept and its R^2 (1 - SS_res / SS_tot).
    R^2 is None when it is undefined (all y equal); slope is None with fewer than two distinct x."""
    pts = [(float(x), float(y)) for x, y in zip(xs, ys) if x is not None and y is not None]
    n = len(pts)
    if n < 2 or len({x for x, _ in pts}) < 2:
        return {"slope": None, "intercept": None, "r2": None, "n": n}
    mx = sum(x for x, _ in pts) / n
    my = sum(y for _, y in pts) / n
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    sxy = sum((x - mx) * (y - my) for x, y in pts)
    slope = sxy / sxx
    intercept = my - slope * mx
    ss_tot = sum((y - my) ** 2 for _, y in pts)
    ss_res = sum((y - (slope * x + intercept)) ** 2 for x, y in pts)
    r2 = None if ss_tot == 0 else 1.0 - ss_res / ss_tot
    return {"slope": slope, "intercept": intercept, "r2": r2, "n": n}


# --------------------------------------------------------------------------------------------------
# per-run scalar metrics, from one summary
def several_requests_s(s: dict) -> float:
    """Time with two or more requests pending at once."""
    return sum(v for k, v in s.get("time_with_k_requests_s", {}).items() if int(k) >= 2)


def mean_of(d: dict) -> float | None:
    return sum(d.values()) / len(d) if d else None


def teacher_time_s(s: dict, demo_s: float = 2.0, corr_s: float = 2.0) -> float:
    """The teacher's time; summaries written before it was recorded: demonstrations and corrections
    times their (constant) response times."""
    if s.get("teacher_time_s") is not None:
        return float(s["teacher_time_s"])
    return s["demonstrations_total"] * demo_s + s["corrections_total"] * corr_s


def rohe(s: dict) -> float:
    """Return on human effort: completed episodes per teacher-minute (``fleet.metrics``), 0 for a run
    its teacher spent no time on."""
    return return_on_human_effort(s.get("episodes_completed", 0), teacher_time_s(s), untaught=0.0)


METRICS: dict[str, Callable[[dict], float | None]] = {
    "training_time_s": lambda s: s["training_time_s"],
    "learned": lambda s: 1.0 if s["learned"] else 0.0,
    "episodes": lambda s: s["episodes"],
    "demonstrations_total": lambda s: s["demonstrations_total"],
    "demonstrations_per_robot": lambda s: mean_of(s["demonstrations_per_robot"]),
    "corrections_total": lambda s: s["corrections_total"],
    "requests_total": lambda s: s.get("requests_total"),
    "longest_request_period_s": lambda s: s["longest_request_period_s"],
    "mean_wait_s": lambda s: s["mean_wait_s"],
    "waiting_fraction": lambda s: mean_of(s.get("waiting_fraction", {})),
    "time_with_several_requests_s": several_requests_s,
    "teacher_time_s": teacher_time_s,
    "return_on_human_effort": rohe,
    "wall_time_s": lambda s: s.get("wall_time_s"),
    "labels_total": lambda s: s["demonstrations_total"] + s["corrections_total"],
    "fresh_completed": lambda s: s["evaluation"]["success_rate"] if "evaluation" in s else None,
    "fresh_acceptable": lambda s: s["evaluation"]["agreement"] if "evaluation" in s else None,
    # interactive fleet learning's figures (a team of teachers, fleet.metrics)
    "teachers": lambda s: s.get("teacher_count", 1),
    "teacher_busy_share": lambda s: mean_of({t: a["busy_share"] for t, a in s.get("teachers", {}).items()}),
    "robot_idle_mean_s": lambda s: s.get("robot_idle_mean_s"),
    "hard_resets": lambda s: s.get("hard_resets"),
    "teacher_bound_episodes": lambda s: len(s["teacher_bound_episodes"]) if "teacher_bound_episodes" in s else None,
    "labels_per_robot": lambda s: (s["demonstrations_total"] + s["corrections_total"]) / max(1, s["robots"]),
}
LABELS = {
    "training_time_s": "training time (simulated s)",
    "learned": "learned (fraction of seeds)",
    "episodes": "episodes",
    "demonstrations_total": "demonstrations, total",
    "demonstrations_per_robot": "demonstrations per robot",
    "corrections_total": "corrections, total",
    "requests_total": "requests, total",
    "longest_request_period_s": "longest request period (s)",
    "mean_wait_s": "mean demonstration delay (s)",
    "waiting_fraction": "fraction of time waiting",
    "time_with_several_requests_s": "time with >= 2 requests pending (s)",
    "teacher_time_s": "teacher time (s)",
    "return_on_human_effort": "completed episodes per teacher-minute",
    "wall_time_s": "wall time (s)",
    "labels_total": "demonstrations + corrections",
    "fresh_completed": "fresh episodes completed (share)",
    "fresh_acceptable": "fresh steps acceptable to the rules (share)",
    "teachers": "teachers",
    "teacher_busy_share": "share of its time a teacher was busy (mean over the teachers)",
    "robot_idle_mean_s": "robot idle time waiting for a teacher, per robot (s)",
    "hard_resets": "hard resets (episodes that hit their cap)",
    "teacher_bound_episodes": "teacher-bound episodes (hit their cap with the teachers >= 90 % busy)",
    "labels_per_robot": "labels (demonstrations + corrections) per robot",
}


def base_key(v: dict) -> str:
    """A short stable name of a variant: policy, features, selection, stagger, teacher model."""
    parts = [v["policy"], v.get("features", "nr"), v.get("selection", "fifo")]
    if v.get("stagger", 0):
        parts.append(f"stagger{v['stagger']:g}")
    if v.get("teacher", "oracle") != "oracle":
        parts.append(v["teacher"])
    if "teachers" in v:  # a team (fleet/teacher/allocation.py)
        parts.append(f"t{v['teachers']}-{str(v.get('allocation', 'shared')).rsplit('.', 1)[-1].rsplit(':', 1)[-1]}")
    return "-".join(parts)


def variant_key(v: dict) -> str:
    """What runs are grouped by: the variant (``base_key``) and its seed set, ``@tune``, ``@heldout``
    or ``@other`` (``fleet.experiments.seeds``), so that no figure pools tuning and held-out seeds.
    Summaries written before seed sets were recorded have none."""
    return base_key(v) + (f"@{v['seeds']}" if v.get("seeds") else "")


def group(runs: list[dict]) -> dict[str, dict[int, list[dict]]]:
    """{variant key: {robots: [summaries, by seed]}}."""
    out: dict[str, dict[int, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for s in runs:
        out[variant_key(s["variant"])][int(s["robots"])].append(s)
    return {k: {n: sorted(v[n], key=lambda s: s["seed"]) for n in sorted(v)} for k, v in sorted(out.items())}


def aggregate(runs: list[dict]) -> dict:
    """Per variant and number of robots, mean and spread over seeds of every metric; per variant, the
    linear fit of training time against N over every run (not the means)."""
    out = {}
    for key, by_n in group(runs).items():
        rows = {}
        for n, ss in by_n.items():
            rows[str(n)] = {m: mean_spread(f(s) for s in ss) for m, f in METRICS.items()}
            rows[str(n)]["seeds"] = [s["seed"] for s in ss]
            ks = sorted({int(k) for s in ss for k in s.get("time_with_k_requests_s", {})})
            rows[str(n)]["time_with_k_requests_share"] = {
                str(k): mean_spread(share_with_k(s).get(k, 0.0) for s in ss)["mean"] for k in ks
            }
        pts = [(s["robots"], s["training_time_s"]) for ss in by_n.values() for s in ss]
        variant = next(iter(by_n.values()))[0]["variant"]
        out[key] = {
            "variant": variant,
            "by_robots": rows,
            "training_time_fit": linear_fit([p[0] for p in pts], [p[1] for p in pts]),
            "all_learned": all(s["learned"] for ss in by_n.values() for s in ss),
        }
    return out


def share_with_k(s: dict) -> dict[int, float]:
    """Fraction of the run's time with exactly k requests pending (Fig. 8 of 001)."""
    d = {int(k): v for k, v in s.get("time_with_k_requests_s", {}).items()}
    tot = sum(d.values())
    return {k: v / tot for k, v in sorted(d.items())} if tot else {}


def mean_series(series: list[list[list[float]]], step: float) -> list[list[float]]:
    """Pointwise mean of several [[t, y], ...] series on the grid step, 2 step, ...: at each t, the
    mean over the series that have reached t (each series' value is its last point at or before t)."""
    series = [sorted(s) for s in series if s]
    if not series:
        return []
    end = max(s[-1][0] for s in series)
    out = []
    k = 1
    while k * step <= end + 1e-9:
        t = k * step
        vals = []
        for s in series:
            if s[0][0] > t + 1e-9 or s[-1][0] < t - 1e-9:
                continue
            i = bisect.bisect_right([p[0] for p in s], t + 1e-9) - 1
            vals.append(s[i][1])
        if vals:
            out.append([round(t, 6), sum(vals) / len(vals)])
        k += 1
    return out


def compare(agg: dict, a: str, b: str, robots: int, metrics: list[str]) -> dict:
    """Means of ``metrics`` for variants a and b at ``robots``, with the ratio b / a."""
    out = {}
    ra = agg.get(a, {}).get("by_robots", {}).get(str(robots), {})
    rb = agg.get(b, {}).get("by_robots", {}).get(str(robots), {})
    for m in metrics:
        va = ra.get(m, {}).get("mean")
        vb = rb.get(m, {}).get("mean")
        out[m] = {a: va, b: vb, "ratio": (vb / va) if va and vb is not None else None}
    return out
