"""The named seed sets, in this one place (DESIGN.md, "Seeds: tune on some, report on others").

- ``tune``: seeds 1-10. Every choice that affects learning (features, thresholds, stopping rules, the
  teacher's behaviour) is made on these.
- ``heldout``: seeds 101-110. Run once per change that affects learning and reported beside the tuning
  set; never tuned on.

Reports keep the sets apart (``set_of``): a figure over the tuning seeds and one over the held-out seeds,
side by side, never a mean over both. A seed in neither set is ``other`` (reported apart too).

``parse`` reads the ``--seeds`` of ``flexmlfd experiment`` and ``benchmarks/teacher_burden.py``:
``tune``, ``heldout``, ``both`` (each alone), ``tune:3`` (the first 3 of a set; ``both:3``: the first
3 of each), a comma-separated list (``1,2,101``), or a bare number N: for ``experiment`` a count (N
seeds from ``first``, as before), for ``teacher_burden.py`` that one seed (as before).
"""

from __future__ import annotations

TUNE: tuple[int, ...] = tuple(range(1, 11))
HELDOUT: tuple[int, ...] = tuple(range(101, 111))
SETS: dict[str, tuple[int, ...]] = {"tune": TUNE, "heldout": HELDOUT}
ORDER = ("tune", "heldout", "other")  # the order reports list the sets in


def set_of(seed: int) -> str:
    """The named set ``seed`` belongs to: tune, heldout, or other."""
    return next((name for name, seeds in SETS.items() if seed in seeds), "other")


def parse(text: str, first: int = 1, bare_is_count: bool = True) -> list[int]:
    """The seeds ``text`` names (see the module's docstring); ValueError says what is wrong.
    ``bare_is_count``: a bare number N is N seeds from ``first`` (else it is the seed N)."""
    t = text.strip()
    name, _, k = t.partition(":")
    if name in (*SETS, "both"):
        names = list(SETS) if name == "both" else [name]
        try:
            n = int(k) if k else None
        except ValueError:
            raise ValueError(f"--seeds {text!r}: after {name}: give a count, e.g. {name}:3") from None
        if n is not None and n < 1:
            raise ValueError(f"--seeds {text!r}: the count must be at least 1")
        return [s for nm in names for s in SETS[nm][:n]]
    if "," in t:
        try:
            out = [int(x) for x in t.split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"--seeds {text!r}: a list of seeds is integers, e.g. 1,2,101") from None
        if not out or len(set(out)) != len(out):
            raise ValueError(f"--seeds {text!r}: give each seed once")
        return out
    try:
        n = int(t)
    except ValueError:
        raise ValueError(f"--seeds {text!r}: give tune, heldout, both, NAME:K, a list (1,2,101) or a count") from None
    if not bare_is_count:
        return [n]
    if n < 1:
        raise ValueError(f"--seeds {text!r}: the count must be at least 1")
    return list(range(first, first + n))


def split(seeds: list[int]) -> dict[str, list[int]]:
    """``seeds`` by set, in ``ORDER``, each in the order given; sets with none left out."""
    out: dict[str, list[int]] = {}
    for name in ORDER:
        got = [s for s in seeds if set_of(s) == name]
        if got:
            out[name] = got
    return out


def label(name: str) -> str:
    """How a report names a set."""
    return {"tune": "tuning seeds 1-10", "heldout": "held-out seeds 101-110"}.get(name, "other seeds")
