"""One experiment from plan to report: run what is not finished yet, then write OUT/results.json,
OUT/report.md and the figures from every finished run."""

from __future__ import annotations

import datetime as _dt
import json
import os
import subprocess
import time
from pathlib import Path

from fleet.config import load_config
from fleet.experiments import aggregate as A
from fleet.experiments import report as R
from fleet.experiments import runner
from fleet.experiments import teachers as T


def commit_of(root: Path) -> str:
    """The code's commit (FLEXMLFD_COMMIT if set: an experiment run from an exported copy of a commit)."""
    if os.environ.get("FLEXMLFD_COMMIT"):
        return os.environ["FLEXMLFD_COMMIT"]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        return (head + ("+local changes" if dirty else "")) or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def progress_bar(total: int, initial: int, desc: str):
    try:
        from tqdm import tqdm
    except ImportError:  # plain lines instead

        class _Plain:
            def __init__(self):
                self.n = initial

            def update(self, k=1):
                self.n += k
                print(f"{desc}: {self.n}/{total}", flush=True)

            def set_postfix_str(self, s):
                pass

            def close(self):
                pass

        return _Plain()
    return tqdm(total=total, initial=initial, desc=desc, unit="run", dynamic_ncols=True)


def run_experiment(
    kind: str, out: Path, specs: list[runner.RunSpec], jobs: int, command: str, report_only: bool = False, log=print
) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    runs_dir = out / "runs"
    done, todo = runner.split(specs, runs_dir)
    prev = json.loads((out / "results.json").read_text())["meta"] if (out / "results.json").exists() else {}
    t0 = time.monotonic()
    if todo and not report_only:
        log(
            f"{kind}: {len(specs)} runs, {len(done)} already finished, {len(todo)} to run, {jobs} at a time "
            f"(in {runs_dir})"
        )
        bar = progress_bar(len(specs), len(done), kind)

        def tick(o: runner.Outcome) -> None:
            bar.update(1)
            bar.set_postfix_str(f"{o.spec.name} {'ok' if o.ok else 'FAILED'} {o.wall_s:.0f} s")

        try:
            runner.execute(todo, runs_dir, jobs, progress=tick, log=log)
        finally:
            bar.close()
    elapsed = time.monotonic() - t0 if todo and not report_only else 0.0
    return write_outputs(kind, out, specs, jobs, command, prev, elapsed)


def write_outputs(
    kind: str, out: Path, specs: list[runner.RunSpec], jobs: int, command: str, prev: dict, elapsed: float
) -> dict:
    runs_dir = out / "runs"
    for spec in specs:  # a run finished before its fresh-episode evaluation was (interrupted, or older code)
        d = runs_dir / spec.name
        if runner.finished(d) and (d / "logs").is_dir():
            runner.evaluation(d, spec)  # kept in evaluation.json: computed once
    runs = runner.load(specs, runs_dir)
    missing = [s.name for s in specs if not runner.finished(runs_dir / s.name)]
    agg = A.aggregate(runs)
    cfg = load_config(specs[0].config, specs[0].overrides()) if specs else None
    invocations = list(prev.get("invocations", [])) + ([{"at": now(), "wall_s": round(elapsed, 1)}] if elapsed else [])
    meta = {
        "kind": kind,
        "command": command,
        "commit": commit_of(Path(__file__).resolve().parents[2]),
        "written": now(),
        "planned": len(specs),
        "finished": len(runs),
        "jobs": jobs if elapsed or "jobs" not in prev else prev["jobs"],  # --report-only runs nothing
        "cores": os.cpu_count(),
        "runs_wall_s": sum(s.get("wall_time_s", 0.0) for s in runs),
        "experiment_wall_s": sum(i["wall_s"] for i in invocations),
        "invocations": invocations,
        "max_training_s": cfg.clock.max_training_s if cfg else None,
        "tick_s": cfg.clock.tick_s if cfg else None,
        "classifier": cfg.policy.classifier if cfg else None,
        "clean_episodes": cfg.clock.clean_episodes if cfg else 1,
        "autonomy_after": cfg.teacher.autonomy_after if cfg else 0,
        "cba_after": cfg.teacher.cba_after if cfg else 0,
        "config": specs[0].config if specs else None,
        "sets": dict(specs[0].sets) if specs else {},
    }
    figures = make_figures(kind, out, runs, agg, runs_dir) if runs else {}
    slim = [{k: v for k, v in s.items() if k not in ("autonomy", "waiting_over_time")} for s in runs]
    results = {
        "meta": meta,
        "runs": slim,
        "aggregates": agg,
        "figures": figures,
        "papers": {p: {str(n): v for n, v in d.items()} for p, d in A.PAPER.items()},
        "series": {
            s["run"]: {"autonomy": s.get("autonomy"), "waiting_over_time": s.get("waiting_over_time")} for s in runs
        },
    }
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "report.md").write_text(R.write(meta, runs, agg, figures, missing))
    return results


def now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")


def pick_autonomy_runs(runs: list[dict]) -> list[dict]:
    """The runs of Fig. 5: five robots (or the size nearest to five) of the first variant."""
    if not runs:
        return []
    groups = A.group(runs)
    key = next(iter(groups))
    by_n = groups[key]
    n = min(by_n, key=lambda n: (abs(n - 5), -n))
    return by_n[n]


