"""Domains as plug-ins: found by entry point (group ``flexmlfd.domains``) or named by dotted path.

    from fleet.domains import load_domain
    d = load_domain("beacon_homing")         # an installed domain, by its entry point's name
    d = load_domain("light_seeking.domain:DOMAIN")   # or by dotted path, as ``fleet.task`` may say
    d.world(), d.rules(), d.platform("wheeled"), d.config_files()

Every process finds the same plug-ins, because they are installed packages (their entry points are
in the environment's metadata), not something a parent registered in memory. The interface a plug-in
must meet is ``fleet.domains.interface``; ``fleet.domains.check`` holds a config and its domain to it.
This module imports no world, no rules and no config: only the declarations.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import metadata, resources
from pathlib import Path

from fleet.domains.interface import Domain, Platform
from fleet.dotted import DottedPathError, resolve_dotted

GROUP = "flexmlfd.domains"


class DomainError(ValueError):
    """A domain that cannot be found or does not meet its interface; the message names the plug-in."""


class ContractError(RuntimeError):
    """A robot broke the contract at run time (a value outside its declared range): a restart would
    not change it, so its process exits with ``CONTRACT_EXIT`` and ``run`` stops with this line."""


CONTRACT_EXIT = 4


@dataclass(frozen=True)
class Installed:
    """An entry point of group ``flexmlfd.domains``, not yet loaded."""

    name: str
    value: str  # "pkg.module:DOMAIN"
    dist: str  # the installed package that declares it
    version: str

    @property
    def origin(self) -> str:
        return f"{self.dist} {self.version} ({self.value})"


def installed() -> dict[str, Installed]:
    """The installed domains by name. Two packages declaring one name: DomainError naming both."""
    out: dict[str, Installed] = {}
    for ep in metadata.entry_points(group=GROUP):
        dist = getattr(ep, "dist", None)
        found = Installed(ep.name, ep.value, dist.name if dist else "?", dist.version if dist else "?")
        if ep.name in out and out[ep.name].value != ep.value:
            raise DomainError(
                f"domain {ep.name!r} is declared twice: by {out[ep.name].origin} and by {found.origin}; "
                "uninstall one of them"
            )
        out[ep.name] = found
    return out


def _lazy(ref, what: str, where: str):
    """A plug-in part given as an object, a class (instantiated with no arguments) or a "module:attr"."""
    if ref is None:
        return None
    if isinstance(ref, str):
        try:
            ref = resolve_dotted(ref)
        except DottedPathError as exc:
            raise DomainError(f"{where}: {what} = {ref!r}: {exc}") from None
    if isinstance(ref, type):
        try:
            ref = ref()
        except TypeError as exc:
            raise DomainError(f"{where}: {what} {ref.__name__} cannot be made with no arguments: {exc}") from None
    return ref


class LoadedDomain:
    """A domain's declaration and where it came from; its world and rules are imported on first use."""

    def __init__(self, decl: Domain, origin: str):
        self.decl, self.origin = decl, origin
        self.name = decl.name

    def __repr__(self) -> str:
        return f"<domain {self.name!r} from {self.origin}>"

    @property
    def where(self) -> str:
        return f"domain {self.name!r} ({self.origin})"

    @functools.cached_property
    def _world(self):
        return _lazy(self.decl.world, "world", self.where)

    @functools.cached_property
    def _rules(self):
        return _lazy(self.decl.rules, "rules", self.where)

    def world(self):
        """The domain's ``WorldKind``, or None if its robots bring their own (the robot contract)."""
        return self._world

    def rules(self):
        """The domain's ``TaskRules``, or None if only a person teaches it."""
        return self._rules

    @property
    def platforms(self) -> tuple[Platform, ...]:
        return self.decl.platforms

    def platform(self, name: str) -> Platform:
        p = self.decl.platform(name)
        if p is None:
            raise DomainError(
                f"platform {name!r} is not a platform of {self.where}; it has {[q.name for q in self.platforms]}"
            )
        return p

    def config_files(self) -> dict[str, Path]:
        """The task configs the domain ships, by name (the file's stem)."""
        out = {}
        for ref in self.decl.configs:
            pkg, sep, fname = ref.partition(":")
            path = Path(str(resources.files(pkg) / fname)) if sep else Path(ref)
            out[path.stem] = path
        return out


