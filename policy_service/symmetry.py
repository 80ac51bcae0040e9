"""Symmetries of the state space, declared in the config (``policy.symmetries``), that the policy uses
to learn more from each label: every labelled point also stands for its images under the declared
transformations, for the classifier and for the novelty distance d_NN.

Two kinds, both plain data on feature and action names (the policy knows no task rules):

- ``permute``: ``groups`` of features that are exchangeable (the same quantities of interchangeable
  objects, e.g. the distance, angle and 'full' bit of each of three beacons), and optionally ``index``:
  a discrete feature whose value k (1-based) names group k (e.g. myBeaconID); a state with its groups
  permuted, and the index renamed with them, asks for the same action. With ``canonical = true``
  (off by default) the policy also sees every state, labelled or asked, in one canonical order: the
  group the index names moved to the first place (the index then reads 1), the others in their
  order; a state the index names no group of is left as it is. "My beacon" is then always the
  first group, so a concept about the named object ("my beacon is full") is one column for the
  classifier instead of a conjunction of the index's value with the matching group's columns.
- ``mirror``: the features in ``negate`` change sign (values equal to ``keep``, a sentinel such as the
  out-of-view angle, stay), and the actions in each ``swap`` pair exchange (e.g. Left and Right).

The images are the full group generated (every permutation, with and without the mirror), computed
spec by spec; exact duplicates (the same state and label) are kept once.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Permute:
    groups: tuple[tuple[int, ...], ...]  # feature indices, one tuple per exchangeable object
    index: int | None = None  # the feature naming an object by its 1-based group number
    canonical: bool = False  # states seen with the named group first (see the module's docstring)
    order: int | None = None  # canonical: the other groups sorted by their member at this position


@dataclass(frozen=True)
class Mirror:
    negate: tuple[int, ...]
    keep: float | None = None
    swap: tuple[tuple[str, str], ...] = ()


def names_in(specs: list[dict]) -> set[str]:
    """Every feature name the specs use."""
    out = set()
    for s in specs:
        out |= {n for g in s.get("groups", []) for n in g} | set(s.get("negate", []))
        if s.get("index") is not None:
            out.add(s["index"])
    return out


def resolve(specs: list[dict], features: list[str], actions: list[str]) -> tuple:
    """Config specs (names) -> transformations on indices; a ValueError names what is wrong. A state
    space that has none of the names the specs use (another space of a heterogeneous fleet) has none."""
    pos = {n: i for i, n in enumerate(features)}
    if specs and not names_in(specs) & set(features):
        return ()

    def idx(name: str, where: str) -> int:
        if name not in pos:
            raise ValueError(f"policy.symmetries: {where} {name!r} is not a feature ({features})")
        return pos[name]

    out = []
    for s in specs:
        s = dict(s)
        kind = s.pop("kind", None)
        if kind == "permute":
            groups = tuple(tuple(idx(n, "group feature") for n in g) for g in s.pop("groups", []))
            if len(groups) < 2 or len({len(g) for g in groups}) != 1:
                raise ValueError("policy.symmetries: permute needs 2 or more groups of the same length")
            if len({i for g in groups for i in g}) != sum(len(g) for g in groups):
                raise ValueError("policy.symmetries: a feature is in two permute groups")
            index = s.pop("index", None)
            canon = bool(s.pop("canonical", False))
            if canon and index is None:
                raise ValueError("policy.symmetries: canonical needs an index (the group to put first)")
            order = s.pop("order", None)
            if order is not None and not (canon and isinstance(order, int) and 0 <= order < len(groups[0])):
                raise ValueError("policy.symmetries: order is the position of a group member, with canonical")
            out.append(Permute(groups, None if index is None else idx(index, "index"), canon, order))
        elif kind == "mirror":
            negate = tuple(idx(n, "negated feature") for n in s.pop("negate", []))
            swap = tuple(tuple(p) for p in s.pop("swap", []))
            for p in swap:
                if len(p) != 2 or any(a not in actions for a in p):
                    raise ValueError(f"policy.symmetries: swap {list(p)} must be 2 of the actions {actions}")
            keep = s.pop("keep", None)
            if not negate:
                raise ValueError("policy.symmetries: mirror needs features to negate")
            out.append(Mirror(negate, None if keep is None else float(keep), swap))
        else:
            raise ValueError(f"policy.symmetries: kind {kind!r}: choose permute or mirror")
        if s:
            raise ValueError(f"policy.symmetries: unknown keys {sorted(s)} for {kind}")
    return tuple(out)


def _permuted(X: np.ndarray, p: Permute, perm: tuple[int, ...]) -> np.ndarray:
    """Group i's values move to group perm[i]'s features; the index feature's k to perm[k-1] + 1."""
    Y = X.copy()
    for i, j in enumerate(perm):
        Y[:, list(p.groups[j])] = X[:, list(p.groups[i])]
    if p.index is not None:
        k = np.rint(X[:, p.index]).astype(int)
        for i, j in enumerate(perm):
            Y[k == i + 1, p.index] = j + 1
    return Y


