"""Import a thing named by its path, ``pkg.module:Name`` or ``pkg.module.Name``: the one way a config
names code (a classifier, a domain, a selection rule). A leaf module: it imports nothing of ours."""

from __future__ import annotations

import importlib


class DottedPathError(ValueError):
    """A dotted path that cannot be imported; the message names the module or the attribute."""


def resolve_dotted(path: str):
    """Import ``pkg.module:Name`` (or ``pkg.module.Name``); DottedPathError if it cannot be found."""
    mod_name, sep, attr = path.partition(":")
    if not sep:
        mod_name, _, attr = path.rpartition(".")
    if not mod_name or not attr:
        raise DottedPathError(f"{path!r} is not a dotted path (expected pkg.module:Name or pkg.module.Name)")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise DottedPathError(f"cannot import module {mod_name!r} ({exc})") from None
    obj = mod
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise DottedPathError(f"module {mod_name!r} has no {attr!r}") from None
    return obj
