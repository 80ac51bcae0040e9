"""OUT/report.md: tables of every run and of the aggregates, the papers' numbers beside ours, the
figures, and sentences about the trends computed from the numbers (nothing here is hard-coded but
the papers' values in ``aggregate.PAPER``)."""

from __future__ import annotations

from fleet.experiments import seeds as seed_sets
from fleet.experiments import teachers
from fleet.experiments.aggregate import PAPER_NOTES, base_key, compare, paper_value

TABLE_METRICS = [
    "learned",
    "training_time_s",
    "demonstrations_total",
    "demonstrations_per_robot",
    "corrections_total",
    "labels_total",
    "fresh_completed",
    "fresh_acceptable",
    "longest_request_period_s",
    "mean_wait_s",
    "waiting_fraction",
    "time_with_several_requests_s",
    "teacher_time_s",
    "return_on_human_effort",
    "wall_time_s",
]
SHORT = {
    "learned": "learned",
    "training_time_s": "training (s)",
    "demonstrations_total": "demos",
    "demonstrations_per_robot": "demos/robot",
    "corrections_total": "corrections",
    "longest_request_period_s": "longest req. period (s)",
    "mean_wait_s": "mean wait (s)",
    "waiting_fraction": "waiting",
    "time_with_several_requests_s": ">=2 pending (s)",
    "teacher_time_s": "teacher (s)",
    "return_on_human_effort": "ROHE (ep/min)",
    "wall_time_s": "wall (s)",
    "labels_total": "demos + corr.",
    "fresh_completed": "fresh: completed",
    "fresh_acceptable": "fresh: acceptable",
}


def fmt(v, digits: int = 1) -> str:
    if v is None:
        return "–"
    if isinstance(v, float) and abs(v) >= 1000:
        return f"{v:.0f}"
    return f"{v:.{digits}f}"


def cell(row: dict, m: str) -> str:
    r = row[m]
    if r["mean"] is None:
        return "–"
    if m == "learned":
        return f"{round(r['mean'] * r['n'])}/{r['n']}"
    if m in ("waiting_fraction", "fresh_completed", "fresh_acceptable"):
        return f"{100 * r['mean']:.0f} % ± {100 * r['std']:.0f}"
    d = 2 if m in ("mean_wait_s", "return_on_human_effort") else 0
    return f"{fmt(r['mean'], d)} ± {fmt(r['std'], d)}" if r["n"] > 1 else fmt(r["mean"], d)


def paper_cell(policy: str, n: int, metric: str) -> str:
    v = paper_value(policy, n, metric)
    if v is None:
        return ""
    note = PAPER_NOTES.get((policy, n, metric))
    return f" (paper: {fmt(v, 1 if v < 100 else 0)}{'*' if note else ''})"


