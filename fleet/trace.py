"""Opt-in timing marks, for benchmarks only (``benchmarks/decision_trace.py``): with ``FLEXMLFD_TRACE=DIR``
in the environment, every process keeps (monotonic ns, what, tick, detail) for each ``mark`` in memory
and writes them to ``DIR/<role>-<ident>.tsv`` when its node closes. CLOCK_MONOTONIC is one clock for
every process on a machine, so the marks of all processes can be merged into one timeline. Without the
variable ``mark`` returns at once and nothing is written. A mark changes no behaviour.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

DIR = os.environ.get("FLEXMLFD_TRACE") or None
ON = DIR is not None
_rows: list[tuple[int, str, int, str]] = []
_name: list[str] = []


def start(role: str, ident: str) -> None:
    if ON and not _name:
        _name.append(f"{role}-{ident}")


def mark(what: str, tick: int = -1, detail: str = "") -> None:
    """One timing mark (list.append: safe from any thread)."""
    if ON:
        _rows.append((time.monotonic_ns(), what, tick, detail))


def flush() -> None:
    if not ON or not _name:
        return
    path = Path(DIR) / f"{_name[0]}.tsv"
    path.parent.mkdir(parents=True, exist_ok=True)
    rows, _rows[:] = list(_rows), []
    with open(path, "a") as f:
        f.writelines(f"{t}\t{w}\t{k}\t{d}\n" for t, w, k, d in rows)


def read(path: str | Path) -> list[tuple[int, str, int, str]]:
    """The marks of one process's file."""
    out = []
    for line in Path(path).read_text().splitlines():
        t, w, k, d = (line.split("\t") + [""])[:4]
        out.append((int(t), w, int(k), d))
    return out
