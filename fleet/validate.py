"""Everything that can be checked before a process starts, in one pass: the config against its domain
(``fleet.domains.check``: platforms, features, rules, world), then the learning side (the classifier,
f(D), the clock and the teacher). ``run``, ``compose`` and ``evaluate`` call ``validate``; a fault is a
ConfigError whose first line names the file, the plug-in or the key, and the bad value."""

from __future__ import annotations

from fleet.config import Config, ConfigError
from fleet.domains import DomainError, LoadedDomain
from fleet.domains.check import check_domain
from fleet.dotted import DottedPathError, resolve_dotted
from fleet.teacher.allocation import get_allocation
from fleet.teacher.selection import get_selection
from policy_service.classifiers import make_classifier


def check_classifier(cfg: Config, source: str = "<config>"):
    """Import the configured classifier and make one with policy.params, as the policy service will: it
    must take those parameters and offer ``predict_proba``. Returns the class."""
    try:
        cls = resolve_dotted(cfg.policy.classifier)
    except DottedPathError as exc:
        raise ConfigError(f"{source}: policy.classifier = {cfg.policy.classifier!r}: {exc}") from None
    if not hasattr(cls, "predict_proba"):  # said first: other parameters would not make it usable
        raise ConfigError(
            f"{source}: policy.classifier = {cfg.policy.classifier!r}: it has no predict_proba: CBA "
            "needs a confidence; choose one that has (e.g. policy_service.classifiers.CalibratedSVC)"
        )
    try:
        make_classifier(cfg.policy.classifier, cfg.policy.params)
    except ValueError as exc:
        raise ConfigError(
            f"{source}: policy.classifier = {cfg.policy.classifier!r} with policy.params = {cfg.policy.params}: {exc}"
        ) from None
    return cls


def validate(cfg: Config, source: str, deep: bool = True) -> LoadedDomain:
    """Hold ``cfg`` (read from ``source``) to its domain and to the learning side; returns its domain.
    ``deep``: also make one world per platform and sense once (fleet.domains.check.check_world_once)."""
    if cfg.people and cfg.clock.mode != "wall":
        who = "" if cfg.teacher.kind == "human" and not cfg.teacher.team else f" ({', '.join(cfg.people)})"
        raise ConfigError(
            f"{source}: clock.mode = {cfg.clock.mode!r} with teacher.kind = 'human'{who}: a person cannot "
            "keep a lockstep clock; use 'wall' (--teacher human sets it)"
        )
    try:
        domain = check_domain(cfg, deep=deep)
    except DomainError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    check_classifier(cfg, source)
    try:
        get_selection(cfg.teacher.selection)
        get_allocation(cfg.teacher.allocation)
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    return domain
