"""The experiment's figures (matplotlib, PNG). Every function takes the plain data that
``aggregate`` computes and a path, draws one figure, and returns the path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from fleet.experiments.aggregate import LABELS, METRICS, group, mean_series, paper_value, share_with_k  # noqa: E402

DPI = 110


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def vs_robots(
    runs: list[dict],
    agg: dict,
    metric: str,
    path: Path,
    title: str,
    fit: bool = False,
    paper: bool = True,
    scale: float = 1.0,
    unit_label: str | None = None,
) -> Path:
    """One metric against the number of robots: every run as a dot, the mean over seeds with its
    standard deviation as a line, optionally the linear fit over all runs, and the papers' values."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    groups = group(runs)
    for i, (key, by_n) in enumerate(groups.items()):
        c = f"C{i % 10}"
        xs, ys = [], []
        for n, ss in by_n.items():
            for s in ss:
                v = METRICS[metric](s)
                if v is not None:
                    xs.append(n)
                    ys.append(v / scale)
                    ax.plot([n], [v / scale], "o", color=c, alpha=0.35, ms=4, mfc="none" if not s["learned"] else c)
        rows = agg[key]["by_robots"]
        ns = [int(n) for n in rows if rows[n][metric]["mean"] is not None]
        means = [rows[str(n)][metric]["mean"] / scale for n in ns]
        sds = [rows[str(n)][metric]["std"] / scale for n in ns]
        ax.errorbar(ns, means, yerr=sds, color=c, marker="s", capsize=3, label=key)
        if fit and len(set(ns)) >= 2:
            f = agg[key]["training_time_fit"]
            if f["slope"] is not None:
                lo, hi = min(ns), max(ns)
                r2 = "n/a" if f["r2"] is None else f"{f['r2']:.3f}"
                ax.plot(
                    [lo, hi],
                    [(f["slope"] * x + f["intercept"]) / scale for x in (lo, hi)],
                    "--",
                    color=c,
                    label=f"{key}: fit {f['slope'] / scale:.1f}/robot, R² = {r2}",
                )
        if paper:
            pol = agg[key]["variant"]["policy"]
            pts = [(n, paper_value(pol, n, metric)) for n in range(1, 31)]
            pts = [(n, v / scale) for n, v in pts if v is not None]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "*", color=c, ms=13, mec="k", label=f"paper ({pol})")
    ax.set_xlabel("number of robots")
    ax.set_ylabel(unit_label or LABELS[metric])
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def autonomy(series: dict[str, list[list[float]]], mean: list[list[float]], path: Path, title: str) -> Path:
    """Level of autonomy over training time (Fig. 5 / 3): one robot per seed, and the fleet's mean."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, (label, s) in enumerate(series.items()):
        ax.plot([p[0] / 60 for p in s], [100 * p[1] for p in s], color=f"C{i}", lw=1.2, label=label)
    if mean:
        ax.plot([p[0] / 60 for p in mean], [100 * p[1] for p in mean], "k--", lw=1, label="all robots, all seeds")
    ax.axhspan(80, 95, color="0.85", alpha=0.5, label="paper: 80-95 % after the first burst")
    ax.set_xlabel("training time (simulated min)")
    ax.set_ylabel("autonomous steps (%), sliding window")
    ax.set_ylim(-2, 102)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def simultaneous(runs: list[dict], path: Path, title: str) -> Path:
    """Share of time with k requests pending, per number of robots (Fig. 8 of 001), one panel per variant."""
    groups = group(runs)
    fig, axes = plt.subplots(1, len(groups), figsize=(4.8 * len(groups), 4.0), squeeze=False)
    for ax, (key, by_n) in zip(axes[0], groups.items()):
        ns = list(by_n)
        kmax = max((max(share_with_k(s), default=0) for ss in by_n.values() for s in ss), default=0)
        width = 0.8 / max(1, len(ns))
        for j, n in enumerate(ns):
            shares = [share_with_k(s) for s in by_n[n]]
            ys = [100 * sum(sh.get(k, 0.0) for sh in shares) / len(shares) for k in range(kmax + 1)]
            ax.bar([k + (j - (len(ns) - 1) / 2) * width for k in range(kmax + 1)], ys, width, label=f"{n} robots")
        ax.set_xticks(range(kmax + 1))
        ax.set_xlabel("requests pending at once")
        ax.set_ylabel("% of training time")
        ax.set_title(key, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def waiting_over_time(runs: list[dict], path: Path, title: str, bin_s: float = 300.0) -> Path:
    """Percentage of time a robot spends waiting, over training (Fig. 11 / 10): per variant and N,
    the mean over seeds, in bins of ``bin_s``."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    i = 0
    for key, by_n in group(runs).items():
        for n, ss in by_n.items():
            m = mean_series([coarse(s.get("waiting_over_time", []), bin_s) for s in ss], bin_s)
            if m:
                ax.plot(
                    [p[0] / 60 for p in m],
                    [100 * p[1] for p in m],
                    color=f"C{i % 10}",
                    marker=".",
                    label=f"{key}, {n} robots",
                )
                i += 1
    ax.set_xlabel("training time (simulated min)")
    ax.set_ylabel("% of time waiting for a demonstration")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    return _save(fig, path)


def coarse(series: list[list[float]], bin_s: float) -> list[list[float]]:
    """Merge a [[end of bin, fraction], ...] series into bins of ``bin_s`` (mean of the finer bins)."""
    out: dict[int, list[float]] = {}
    for t, y in series:
        out.setdefault(int((t - 1e-9) // bin_s), []).append(y)
    return [[(b + 1) * bin_s, sum(v) / len(v)] for b, v in sorted(out.items())]


def bars(
    agg: dict, keys: list[str], robots: int, metrics: list[str], path: Path, title: str, paper: bool = True
) -> Path:
    """Variants side by side at one fleet size (Fig. 11 of 001 for common vs individual): the mean
    over seeds with its standard deviation, the papers' value as a star where it exists."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.3 * len(metrics), 4.0), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for i, k in enumerate(keys):
            row = agg[k]["by_robots"].get(str(robots), {}).get(m)
            if not row or row["mean"] is None:
                continue
            ax.bar(i, row["mean"], yerr=row["std"], color=f"C{i % 10}", capsize=3)
            if paper:
                pv = paper_value(agg[k]["variant"]["policy"], robots, m)
                if pv is not None:
                    ax.plot([i], [pv], "*", color="k", ms=12, label="paper" if i == 0 else None)
        ax.set_xticks(range(len(keys)))
        ax.set_xticklabels(keys, rotation=30, ha="right", fontsize=7)
        ax.set_title(LABELS[m], fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"{title} ({robots} robots; star: the papers' value)")
    return _save(fig, path)


def tail(panels: dict[str, dict[str, list[int]]], path: Path, title: str) -> Path:
    """Requests per episode for each robot over training, one panel per run (the tail: how long each
    robot keeps asking after its first quiet episode)."""
    n = max(1, len(panels))
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 2.6 * n), squeeze=False, sharex=False)
    for ax, (label, per_robot) in zip(axes[:, 0], panels.items()):
        for i, (rid, row) in enumerate(sorted(per_robot.items())):
            ax.plot(range(len(row)), row, "-", lw=1.0, color=f"C{i % 10}", alpha=0.8, label=rid)
        ax.set_title(label, fontsize=9)
        ax.set_ylabel("requests")
        ax.grid(alpha=0.3)
        if len(per_robot) <= 10:
            ax.legend(fontsize=7, ncol=min(5, len(per_robot)), loc="upper right")
    axes[-1, 0].set_xlabel("episode")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)
