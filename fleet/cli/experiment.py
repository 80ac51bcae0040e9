"""``flexmlfd experiment``: the papers' evaluation, rerun.

    flexmlfd experiment scalability --robots 1,3,5,7 --seeds 3 --out exp/scal
    flexmlfd experiment scalability --robots 1,3,5,7 --seeds 3 --policy common --selection fifo,settle_most \\
        --out exp/sel
    flexmlfd experiment common-vs-individual --robots 7 --seeds both:3 --out exp/cvi
    flexmlfd experiment teachers --robots 100 --teachers 1,2,5,10 --out exp/team   # IFL's figures (ROHE, idle)

--seeds names the seeds (``fleet.experiments.seeds``): tune (1-10, where choices are made), heldout
(101-110, never tuned on), both, NAME:K for the first K of a set, a list, or a count from --first-seed.
The report keeps the tuning and held-out seeds apart, side by side.

Every run is a real ``flexmlfd run`` in OUT/runs/<run>/ (its MCAP logs kept there); runs go in
parallel (--jobs); an interrupted experiment resumes from its finished runs. Writes OUT/results.json,
OUT/report.md and the figures as PNG.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

# the teacher closer to a person, as --teacher-model person sets it (each can be changed with --set)
PERSON = {
    "teacher.response": "lognormal",
    "teacher.response_sigma": 0.5,
    "teacher.switch_cost_s": 1.0,
    "teacher.miss_probability": 0.1,
}


def _ints(text: str) -> list[int]:
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a comma-separated list of integers, e.g. 1,3,5,7") from None
    if not out or any(n < 1 for n in out):
        raise argparse.ArgumentTypeError(f"{text!r}: every number of robots must be at least 1")
    return out


def _floats(text: str) -> list[float]:
    try:
        out = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give seconds, or a comma-separated list of them") from None
    if any(x < 0 for x in out):
        raise argparse.ArgumentTypeError(f"{text!r}: a stagger cannot be negative")
    return out or [0.0]


def _names(choices: list[str] | None = None):
    def parse(text: str) -> list[str]:
        out = [x.strip() for x in text.split(",") if x.strip()]
        bad = [x for x in out if choices and x not in choices]
        if bad or not out:
            raise argparse.ArgumentTypeError(f"{text!r}: choose from {', '.join(choices or [])}")
        return out

    return parse


def _set(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"{text!r}: give KEY=VALUE, e.g. teacher.demo_response_s=3")
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


def _plan_arguments(p, name: str, selections) -> None:
    """Which runs the experiment plans: fleet sizes, seeds and the variants to compare."""
    p.add_argument(
        "--robots",
        type=_ints,
        default={"scalability": [1, 3, 5, 7], "teachers": [100]}.get(name, [7]),
        help="fleet sizes, comma-separated (default 1,3,5,7; common-vs-individual: 7; teachers: 100)",
    )
    if name == "teachers":
        from fleet.teacher.allocation import ALLOCATIONS

        p.add_argument(
            "--teachers",
            type=_ints,
            default=[1, 2, 5, 10],
            help="team sizes to compare, comma-separated (default 1,2,5,10): M simulated teachers share the fleet",
        )
        p.add_argument(
            "--allocation",
            type=_names(sorted(ALLOCATIONS)),
            default=["shared"],
            help=f"who serves which request: {', '.join(sorted(ALLOCATIONS))}, or a list to compare",
        )
    p.add_argument(
        "--seeds",
        default="3",
        help="tune (seeds 1-10), heldout (101-110), both, NAME:K (the first K of a set, e.g. both:3), "
        "a list (1,2,101), or a count N: N seeds from --first-seed (default 3: seeds 1-3). Tuning and "
        "held-out seeds are reported side by side, never pooled",
    )
    p.add_argument("--first-seed", type=int, default=1, help="with a count of seeds: the first (default 1)")
    if name in ("scalability", "teachers"):
        p.add_argument(
            "--policy",
            type=_names(["individual", "common"]),
            default=["individual"],
            help="individual | common (or both: individual,common)",
        )
    p.add_argument(
        "--selection",
        type=_names(sorted(selections)),
        default=["fifo"],
        help=f"f(D), or a comma-separated list to compare: {', '.join(sorted(selections))}",
    )
    p.add_argument(
        "--stagger",
        type=_floats,
        default=[0.0],
        help="robot k starts k x SECONDS later (simulated); a list compares several",
    )
    p.add_argument(
        "--features",
        type=_names(["nr", "capacity-bool"]),
        default=None,
        help="nr: robots-at-beacon counts b_nr; capacity-bool: boolean 'beacon full' (the papers' "
        "proposal); a list compares them (default: what the config has)",
    )
    p.add_argument(
        "--teacher-model",
        choices=["oracle", "person"],
        default="oracle",
        help="person: lognormal response times, a switch cost, missed wrong actions "
        f"({', '.join(f'{k}={v}' for k, v in PERSON.items())}; change with --set)",
    )


def _run_arguments(p) -> None:
    """How the planned runs are made: overrides, config, jobs, the output folder."""
    p.add_argument(
        "--set",
        type=_set,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a config override for every run, e.g. clock.max_training_s=3600 (repeatable)",
    )
    p.add_argument("--config", default=None, help="the task config (default fleet/configs/beacon_homing.toml)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs at a time (default: cores)")
    p.add_argument("--out", required=True, help="the experiment's folder (runs/, results.json, report.md)")
    p.add_argument(
        "--report-only",
        action="store_true",
        help="write results.json, report.md and the plots from the finished runs; run nothing",
    )


def register(sub) -> None:
    from fleet.teacher.selection import SELECTIONS

    e = sub.add_parser("experiment", help="rerun the papers' evaluation: many runs, results.json, report.md, plots")
    esub = e.add_subparsers(dest="experiment", required=True)
    for name, help_ in (
        ("scalability", "1, 3, 5, 7 robots (or any list) x seeds: Figs. 5-11 of the papers"),
        ("common-vs-individual", "the same fleet with individual and with a common policy"),
        ("teachers", "a team of 1, 2, 5, 10 teachers (or any list) shares the fleet: IFL's figures (ROHE, idle time)"),
    ):
        p = esub.add_parser(name, help=help_)
        _plan_arguments(p, name, SELECTIONS)
        _run_arguments(p)
        p.set_defaults(func=main)


def _valid(specs) -> bool:
    """Whether every distinct configuration of the plan is valid; the first bad one is said on stderr."""
    from fleet.config import ConfigError, load_config
    from fleet.validate import validate

    # every distinct configuration is validated before anything starts
    seen = set()
    for s in specs:
        key = (s.robots, s.policy, s.selection, s.stagger, s.features, s.teachers, s.allocation)
        if key in seen:
            continue
        seen.add(key)
        try:
            validate(load_config(s.config, s.overrides()), s.config)
        except ConfigError as exc:
            print(f"flexmlfd: bad config for run {s.name}:\n{exc}", file=sys.stderr)
            return False
    return True


def main(args) -> int:
    from fleet.config import config_path
    from fleet.experiments import runner, study
    from fleet.experiments import seeds as seed_sets

    config = str(config_path(args.config).resolve()) if args.config else str(runner.DEFAULT_CONFIG)
    sets = dict(PERSON) if args.teacher_model == "person" else {}
    sets.update(dict(args.set))
    policies = args.policy if args.experiment in ("scalability", "teachers") else ["individual", "common"]
    try:
        seeds = seed_sets.parse(args.seeds, args.first_seed)
    except ValueError as exc:
        print(f"flexmlfd: {exc}", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print("flexmlfd: --jobs must be at least 1", file=sys.stderr)
        return 2
    features = args.features or [runner.config_features(config)]  # default: what the config has
    specs = runner.plan(
        args.robots,
        seeds,
        policies,
        args.selection,
        args.stagger,
        features,
        config,
        sets,
        args.teacher_model,
        args.first_seed,
        getattr(args, "teachers", None),
        getattr(args, "allocation", None),
    )
    if not _valid(specs):
        return 2
    command = (
        "flexmlfd " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv[1:2] == ["experiment"]
        else f"flexmlfd experiment {args.experiment} ..."
    )
    try:
        res = study.run_experiment(
            args.experiment,
            Path(args.out),
            specs,
            args.jobs,
            command,
            report_only=args.report_only,
            log=lambda m: print(m, file=sys.stderr),
        )
    except KeyboardInterrupt:
        print("flexmlfd: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    m = res["meta"]
    print(
        f"{m['finished']}/{m['planned']} runs finished; {Path(args.out) / 'report.md'}, "
        f"{Path(args.out) / 'results.json'}, {len(res['figures'])} figures"
    )
    return 0 if m["finished"] == m["planned"] else 1
