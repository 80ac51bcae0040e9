"""``flexmlfd record CONFIG --out FILE [--topics KE ...]``: the session recorder, on its own
(fleet/logs/recorder.py)."""

from __future__ import annotations

from pathlib import Path

from fleet.bus import zconfig
from fleet.cli.common import add_config, add_set, log_errors, warn_alone
from fleet.topology import SESSION_ID


def register(sub) -> None:
    r = sub.add_parser("record", help="record every message of a fleet to one MCAP file")
    add_config(r)
    r.add_argument("--out", required=True, help="the MCAP file to write")
    r.add_argument(
        "--topics",
        "--keys",
        dest="topics",
        nargs="+",
        metavar="KEYEXPR",
        help="the key expressions to record (default: the fleet's prefix/**); --keys is the old name",
    )
    r.add_argument("--id", default=SESSION_ID, help="the recorder's liveliness id")
    r.add_argument("--until-stop", action="store_true", help="exit after the clock's stop tick")
    r.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    r.add_argument(
        "--new-part",
        action="store_true",
        help="if --out exists, record into the first free OUT.<n>.mcap beside it (session.1.mcap, ...): "
        "a recorder started again on the same file (compose's restart policy) goes on there",
    )
    r.add_argument("--flush-s", type=float, default=0.5, help="close a chunk at least this often (s)")
    add_set(r)
    zconfig.add_arguments(r)
    r.set_defaults(func=main, bounded_exit=True)


@log_errors
def main(args) -> int:
    from fleet.config import load_config, parse_sets
    from fleet.launch.session_files import free_part
    from fleet.logs.reader import LogError
    from fleet.logs.recorder import check_key_exprs
    from fleet.logs.recorder import main as record

    out = Path(args.out)
    if args.new_part and args.force:
        raise LogError("--new-part and --force: choose one (go on in a new file, or overwrite --out)")
    if args.new_part:
        out = free_part(out)
    if out.exists() and not args.force:
        raise LogError(f"--out {out}: exists; pass --force to overwrite it, or --new-part to go on beside it")
    try:
        check_key_exprs(args.topics or [])
    except ValueError as exc:
        raise LogError(str(exc)) from None
    settings = zconfig.from_args(args)
    warn_alone(settings, "record")
    return record(
        load_config(args.config, parse_sets(args.set) or None),
        settings,
        str(out),
        args.topics,
        args.id,
        args.until_stop,
        args.flush_s,
    )