def first_of(k: int, n: int) -> tuple[int, ...]:
    """The permutation (group i -> place perm[i]) that moves group k (0-based) to the first place and
    keeps the others in their order."""
    return tuple(0 if i == k else (i + 1 if i < k else i) for i in range(n))


def canonical(X, transforms: tuple) -> np.ndarray:
    """States (raw feature values) in the canonical order of every ``Permute(canonical=True)``: the
    group the index names first (the index then 1); rows whose index names no group are unchanged."""
    X = np.array(X, dtype=float, copy=True)
    for t in transforms:
        if not (isinstance(t, Permute) and t.canonical) or len(X) == 0:
            continue
        k = np.rint(X[:, t.index]).astype(int)
        for g in range(1, len(t.groups)):  # group 1 already leads
            rows = k == g + 1
            if rows.any():
                X[rows] = _permuted(X[rows], t, first_of(g, len(t.groups)))
        if t.order is not None:  # the groups no index names, in the order of their member ``order`` (stable)
            named = np.rint(X[:, t.index]).astype(int) == 1
            start = np.where(named, 1, 0)
            for i in range(len(X)):
                rest = list(range(start[i], len(t.groups)))
                keys = [X[i, t.groups[g][t.order]] for g in rest]
                srt = [rest[j] for j in np.argsort(keys, kind="stable")]
                if srt != rest:
                    perm = list(range(len(t.groups)))
                    for place, g in zip(rest, srt):
                        perm[g] = place
                    X[i : i + 1] = _permuted(X[i : i + 1], t, tuple(perm))
    return X


def _mirrored(X: np.ndarray, y: np.ndarray, m: Mirror) -> tuple[np.ndarray, np.ndarray]:
    Y = X.copy()
    cols = list(m.negate)
    v = X[:, cols]
    Y[:, cols] = -v if m.keep is None else np.where(np.isclose(v, m.keep), v, -v)
    lab = y.copy()
    for a, b in m.swap:
        lab[y == a], lab[y == b] = b, a
    return Y, lab


def augment(X, y, transforms: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The labelled points (raw feature values) with every image under ``transforms``, the originals
    first (in their order), exact duplicates dropped."""
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=object)
    if not transforms or len(X) == 0:
        return X, y
    for t in transforms:
        if isinstance(t, Permute):
            parts = [(_permuted(X, t, perm), y) for perm in itertools.permutations(range(len(t.groups)))]
        else:
            parts = [(X, y), _mirrored(X, y, t)]
        X = np.vstack([p[0] for p in parts])
        y = np.concatenate([p[1] for p in parts])
    # the identity comes first in both kinds, so the originals lead; drop repeats of (state, label)
    seen, keep = set(), []
    for i in range(len(X)):
        k = (X[i].tobytes(), y[i])
        if k not in seen:
            seen.add(k)
            keep.append(i)
    return X[keep], y[keep]