def _checked(decl, where: str) -> Domain:
    if callable(decl) and not isinstance(decl, Domain):
        decl = decl()
    if not isinstance(decl, Domain):
        raise DomainError(f"{where}: is a {type(decl).__name__}, not a fleet.domains.interface.Domain")
    return decl


@functools.cache
def load_domain(name: str) -> LoadedDomain:
    """A domain by its installed name or by dotted path ("pkg.module:DOMAIN"); DomainError if neither."""
    found = installed()
    if name in found:
        ep = found[name]
        try:
            decl = resolve_dotted(ep.value)
        except DottedPathError as exc:
            raise DomainError(f"domain {name!r} (entry point of {ep.dist} {ep.version}): {exc}") from None
        d = LoadedDomain(_checked(decl, f"domain {name!r} ({ep.origin})"), ep.origin)
        if d.name != name:
            raise DomainError(f"domain {name!r} ({ep.origin}): its Domain is named {d.name!r}; the names must agree")
        return d
    if ":" in name or "." in name:
        try:
            decl = resolve_dotted(name)
        except DottedPathError as exc:
            raise DomainError(f"fleet.task = {name!r}: {exc}") from None
        return LoadedDomain(_checked(decl, f"fleet.task = {name!r}"), f"dotted path {name}")
    raise DomainError(
        f"fleet.task = {name!r}: no installed domain of that name (installed: {', '.join(sorted(found)) or 'none'}); "
        "install its package (pip install ...) or name its Domain by dotted path, pkg.module:DOMAIN"
    )


def all_domains() -> list[LoadedDomain]:
    return [load_domain(n) for n in sorted(installed())]


def find_config(name: str) -> Path | None:
    """A task config shipped by an installed domain, by name (``beacon_homing`` or ``...toml``)."""
    stem = name[: -len(".toml")] if name.endswith(".toml") else name
    hits = {}
    for ep in sorted(installed()):
        try:
            files = load_domain(ep).config_files()
        except DomainError:
            continue  # a broken plug-in is reported where it is used, not while another's config is looked up
        if stem in files:
            hits[ep] = files[stem]
    if len(hits) > 1:
        raise DomainError(f"config {name!r} is shipped by domains {sorted(hits)}; give its path instead")
    return next(iter(hits.values()), None)


def shipped_config_names() -> list[str]:
    out = set()
    for ep in sorted(installed()):
        try:
            out |= set(load_domain(ep).config_files())
        except DomainError:
            continue
    return sorted(out)


def domain_of(cfg) -> LoadedDomain:
    """The domain a config runs (``fleet.task``)."""
    return load_domain(cfg.fleet.task)


def world_of(cfg):
    """The ``WorldKind`` of a config's domain; DomainError if it has none (its robots bring their own)."""
    d = domain_of(cfg)
    w = d.world()
    if w is None:
        raise DomainError(
            f"{d.where} has no world: its robots are programs of their own (docs/robot-contract.md), "
            "so flexmlfd cannot start or simulate them"
        )
    return w


def rules_of(cfg):
    """The ``TaskRules`` of a config's domain, or None if only a person teaches it."""
    return domain_of(cfg).rules()


NO_MAP = {"half_size": 2.0, "marks": []}  # what the page's map draws for a domain without a world


def arena_of(cfg) -> dict:
    """What the page's map and the session recording draw: the world's arena, or an empty square."""
    w = domain_of(cfg).world()
    return w.arena(cfg) if w is not None else dict(NO_MAP)
