"""``flexmlfd experiment teachers``: a team of M teachers shares one fleet (fleet/teacher/allocation.py);
interactive fleet learning's figures (Fleet-DAgger / the IFL benchmark) against M beside the papers':
training time, labels, teacher time and busy share, robot idle time, hard resets and teacher-bound
episodes, return on human effort, fresh-episode success. Plain functions of the runs' summaries (the
report's section, the rows the figures draw); ``figures`` draws them with matplotlib."""

from __future__ import annotations

from pathlib import Path

from fleet.experiments.aggregate import METRICS, mean_spread

COLUMNS = [
    ("learned", "learned"),
    ("training_time_s", "training (s)"),
    ("episodes", "episodes"),
    ("labels_total", "labels"),
    ("labels_per_robot", "labels/robot"),
    ("teacher_time_s", "teacher time, all (s)"),
    ("teacher_busy_share", "busy share"),
    ("robot_idle_mean_s", "robot idle (s/robot)"),
    ("hard_resets", "hard resets"),
    ("teacher_bound_episodes", "teacher-bound eps"),
    ("return_on_human_effort", "ROHE (ep/min)"),
    ("fresh_completed", "fresh: completed"),
    ("wall_time_s", "wall (s)"),
]
FIGURES = [
    ("training_time_s", "training time (simulated s)"),
    ("return_on_human_effort", "ROHE (completed episodes / teacher-min)"),
    ("labels_total", "labels (demonstrations + corrections)"),
    ("robot_idle_mean_s", "robot idle waiting for a teacher (s / robot)"),
    ("teacher_busy_share", "teacher busy share"),
    ("hard_resets", "hard resets (episodes at their cap)"),
]


def team_of(s: dict) -> tuple[int, str]:
    """(teachers, allocation) of a run's summary (one teacher: the shared queue)."""
    return int(s.get("teacher_count", 1)), s.get("allocation") or "shared"


def rows(runs: list[dict]) -> dict[tuple[int, str, str], dict[int, dict]]:
    """{(robots, allocation, seed set): {teachers: {metric: mean_spread}}}: one teacher's runs are the
    baseline of every allocation's curve."""
    groups: dict[tuple[int, str, str], dict[int, list[dict]]] = {}
    allocations = sorted({team_of(s)[1] for s in runs if team_of(s)[0] > 1}) or ["shared"]
    for s in runs:
        m, alloc = team_of(s)
        seeds = s["variant"].get("seeds", "")
        for a in allocations if m == 1 else [alloc]:
            groups.setdefault((int(s["robots"]), a, seeds), {}).setdefault(m, []).append(s)
    return {
        k: {
            m: {**{name: mean_spread(METRICS[name](s) for s in ss) for name, _ in COLUMNS}, "n": len(ss)}
            for m, ss in sorted(by.items())
        }
        for k, by in sorted(groups.items())
    }


def _cell(r: dict, name: str) -> str:
    v = r[name]
    if v["mean"] is None:
        return "–"
    if name == "learned":
        return f"{round(v['mean'] * v['n'])}/{v['n']}"
    if name in ("teacher_busy_share", "fresh_completed"):
        return f"{100 * v['mean']:.0f} %"
    d = 2 if name == "return_on_human_effort" else (1 if name == "labels_per_robot" else 0)
    return f"{v['mean']:.{d}f}" + (f" ± {v['std']:.{d}f}" if v["n"] > 1 else "")


def ratios(by_m: dict[int, dict]) -> dict[int, dict[str, float | None]]:
    """Per team size against one teacher: training time (1 teacher / M: how many times shorter) and ROHE
    (M / 1: at least 1 means no less return per unit of effort)."""
    base = by_m.get(1)
    out = {}
    for m, r in by_m.items():
        if base is None or m == 1:
            continue
        t1, tm = base["training_time_s"]["mean"], r["training_time_s"]["mean"]
        h1, hm = base["return_on_human_effort"]["mean"], r["return_on_human_effort"]["mean"]
        out[m] = {
            "training_shorter_x": (t1 / tm) if t1 and tm else None,
            "rohe_ratio": (hm / h1) if h1 and hm is not None else None,
        }
    return out


def section(runs: list[dict]) -> list[str]:
    """The report's section on teams: a table per fleet size and rule, the ratios to one teacher."""
    if not runs:
        return []
    L = [
        "## Teams of teachers (interactive fleet learning's figures)",
        "",
        "M simulated teachers share the fleet, each its own process; the allocation rule decides who serves "
        "which request or robot (fleet/teacher/allocation.py). Labels: demonstrations + corrections. Teacher "
        "time: all teachers' together (what ROHE divides by); busy share: each teacher's busy time over the "
        "session, the mean over the team. Robot idle: simulated seconds a robot spent waiting with a request "
        "pending. Hard resets: episodes that ran into the episode cap; teacher-bound: those of them during "
        "which the teachers were at least 90 % busy. ROHE: completed episodes per teacher-minute.",
        "",
    ]
    for (n, alloc, seeds), by_m in rows(runs).items():
        L += [
            f"#### {n} robots, allocation {alloc}" + (f" ({seeds} seeds)" if seeds else ""),
            "",
            "| teachers | runs | " + " | ".join(h for _, h in COLUMNS) + " |",
            "|---|---|" + "---|" * len(COLUMNS),
        ]
        for m, r in by_m.items():
            L.append(f"| {m} | {r['n']} | " + " | ".join(_cell(r, name) for name, _ in COLUMNS) + " |")
        for m, x in ratios(by_m).items():
            t = "–" if x["training_shorter_x"] is None else f"{x['training_shorter_x']:.2f}x"
            h = "–" if x["rohe_ratio"] is None else f"{x['rohe_ratio']:.2f}"
            L.append("")
            L.append(
                f"- {m} teachers against 1: training time {t} shorter; ROHE ratio {h} "
                "(>= 1: no less return per unit of effort)."
            )
        L.append("")
    return L


def figures(out: Path, runs: list[dict]) -> list[tuple[str, Path]]:
    """One figure: each metric of ``FIGURES`` against the number of teachers, a line per fleet size and
    rule (mean over seeds, the spread as error bars)."""
    groups = rows(runs)
    if not groups or all(len(by) < 2 for by in groups.values()):
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (name, label) in zip(axes.flat, FIGURES):
        for (n, alloc, seeds), by_m in groups.items():
            ms = [m for m in by_m if by_m[m][name]["mean"] is not None]
            if not ms:
                continue
            ys = [by_m[m][name]["mean"] for m in ms]
            es = [by_m[m][name]["std"] or 0.0 for m in ms]
            name_ = f"{n} robots, {alloc}" + (f" @{seeds}" if seeds else "")
            ax.errorbar(ms, ys, yerr=es, marker="o", capsize=3, label=name_)
        ax.set_xlabel("teachers")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle("A team of teachers shares the fleet")
    fig.tight_layout()
    path = out / "teachers.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [("Teams of teachers: IFL's figures against the number of teachers", path)]