def make_figures(kind: str, out: Path, runs: list[dict], agg: dict, runs_dir: Path) -> dict[str, str]:
    """Every figure the finished runs support, drawn into ``out``: title -> file name, in the report's order."""
    from fleet.experiments import plots as P

    figs = [
        *autonomy_figure(out, runs, runs_dir),
        *scaling_figures(out, runs, agg),
        *tail_figure(out, runs, runs_dir),
        (
            "Distribution of the number of simultaneous requests (Fig. 8 of 001)",
            P.simultaneous(runs, out / "simultaneous.png", "time with k requests pending"),
        ),
        (
            "Percentage of time a robot spends waiting, over training (Fig. 11 / 10)",
            P.waiting_over_time(runs, out / "waiting_over_time.png", "waiting for a demonstration"),
        ),
        *variant_figures(kind, out, runs, agg),
        *(T.figures(out, runs) if kind == "teachers" or any(s.get("teacher_count", 1) > 1 for s in runs) else []),
    ]
    return {title: path.name for title, path in figs}


def autonomy_figure(out: Path, runs: list[dict], runs_dir: Path) -> list[tuple[str, Path]]:
    """One robot's level of autonomy over training, and the mean over the runs picked for it."""
    from fleet.experiments import plots as P

    sel = pick_autonomy_runs(runs)
    if not sel:
        return []
    series = {}
    for s in sel:
        ex = runner.extras(runs_dir / s["run"])
        r1 = sorted(ex["autonomy_per_robot"])[0]
        series[f"{r1}, seed {s['seed']}"] = ex["autonomy_per_robot"][r1]
    step = 30.0
    mean = A.mean_series([s.get("autonomy", []) for s in sel], step)
    return [
        (
            "Level of autonomy of one robot over training (Fig. 5 of 000 / Fig. 3 of 001)",
            P.autonomy(
                series,
                mean,
                out / "autonomy.png",
                f"autonomy, {sel[0]['robots']} robots, {A.variant_key(sel[0]['variant'])}",
            ),
        )
    ]


def scaling_figures(out: Path, runs: list[dict], agg: dict) -> list[tuple[str, Path]]:
    """The papers' figures against the number of robots (when the runs have more than one fleet size)."""
    from fleet.experiments import plots as P

    if len({s["robots"] for s in runs}) <= 1:
        return []
    return [
        (
            "Training time vs number of robots, linear fit (Fig. 6 / 6)",
            P.vs_robots(
                runs,
                agg,
                "training_time_s",
                out / "training_time.png",
                "total training time",
                fit=True,
                scale=60.0,
                unit_label="training time (simulated min)",
            ),
        ),
        (
            "Demonstrations per robot vs number of robots (Fig. 7 / 4)",
            P.vs_robots(runs, agg, "demonstrations_per_robot", out / "demos_per_robot.png", "demonstrations per robot"),
        ),
        (
            "Total demonstrations vs number of robots (Fig. 8 / 5)",
            P.vs_robots(runs, agg, "demonstrations_total", out / "demos_total.png", "total demonstrations"),
        ),
        (
            "Attention demand: longest continuous request period (Fig. 9 / 7)",
            P.vs_robots(runs, agg, "longest_request_period_s", out / "attention.png", "attention demand"),
        ),
        (
            "Mean demonstration delay vs number of robots (Fig. 10 / 9)",
            P.vs_robots(runs, agg, "mean_wait_s", out / "delay.png", "mean demonstration delay"),
        ),
        (
            "Return on human effort vs number of robots",
            P.vs_robots(runs, agg, "return_on_human_effort", out / "rohe.png", "return on human effort", paper=False),
        ),
    ]


def tail_figure(out: Path, runs: list[dict], runs_dir: Path) -> list[tuple[str, Path]]:
    """Requests per episode of each robot over training: the largest fleet of each variant, its first seed."""
    from fleet.experiments import plots as P

    panels = {}
    for key, by_n in A.group(runs).items():
        n = max(by_n)
        s = min(by_n[n], key=lambda s: s["seed"])
        per = runner.extras(runs_dir / s["run"]).get("requests_per_episode")
        if per:
            panels[f"{key}, {n} robots, seed {s['seed']}"] = per
    if not panels:
        return []
    return [
        (
            "Requests per episode for each robot over training (the tail)",
            P.tail(panels, out / "tail.png", "requests per episode, each robot"),
        )
    ]


def variant_figures(kind: str, out: Path, runs: list[dict], agg: dict) -> list[tuple[str, Path]]:
    """The variants side by side at the largest fleet size (when there is more than one variant)."""
    from fleet.experiments import plots as P

    keys = list(agg)
    if len(keys) <= 1:
        return []
    n = max({s["robots"] for s in runs})
    both = [k for k in keys if str(n) in agg[k]["by_robots"]]
    pols = {agg[k]["variant"]["policy"] for k in both}
    name = (
        "common_vs_individual.png"
        if pols == {"common", "individual"} and kind == "common-vs-individual"
        else "variants.png"
    )
    title = "Common vs individual policies (Fig. 11 of 001)" if name.startswith("common") else "Variants compared"
    return [
        (
            f"{title}, {n} robots",
            P.bars(
                agg,
                both,
                n,
                ["training_time_s", "demonstrations_total", "longest_request_period_s", "mean_wait_s"],
                out / name,
                title,
            ),
        ),
        (
            f"Return on human effort, {n} robots",
            P.bars(
                agg,
                both,
                n,
                ["teacher_time_s", "return_on_human_effort"],
                out / "rohe_bars.png",
                "return on human effort",
            ),
        ),
    ]
