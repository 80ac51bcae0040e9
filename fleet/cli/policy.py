"""``flexmlfd policy fit LOGS... --policy individual|common [--classifier DOTTED] --out p.joblib``:
policies from LCI demonstration logs (fleet/inproc/offline.py)."""

from __future__ import annotations

import json
import sys

from fleet.cli.common import log_errors


def register(sub) -> None:
    po = sub.add_parser("policy", help="policies from demonstration logs")
    ps = po.add_subparsers(dest="policy_cmd", required=True)
    f = ps.add_parser("fit", help="fit individual or common policies from LCI demonstration logs")
    f.add_argument("logs", nargs="+", help="OUT/logs/*.mcap files or directories of them")
    f.add_argument(
        "--policy",
        choices=["individual", "common"],
        required=True,
        help="one policy per robot, or one for all the logs",
    )
    f.add_argument("--classifier", help="dotted path of a classifier with predict_proba (default: the logs' config)")
    f.add_argument("--params", help="classifier parameters as JSON (default: the config's, for its classifier)")
    f.add_argument("--first", type=int, help="only the first N demonstrations and corrections of each log")
    f.add_argument("--out", required=True, help="joblib file to write")
    po.set_defaults(func=main)


@log_errors
def main(args) -> int:
    from fleet.inproc.offline import fit_from_logs, save

    b = fit_from_logs(args.logs, args.policy, args.classifier, _params(args.params), args.first)
    save(b, args.out)
    for pid, c in b.counts.items():
        print(
            f"{pid}: {c['points']} points ({c['demonstrations']} demonstrations, {c['corrections']} corrections, "
            f"{c['undone']} undone left out) from {', '.join(c['robots'])}"
        )
    print(f"wrote {args.out} ({b.mode}, {b.classifier})", file=sys.stderr)
    return 0


def _params(text: str | None):
    from fleet.logs.reader import LogError

    if text is None:
        return None
    try:
        v = json.loads(text)
    except ValueError as exc:
        raise LogError(f"--params {text!r}: not JSON ({exc})") from None
    if not isinstance(v, dict):
        raise LogError(f"--params {text!r}: give a JSON object of parameters")
    return v
