"""Hold a config and its domain to the written interface (``fleet.domains.interface``), in one pass,
before any process starts. Every fault is one DomainError line naming the plug-in, the member or the
feature, and the bad value:

    domain 'light_seeking' (light-seeking 0.1.0 (light_seeking:DOMAIN)): rules LightRules has no context(cfg)

``check_domain(cfg)`` checks the platforms' declarations, each robot's features and actions against
its platform (kind, type, range within the platform's, unit), the rules' and the world kind's members
and their own ``check_config`` / ``check``; with ``deep`` it also makes one world per platform, holds
it to the ``World`` interface and senses once: a feature the world does not sense, or one it senses
outside the range the config gives it, stops the run here rather than at tick 0.
"""

from __future__ import annotations

import inspect
import math

import numpy as np

from fleet.domains import DomainError, LoadedDomain, load_domain
from fleet.domains.interface import EPISODE_DONE_FACT, OPTIONAL, REQUIRED, Members, Peers


def _signature(name: str, params: tuple[str, ...] | None) -> str:
    return name if params is None else f"{name}({', '.join(params)})"


def check_members(obj, iface: str, where: str) -> None:
    """``obj`` has every member ``iface`` requires, each callable with the arguments flexmlfd passes
    (and the optional ones it has, too); DomainError naming the first that is missing or wrong."""
    what = f"{where}: {iface} {type(obj).__name__}"
    members: Members = dict(REQUIRED[iface])
    members.update({m: p for m, p in OPTIONAL.get(iface, {}).items() if hasattr(obj, m)})
    for name, params in members.items():
        if not hasattr(obj, name):
            raise DomainError(f"{what} has no {_signature(name, params)}")
        if params is None:
            continue
        member = getattr(obj, name)
        if not callable(member):
            raise DomainError(f"{what}: {name} is a {type(member).__name__}, not a method {_signature(name, params)}")
        try:
            sig = inspect.signature(member)
        except (TypeError, ValueError):
            continue  # a builtin without a signature: trusted
        try:
            sig.bind(*params)
        except TypeError:
            raise DomainError(
                f"{what}: {name}{sig} cannot be called as {_signature(name, params)}, as flexmlfd calls it"
            ) from None


def check_platforms(d: LoadedDomain) -> None:
    if not d.platforms:
        raise DomainError(f"{d.where}: declares no platform")
    for p in d.platforms:
        names = [f.name for f in p.features]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DomainError(f"{d.where}: platform {p.name!r} declares features {dup} twice")
        for f in p.features:
            bad = f.problem()
            if bad:
                raise DomainError(f"{d.where}: platform {p.name!r}: {bad}")
        if len(p.actions) < 1:
            raise DomainError(f"{d.where}: platform {p.name!r} runs no primitive (actions is empty)")


def check_robots(cfg, d: LoadedDomain) -> None:
    """Every configured feature and action is one the robot's platform offers, with the platform's kind
    and type, a range within the platform's and, if the config gives one, the platform's unit."""
    for r in cfg.robot_entries():
        plat = d.decl.platform(r.platform)
        if plat is None:
            raise DomainError(
                f"robots: robot {r.id!r} platform = {r.platform!r} is not a platform of {d.where}; "
                f"it has {[p.name for p in d.platforms]}"
            )
        mine = cfg.for_robot(r.id)
        for f in mine.features:
            offered = plat.feature(f.name)
            where = f"features: {f.name!r} (robot {r.id!r}, platform {plat.name!r} of domain {d.name!r})"
            if offered is None:
                raise DomainError(
                    f"{where} is not offered by the platform; it offers {[o.name for o in plat.features]}"
                )
            if offered.kind != f.kind:
                raise DomainError(f"{where}: kind = {f.kind!r}, but the platform makes it {offered.kind!r}")
            if offered.type != f.type:
                raise DomainError(f"{where}: type = {f.type!r}, but the platform makes it {offered.type!r}")
            if f.min < offered.min - 1e-9 or f.max > offered.max + 1e-9:
                raise DomainError(
                    f"{where}: range [{f.min}, {f.max}] is wider than the platform's [{offered.min}, {offered.max}]"
                    " (a config may narrow a range, not widen it)"
                )
            if f.unit is not None and f.unit != offered.unit:
                raise DomainError(f"{where}: unit = {f.unit!r}, but the platform measures it in {offered.unit!r}")
        for a in mine.actions:
            if a not in plat.actions:
                raise DomainError(
                    f"actions: {a!r} is not a primitive of platform {plat.name!r} (robot {r.id!r}, domain "
                    f"{d.name!r}); it runs {list(plat.actions)}"
                )


