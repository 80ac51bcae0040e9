"""Plan, run and collect an experiment's runs.

Every run is a real ``fleet.launch.launcher.run`` (its own policy service, robots, LCIs, teacher and clock
processes over Zenoh) in its own folder ``OUT/runs/<name>/``, started as a child process
(``python -m fleet.experiments.worker``) so runs go in parallel and one run's failure is only that
run's. A run is finished when its summary.json exists; an interrupted experiment skips those, and
starts an unfinished run again from scratch (a lockstep run is deterministic, so it gives what it
would have given; resuming from its half-written logs would not).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

from fleet import metrics
from fleet.config import SHIPPED
from fleet.experiments import seeds as seed_sets

DEFAULT_CONFIG = SHIPPED / "beacon_homing.toml"


@dataclass(frozen=True)
class RunSpec:
    robots: int
    seed: int
    policy: str = "individual"
    selection: str = "fifo"
    stagger: float = 0.0
    features: str = "capacity-bool"  # capacity-bool (B_full, as the shipped config) | nr (b_nr counts)
    teacher: str = "oracle"  # oracle | person (the person model of the teacher table, from --set)
    config: str = str(DEFAULT_CONFIG)
    sets: tuple[tuple[str, object], ...] = field(default_factory=tuple)  # extra dotted overrides
    teachers: int = 1  # teachers sharing the fleet (teacher.count)
    allocation: str = "shared"  # who of them serves which request (teacher.allocation)

    @property
    def variant(self) -> dict:
        """What the run is grouped by in a report: the variant and its seed set (tuning and held-out
        seeds are reported apart, never pooled: ``fleet.experiments.seeds``)."""
        return {
            "policy": self.policy,
            "features": self.features,
            "selection": self.selection,
            "stagger": self.stagger,
            "teacher": self.teacher,
            "seeds": seed_sets.set_of(self.seed),
            **({"teachers": self.teachers, "allocation": self.allocation} if self.team else {}),
        }

    @property
    def team(self) -> bool:
        """Several teachers, or a rule other than the shared queue (a variant of its own)."""
        return self.teachers != 1 or self.allocation != "shared"

    @property
    def name(self) -> str:
        parts = [self.policy, self.features, self.selection]
        if self.stagger:
            parts.append(f"stagger{self.stagger:g}")
        if self.teacher != "oracle":
            parts.append(self.teacher)
        if self.team:
            parts.append(f"t{self.teachers}-{self.allocation.rsplit('.', 1)[-1].rsplit(':', 1)[-1]}")
        return "-".join(parts) + f"-n{self.robots:02d}-seed{self.seed}"

    def overrides(self) -> dict:
        """The dotted overrides this run gives ``load_config``."""
        o = {
            "robots.count": self.robots,
            "policy.mode": self.policy,
            "fleet.seed": self.seed,
            "teacher.selection": self.selection,
        }
        if self.stagger:
            o["robots.stagger_s"] = self.stagger
        if self.team:
            o["teacher.count"] = self.teachers
            o["teacher.allocation"] = self.allocation
        feats = features_for(self.config, self.features, self.robots)
        if feats is not None:
            o["features"] = feats
        o.update(dict(self.sets))
        return o

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> RunSpec:
        d = json.loads(text)
        d["sets"] = tuple(tuple(x) for x in d.get("sets", ()))
        return cls(**d)


def config_features(config: str) -> str:
    """Which kind of calculated beacon features a config has: nr (B<b>_nr counts) or capacity-bool (B<b>_full)."""
    names = [f["name"] for f in tomllib.loads(Path(config).read_text()).get("features", [])]
    return (
        "capacity-bool"
        if any(n.endswith("_full") for n in names) and not any(n.endswith("_nr") for n in names)
        else "nr"
    )


def features_for(config: str, kind: str, robots: int) -> list[dict] | None:
    """The config's feature list for ``kind``: nr has b_nr (B<b>_full of the config replaced by B<b>_nr; a
    range narrower than N-1 widened, so more than 7 robots stay in range); capacity-bool has the boolean
    B<b>_full ("beacon full", the paper's proposal) in place of each B<b>_nr. None: the config's list as it is."""
    if kind not in ("nr", "capacity-bool"):
        raise ValueError(f"--features {kind!r}: choose nr or capacity-bool")
    raw = tomllib.loads(Path(config).read_text())
    feats = [dict(f) for f in raw.get("features", [])]
    changed = False
    out = []
    for f in feats:
        name = f["name"]
        if name.endswith("_nr") and kind == "capacity-bool":
            out.append({"name": name[:-3] + "_full", "kind": "calculated", "type": "bool", "min": 0.0, "max": 1.0})
            changed = True
            continue
        if name.endswith("_full") and kind == "nr":
            f = {"name": name[:-5] + "_nr", "kind": "calculated", "type": "discrete", "min": 0.0, "max": 6.0}
            changed = True
        if f["name"].endswith("_nr") and f.get("max", 0) < robots - 1:
            f["max"] = float(robots - 1)
            changed = True
        out.append(f)
    return out if changed else None


def plan(
    robots: list[int],
    seeds: int | list[int],
    policies: list[str],
    selections: list[str],
    staggers: list[float],
    features: list[str],
    config: str = str(DEFAULT_CONFIG),
    sets: dict | None = None,
    teacher: str = "oracle",
    first_seed: int = 1,
    teachers: list[int] | None = None,
    allocations: list[str] | None = None,
) -> list[RunSpec]:
    """Every run: policies x features x selections x staggers x allocations x teachers x robots x seeds.
    ``seeds``: the seeds (``fleet.experiments.seeds.parse``), or a count of them from ``first_seed``;
    ``teachers``: team sizes (default one teacher), ``allocations``: their rules (default the shared queue;
    one teacher is planned once whatever the rules, as the rule only splits work between teachers)."""
    st = tuple(sorted((sets or {}).items()))
    seeds = list(range(first_seed, first_seed + seeds)) if isinstance(seeds, int) else list(seeds)
    teams = [(m, "shared" if m == 1 else a) for a in (allocations or ["shared"]) for m in (teachers or [1])]
    teams = list(dict.fromkeys(teams))  # one teacher once
    return [
        RunSpec(n, seed, p, sel, stg, feat, teacher, config, st, m, alloc)
        for p in policies
        for feat in features
        for sel in selections
        for stg in staggers
        for m, alloc in teams
        for n in robots
        for seed in seeds
    ]


def finished(run_dir: Path) -> bool:
    """A summary that is not of an interrupted session (the launcher writes one then too, marked)."""
    f = run_dir / "summary.json"
    return f.exists() and "interrupted" not in json.loads(f.read_text())


def split(specs: list[RunSpec], runs_dir: Path) -> tuple[list[RunSpec], list[RunSpec]]:
    """(finished, to do)."""
    done = [s for s in specs if finished(runs_dir / s.name)]
    return done, [s for s in specs if not finished(runs_dir / s.name)]


def cost(s: RunSpec) -> float:
    """A rough wall-time guess, to start the longest runs first (better packing over the jobs)."""
    return s.robots**2 * (4.0 if s.policy == "individual" else 1.0) / max(1, s.teachers) ** 0.5


# --------------------------------------------------------------------------------------------------
@dataclass
class Outcome:
    spec: RunSpec
    ok: bool
    wall_s: float
    error: str = ""


def prepare(spec: RunSpec, runs_dir: Path) -> Path:
    """A clean folder for a run that is not finished (a half-done one is started again from scratch)."""
    d = runs_dir / spec.name
    if finished(d):
        raise ValueError(f"run {spec.name} is finished; it is not run again")
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    (d / "spec.json").write_text(spec.to_json())
    return d


def _start(spec: RunSpec, runs_dir: Path, env: dict) -> subprocess.Popen:
    d = prepare(spec, runs_dir)
    logf = open(d / "run.log", "wb")
    p = subprocess.Popen(
        [sys.executable, "-m", "fleet.experiments.worker", str(d / "spec.json"), str(d)],
        stdout=logf,
        stderr=subprocess.STDOUT,
        env=env,
        cwd=os.getcwd(),
    )
    logf.close()
    return p


def execute(todo: list[RunSpec], runs_dir: Path, jobs: int, progress=None, log=print) -> list[Outcome]:
    """Run ``todo`` with at most ``jobs`` at a time; ``progress`` is called with each outcome.
    Ctrl-C (or SIGTERM) stops the runs in flight cleanly; finished runs stay finished."""
    runs_dir.mkdir(parents=True, exist_ok=True)
    queue = sorted(todo, key=cost, reverse=True)
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    running: dict[subprocess.Popen, tuple[RunSpec, float]] = {}
    out: list[Outcome] = []
    old_term = signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    try:
        while queue or running:
            while queue and len(running) < max(1, jobs):
                spec = queue.pop(0)
                running[_start(spec, runs_dir, env)] = (spec, time.monotonic())
            time.sleep(0.5)
            for p in [p for p in running if p.poll() is not None]:
                spec, t0 = running.pop(p)
                ok = p.returncode == 0 and finished(runs_dir / spec.name)
                err = "" if ok else f"exit {p.returncode}; see {runs_dir / spec.name / 'run.log'}"
                o = Outcome(spec, ok, time.monotonic() - t0, err)
                out.append(o)
                if not ok:
                    log(f"run {spec.name} failed: {err}")
                if progress:
                    progress(o)
    except KeyboardInterrupt:
        log(f"interrupted: stopping {len(running)} run(s) in flight; finished runs are kept")
        for p in running:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)  # the launcher stops its processes on KeyboardInterrupt
        for p in running:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        raise
    finally:
        signal.signal(signal.SIGTERM, old_term)
    return out


# --------------------------------------------------------------------------------------------------
def extras(run_dir: Path, window_s: float = 30.0) -> dict:
    """Per-robot autonomy over time (Fig. 5 shows one robot), computed from the run's events.jsonl
    once and kept in extras.json beside the summary."""
    p = run_dir / "extras.json"
    if p.exists():
        return json.loads(p.read_text())
    s = json.loads((run_dir / "summary.json").read_text())
    eps = json.loads((run_dir / "episodes.json").read_text())
    recs = metrics.read_records(run_dir / "events.jsonl")  # also of a run an older version made
    robots = sorted(s["demonstrations_per_robot"])
    tick_s = eps["tick_s"]
    e = {
        "autonomy_per_robot": {
            r: metrics.autonomy_series(recs, tick_s, window_s, every_s=window_s, robot=r) for r in robots
        },
        "requests_per_episode": metrics.requests_per_episode(recs),
    }
    p.write_text(json.dumps(e))
    return e


EVAL_EPISODES = 20  # fresh episodes every study run's learned policies are judged on
EVAL_SEED_OFFSET = 1000  # their seed: the run's seed + this (not an episode the run trained on)


def evaluation(run_dir: Path, spec: RunSpec, episodes: int = EVAL_EPISODES) -> dict:
    """The run's learned policies (fitted from its demonstration logs, as ``flexmlfd evaluate
    --from-logs``) in ``episodes`` fresh episodes, every robot autonomous, no teacher; kept in
    evaluation.json beside the summary."""
    from fleet.config import load_config
    from fleet.inproc.offline import evaluate, fit_from_logs

    p = run_dir / "evaluation.json"
    if p.exists():
        return json.loads(p.read_text())
    cfg = load_config(spec.config, spec.overrides())
    bundle = fit_from_logs([str(run_dir / cfg.log.dir)], spec.policy)
    r = evaluate(cfg, bundle, episodes, spec.seed + EVAL_SEED_OFFSET)
    r.pop("per_episode", None)
    p.write_text(json.dumps(r, indent=1))
    return r


def load(specs: list[RunSpec], runs_dir: Path) -> list[dict]:
    """The summaries of the finished runs among ``specs``, each with its variant and run folder."""
    out = []
    for spec in specs:
        d = runs_dir / spec.name
        if not finished(d):
            continue
        s = json.loads((d / "summary.json").read_text())
        s["variant"] = spec.variant
        s["run"] = spec.name
        tj = d / "teacher-sim.json"
        if tj.exists():
            s["teacher"] = json.loads(tj.read_text())
        ev = d / "evaluation.json"
        if ev.exists():
            s["evaluation"] = json.loads(ev.read_text())
        out.append(s)
    return out
