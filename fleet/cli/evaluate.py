"""``flexmlfd evaluate CONFIG --from-logs DIR [--policy common|individual] --episodes 20 --seed S``: fresh
episodes in autonomous mode with policies from logs, no teacher (fleet/inproc/offline.py)."""

from __future__ import annotations

import json
from pathlib import Path

from fleet.cli.common import add_config, log_errors


def register(sub) -> None:
    e = sub.add_parser("evaluate", help="fresh episodes in autonomous mode with policies from logs, no teacher")
    add_config(e)
    e.add_argument("--robots", type=int, help="fleet size (robots.count; default: the config's)")
    src = e.add_mutually_exclusive_group(required=True)
    src.add_argument("--from-logs", nargs="+", metavar="DIR", help="demonstration logs (directories or files)")
    src.add_argument("--policy-file", help="a joblib file written by `flexmlfd policy fit`")
    e.add_argument("--policy", choices=["individual", "common"], help="how to use the logs (default: config)")
    e.add_argument("--classifier", help="dotted path of the classifier to fit (default: the config's)")
    e.add_argument("--first", type=int, help="with --from-logs: only the first N records of each log")
    e.add_argument("--episodes", type=int, default=20, help="fresh episodes (default 20)")
    e.add_argument("--seed", type=int, default=None, help="world seed (default: the config's + 1000)")
    e.add_argument("--max-episode-s", type=float, help="episode time limit (simulated s; default: the config's)")
    e.add_argument("--json", action="store_true", help="print the report as JSON")
    e.add_argument("--out", help="also write the report as JSON here")
    e.set_defaults(func=main)


@log_errors
def main(args) -> int:
    from fleet.config import load_config
    from fleet.inproc.offline import evaluate, fit_from_logs, format_report, load
    from fleet.launch.launcher import overrides_from
    from fleet.logs.reader import LogError
    from fleet.validate import validate

    extra = {"clock.max_episode_s": args.max_episode_s} if args.max_episode_s else {}
    cfg = load_config(args.config, overrides_from(args.robots, args.policy, None, None, extra))
    validate(cfg, args.config)
    if args.policy_file:
        b = load(args.policy_file)
        if args.policy and args.policy != b.mode:
            raise LogError(f"--policy {args.policy}: {args.policy_file} holds {b.mode} policies")
    else:
        b = fit_from_logs(args.from_logs, cfg.policy.mode, args.classifier, first=args.first)
    seed = args.seed if args.seed is not None else cfg.fleet.seed + 1000
    r = evaluate(cfg, b, args.episodes, seed)
    if args.out:
        Path(args.out).write_text(json.dumps(r, indent=1))
    print(json.dumps(r, indent=1) if args.json else format_report(r))
    return 0