def external(cfg, entry) -> bool:
    """A robot run by a program of its own (docs/robot-contract.md), not by this domain's world."""
    return entry.external or entry.id in cfg.robots.external


def check_world_once(cfg, d: LoadedDomain, kind) -> None:
    """Make one world for the first robot of each platform, hold it to the ``World`` interface, reset it
    and sense once: every configured feature must be sensed, finite and within its configured range."""
    seen = set()
    for r in cfg.robot_entries():
        if r.platform in seen or external(cfg, r):
            continue
        seen.add(r.platform)
        try:
            world = kind.make(cfg, r.id)
        except DomainError:
            raise
        except Exception as exc:
            raise DomainError(f"{d.where}: world kind make(cfg, {r.id!r}) failed: {type(exc).__name__}: {exc}") from exc
        try:
            check_members(world, "world", d.where)
            world.reset(0)
            world.place_self(0)
            values = world.sense(np.random.default_rng([cfg.fleet.seed, 0, 7]), Peers())
            if not isinstance(values, dict):
                raise DomainError(f"{d.where}: world sense(rng, peers) gave a {type(values).__name__}, not a dict")
            for f in cfg.for_robot(r.id).features:
                if f.name not in values:
                    raise DomainError(
                        f"{d.where}: the world of robot {r.id!r} does not sense feature {f.name!r} "
                        f"(it senses {sorted(values)})"
                    )
                v = values[f.name]
                if not (isinstance(v, int | float) and math.isfinite(v) and f.min <= v <= f.max):
                    raise DomainError(
                        f"{d.where}: robot {r.id!r} senses feature {f.name!r} = {v!r} at the start of episode 0, "
                        f"outside its declared range [{f.min}, {f.max}]"
                    )
            facts = world.facts()
            if not isinstance(facts, dict):
                raise DomainError(f"{d.where}: world facts() gave a {type(facts).__name__}, not a dict")
        finally:
            world.close()


def check_domain(cfg, deep: bool = True) -> LoadedDomain:
    """The whole domain side of a config, in one pass; returns the loaded domain."""
    d = load_domain(cfg.fleet.task)
    check_platforms(d)
    check_robots(cfg, d)
    rules = d.rules()
    if rules is not None:
        check_members(rules, "rules", d.where)
        try:
            rules.check_config(cfg)
            rules.context(cfg)
        except ValueError as exc:
            raise DomainError(f"{exc} ({d.where})") from None
    elif cfg.simulated_teachers:
        who = f" ({', '.join(cfg.simulated_teachers)})" if cfg.team else ""
        raise DomainError(
            f"teacher.kind = 'simulated'{who}, but {d.where} has no task rules: a simulated teacher needs "
            "them; a person teaches it (--teacher human) and ends each episode at the page"
        )
    kind = d.world()
    if kind is None:
        inside = [r.id for r in cfg.robot_entries() if not external(cfg, r)]
        if inside:
            raise DomainError(
                f"{d.where} has no world, so robots {inside} cannot be started by flexmlfd; mark them "
                "external (robots.external = [...], or run --external-robot ID) and run your own robot programs"
            )
        return d
    check_members(kind, "world kind", d.where)
    try:
        kind.check(cfg)
    except (TypeError, ValueError) as exc:
        raise DomainError(f"world: {exc} ({d.where})") from None
    if deep:
        check_world_once(cfg, d, kind)
    return d


__all__ = ["EPISODE_DONE_FACT", "check_domain", "check_members"]