def runs_table(runs: list[dict]) -> list[str]:
    lines = [
        "| run | robots | seed | learned | episodes | demos | per robot | corrections | mode switches | "
        "training (s) | fresh: completed | fresh: acceptable | longest req. period (s) | mean wait (s) | "
        "teacher (s) | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in sorted(runs, key=lambda s: s["run"]):
        per = list(s["demonstrations_per_robot"].values())
        ev = s.get("evaluation")
        fresh = f"{ev['completed']}/{ev['episodes']} | {100 * ev['agreement']:.1f} %" if ev else "– | –"
        lines.append(
            f"| {s['run']} | {s['robots']} | {s['seed']} | {'yes' if s['learned'] else '**no**'} | "
            f"{s['episodes']} | {s['demonstrations_total']} | {min(per)}–{max(per)} | "
            f"{s['corrections_total']} | {s.get('mode_changes_total', 0)} | "
            f"{s['training_time_s']:.0f} | {fresh} | {s['longest_request_period_s']:.1f} | "
            f"{s['mean_wait_s']:.2f} | {s.get('teacher_time_s', float('nan')):.0f} | "
            f"{s.get('wall_time_s', 0):.0f} |"
        )
    return lines


def aggregate_table(agg: dict) -> list[str]:
    lines = []
    for key, a in agg.items():
        pol = a["variant"]["policy"]
        lines += [
            f"#### {key}",
            "",
            "| robots | seeds | " + " | ".join(SHORT[m] for m in TABLE_METRICS) + " |",
            "|---|---|" + "---|" * len(TABLE_METRICS),
        ]
        for n, row in a["by_robots"].items():
            lines.append(
                f"| {n} | {len(row['seeds'])} | "
                + " | ".join(cell(row, m) + paper_cell(pol, int(n), m) for m in TABLE_METRICS)
                + " |"
            )
        f = a["training_time_fit"]
        if f["slope"] is not None:
            r2 = "undefined" if f["r2"] is None else f"{f['r2']:.3f}"
            few = len(a["by_robots"]) < 3
            lines += [
                "",
                f"Training time against N, least squares over all {f['n']} runs: "
                f"{f['slope']:.0f} s per robot {'+' if f['intercept'] >= 0 else '-'} {abs(f['intercept']):.0f} s, "
                f"R² = {r2}"
                + (" (two fleet sizes only: a line through two means says little)." if few else ".")
                + (
                    ""
                    if a["all_learned"]
                    else " Some runs hit the training cap: their training time is "
                    "the cap, a lower bound, so the fit understates the growth."
                ),
            ]
        lines.append("")
    return lines


def _linearity(r2: float) -> str:
    if r2 >= 0.9:
        return "strongly linear, as in the papers"
    return "roughly linear" if r2 >= 0.7 else "not a good straight line"


def _delay_trend(w0: float, w1: float) -> str:
    if w1 > w0:
        return "grows with N, as in the papers: 2 s to 12 s for 1 to 7"
    return "does not grow with N, unlike the papers"


def trend_notes(agg: dict) -> list[str]:
    """Sentences about the papers' three trends, computed from our numbers."""
    out = []
    for key, a in agg.items():
        rows = a["by_robots"]
        ns = [int(n) for n in rows]
        if len(ns) < 2:
            continue
        lo, hi = str(min(ns)), str(max(ns))
        f = a["training_time_fit"]
        if f["r2"] is not None and len(ns) >= 3:
            out.append(
                f"- **{key}**: training time vs N has R² = {f['r2']:.2f} for a straight line ({_linearity(f['r2'])})."
            )
        w0, w1 = rows[lo]["mean_wait_s"]["mean"], rows[hi]["mean_wait_s"]["mean"]
        out.append(
            f"- **{key}**: mean demonstration delay {w0:.2f} s with {lo} robot(s), {w1:.2f} s with {hi} "
            f"({_delay_trend(w0, w1)})."
        )
        d0, d1 = rows[lo]["demonstrations_per_robot"]["mean"], rows[hi]["demonstrations_per_robot"]["mean"]
        out.append(
            f"- **{key}**: demonstrations per robot {d0:.0f} with {lo}, {d1:.0f} with {hi} "
            f"(x{d1 / d0:.1f}; the papers: a slight increase)."
            if d0
            else ""
        )
    plain = [
        (k, a) for k, a in agg.items() if a["variant"].get("selection") == "fifo" and not a["variant"].get("stagger")
    ]
    feats = [a["variant"].get("features", "nr") for _, a in plain]
    first = feats[0] if feats else "nr"  # compare the policies with the first variant's features
    for name in sorted({a["variant"].get("seeds", "") for _, a in plain}):  # each seed set apart
        pols = {
            a["variant"]["policy"]: k
            for k, a in plain
            if a["variant"].get("features", "nr") == first and a["variant"].get("seeds", "") == name
        }
        out += _policies(agg, pols, name)
    return [x for x in out if x]


def _policies(agg: dict, pols: dict[str, str], seeds: str) -> list[str]:
    """Sentences on common against individual policies, over one seed set."""
    out = []
    over = f" ({seed_sets.label(seeds)})" if seeds else ""
    if "common" in pols and "individual" in pols:
        ci, cc = agg[pols["individual"]]["by_robots"], agg[pols["common"]]["by_robots"]
        for n in sorted({int(n) for n in ci} & {int(n) for n in cc}):
            c = compare(
                agg, pols["individual"], pols["common"], n, ["demonstrations_total", "training_time_s", "mean_wait_s"]
            )
            r = c["demonstrations_total"]["ratio"]
            t = c["training_time_s"]["ratio"]
            w = c["mean_wait_s"]
            if w["ratio"] is not None:
                out.append(
                    f"- common vs individual, {n} robots{over}: mean wait {w[pols['common']]:.2f} s against "
                    f"{w[pols['individual']]:.2f} s (the papers: 1.2 s against 12 s)."
                )
            if r is not None:
                out.append(
                    f"- common vs individual, {n} robots{over}: common needs {100 * r:.0f} % of the individual "
                    f"demonstrations (the papers: roughly half, ~140 vs ~300) and {100 * (t or 0):.0f} % of "
                    f"the training time (the papers: 23 vs 95 min, 24 %)"
                    + (
                        "; at least one individual run hit the training cap, so both ratios are upper bounds."
                        if ci[str(n)]["learned"]["mean"] < 1
                        else "."
                    )
                )
    return out


def _share(r: dict) -> str:
    """A share's mean and worst over seeds, in per cent."""
    if r["mean"] is None:
        return "–"
    return f"{100 * r['mean']:.0f} % / {100 * r['min']:.0f} %"


def seed_sets_table(agg: dict) -> list[str]:
    """The tuning and the held-out seeds side by side (``fleet.experiments.seeds``): per variant and
    fleet size a row per seed set, never a mean over both; the quality on fresh episodes beside its
    price (the teacher's labels and time)."""
    by_base: dict[str, list[dict]] = {}
    for a in agg.values():
        by_base.setdefault(base_key(a["variant"]), []).append(a)
    order = {name: i for i, name in enumerate(seed_sets.ORDER)}
    lines = [
        "| variant | robots | seed set | seeds | learned | demos | corrections | demos + corr. | teacher (s) | "
        "fresh: completed (mean / worst) | fresh: acceptable (mean / worst) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for base, parts in by_base.items():
        parts = sorted(parts, key=lambda a: order.get(a["variant"].get("seeds", "other"), len(order)))
        for n in sorted({int(n) for a in parts for n in a["by_robots"]}):
            for a in parts:
                row = a["by_robots"].get(str(n))
                if row is None:
                    continue
                lines.append(
                    f"| {base} | {n} | {a['variant'].get('seeds', '?')} | {','.join(map(str, row['seeds']))} | "
                    + " | ".join(
                        cell(row, m) for m in ("learned", "demonstrations_total", "corrections_total", "labels_total")
                    )
                    + f" | {cell(row, 'teacher_time_s')} | {_share(row['fresh_completed'])} | "
                    f"{_share(row['fresh_acceptable'])} |"
                )
    return lines


def comparison_table(agg: dict, keys: list[str], robots: int) -> list[str]:
    ms = [
        "learned",
        "training_time_s",
        "demonstrations_total",
        "demonstrations_per_robot",
        "longest_request_period_s",
        "mean_wait_s",
        "waiting_fraction",
        "time_with_several_requests_s",
        "teacher_time_s",
        "return_on_human_effort",
    ]
    lines = [f"| variant ({robots} robots) | " + " | ".join(SHORT[m] for m in ms) + " |", "|---|" + "---|" * len(ms)]
    for k in keys:
        row = agg[k]["by_robots"].get(str(robots))
        if row:
            pol = agg[k]["variant"]["policy"]
            lines.append(f"| {k} | " + " | ".join(cell(row, m) + paper_cell(pol, robots, m) for m in ms) + " |")
    return lines


def _episodes(k: int) -> str:
    return "one whole episode" if k == 1 else f"{k} whole episodes in a row"


def _setup(meta: dict) -> list[str]:
    """The report's Setup section: how every run was made."""
    return [
        "## Setup",
        "",
        "Every run is a real `flexmlfd run`: one policy service, one robot process (its own PyBullet world) and "
        "one LCI per robot, the simulated teacher and the lockstep clock, all separate OS processes over Zenoh, "
        "each run keeping its MCAP demonstration logs in its folder under `runs/`. Times are simulated seconds; "
        "the teacher is the simulated oracle of `fleet/teacher/` (the papers had a person), "
        + (f"{meta['tick_s']:g} s ticks, " if meta.get("tick_s") else "")
        + (f"classifier `{meta['classifier']}`, " if meta.get("classifier") else "")
        + (
            f"the teacher switches a robot to autonomous after {meta['autonomy_after']} episode(s) in which it "
            "asked little and needed no correction, and corrects it when it is wrong"
            + (
                f" (after {meta['cba_after']} correction(s) in one episode it goes back to CBA)"
                if meta.get("cba_after")
                else ""
            )
            + "; "
            if meta.get("autonomy_after")
            else ""
        )
        + f"training stops after {_episodes(meta.get('clean_episodes', 1))} with no request and no correction "
        "or at the cap "
        f"({meta.get('max_training_s', 14400):.0f} s). Mean and spread are over seeds: mean ± sample standard "
        "deviation. The papers' numbers (human teacher, Sony AIBOs) are in parentheses where the text gives "
        "them; * marks a value we derived or read from garbled text (see `aggregate.PAPER_NOTES`).",
        "",
    ]


def _definitions() -> list[str]:
    """The report's Definitions section: what each figure means."""
    return [
        "## Definitions",
        "",
        "- training time: start to the end of the episode that made the run learned (the last of "
        "`clock.clean_episodes` clean episodes in a row: all robots at beacons, no request, no "
        "correction); the cap if none. With `--stagger`, counted from the first robot's start, and only an "
        "episode begun with every robot in the fleet counts as clean.",
        "- longest request period: the longest run of ticks with at least one request pending (attention demand).",
        "- mean wait: mean time from a request to its answer or withdrawal, over all requests.",
        "- waiting: per robot, the share of its active ticks with a request pending; averaged over robots.",
        "- teacher time: simulated seconds the teacher spent on demonstrations, corrections and mode switches "
        "(response times, switch costs); ROHE (return on human effort, Fleet-DAgger): completed episodes per "
        "teacher-minute.",
        "- demos + corr.: every label the teacher gave (a correction is a demonstration given after a wrong "
        "autonomous action); mode switches: robots the teacher switched to autonomous or back to CBA.",
        "- fresh: the run's learned policies (fitted from its demonstration logs) in "
        "20 fresh episodes (seed + 1000), every robot autonomous, no teacher (`flexmlfd evaluate`): the share "
        "of episodes completed within the episode cap, and the share of all steps whose action the task's "
        "rules accept.",
        "",
    ]


def write(meta: dict, runs: list[dict], agg: dict, figures: dict[str, str], failures: list[str]) -> str:
    L = [
        f"# Experiment: {meta['kind']}",
        "",
        f"Command: `{meta['command']}`  ",
        f"Code: commit `{meta.get('commit', '?')}`; written {meta['written']}.  ",
        f"Runs: {len(runs)} finished of {meta['planned']} planned; wall time of the runs "
        f"{meta['runs_wall_s'] / 60:.1f} min (summed over runs), of the experiment "
        f"{meta['experiment_wall_s'] / 60:.1f} min with --jobs {meta['jobs']} on {meta['cores']} cores.",
        "",
    ]
    if failures:
        L += ["**Unfinished or failed runs:** " + ", ".join(failures), ""]
    L += _setup(meta)
    if meta.get("sets"):
        L += ["Overrides: " + ", ".join(f"`{k} = {v}`" for k, v in meta["sets"].items()), ""]
    L += ["## Trends against the papers", ""] + trend_notes(agg) + [""]
    L += [
        "## Tuning and held-out seeds, side by side",
        "",
        "Choices that affect learning are made on the tuning seeds 1-10 only; the held-out seeds 101-110 are "
        "run once per such change and reported here beside them, never tuned on and never pooled with them "
        "(docs/results/README.md). Worst: the lowest run of the set.",
        "",
    ]
    L += seed_sets_table(agg) + [""]
    if meta["kind"] == "teachers" or any(s.get("teacher_count", 1) > 1 for s in runs):
        L += teachers.section(runs)
    L += ["## Aggregates (mean ± sd over seeds)", ""] + aggregate_table(agg)
    keys = list(agg)
    if len(keys) > 1:
        ns = sorted({int(n) for k in keys for n in agg[k]["by_robots"]})
        common_n = [n for n in ns if all(str(n) in agg[k]["by_robots"] for k in keys)]
        if common_n:
            n = max(common_n)
            L += [f"## Variants compared at {n} robots", ""] + comparison_table(agg, keys, n) + [""]
    L += ["## Figures", ""]
    for title, path in figures.items():
        L += [f"### {title}", "", f"![{title}]({path})", ""]
    L += ["## Every run", ""] + runs_table(runs) + [""]
    L += _definitions()
    return "\n".join(L)
