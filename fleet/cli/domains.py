"""``flexmlfd domains``: the installed domains and where each comes from; ``flexmlfd new-domain NAME
--out DIR``: a pip-installable package for a domain of your own (fleet/domains/scaffold.py).

    flexmlfd domains
    flexmlfd domains --check          # also hold every shipped config to its domain (fleet.validate)
    flexmlfd new-domain light_seeking --out ./light-seeking && pip install -e ./light-seeking
"""

from __future__ import annotations

import sys
from pathlib import Path


def register(sub) -> None:
    d = sub.add_parser("domains", help="the installed domains (entry points of group flexmlfd.domains)")
    d.add_argument("--check", action="store_true", help="also validate every config each domain ships")
    d.set_defaults(func=list_domains)
    n = sub.add_parser("new-domain", help="write a pip-installable package for a domain of your own")
    n.add_argument("name", help="the domain's (and its package's) name, e.g. light_seeking")
    n.add_argument("--out", required=True, help="the folder to write the package into")
    n.add_argument("--force", action="store_true", help="write into a folder that is not empty")
    n.set_defaults(func=new_domain)


def list_domains(args) -> int:
    from fleet.config import ConfigError, load_config
    from fleet.domains import DomainError, installed, load_domain

    try:
        found = installed()
    except DomainError as exc:
        print(f"flexmlfd: {exc}", file=sys.stderr)
        return 2
    bad = 0
    for name, ep in sorted(found.items()):
        try:
            d = load_domain(name)
        except DomainError as exc:
            print(f"{name:<16} BROKEN: {exc}")
            bad += 1
            continue
        parts = [
            "world" if d.decl.world is not None else "no world (robots of its own)",
            "rules" if d.decl.rules is not None else "no rules (a person teaches it)",
        ]
        print(f"{name:<16} from {ep.origin}")
        if d.decl.description:
            print(f"{'':<16} {d.decl.description}")
        print(f"{'':<16} platforms: {', '.join(p.name for p in d.platforms)}; {'; '.join(parts)}")
        for cname, path in sorted(d.config_files().items()):
            status = ""
            if args.check:
                from fleet.validate import validate

                try:
                    validate(load_config(path), str(path))
                    status = "  ok"
                except (ConfigError, DomainError) as exc:
                    status = f"  FAILS: {str(exc).splitlines()[0]}"
                    bad += 1
            print(f"{'':<16} config {cname}: {path}{status}")
    return 1 if bad else 0


def new_domain(args) -> int:
    from fleet.domains.scaffold import ScaffoldError, write

    try:
        files = write(args.name, Path(args.out), args.force)
    except ScaffoldError as exc:
        print(f"flexmlfd: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(f"wrote {f}")
    print(
        f"next: pip install -e {args.out} && flexmlfd run {args.name} --robots 2 --out runs/{args.name}"
        " (docs/your-own-task.md)"
    )
    return 0
