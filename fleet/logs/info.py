"""The rosbag-style summary of one MCAP log (a session log or an LCI's demonstration log) for
``flexmlfd log info``: ``info`` as plain data, ``format_info`` as text. The log is read by
``fleet.logs.reader.read_mcap``.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict

from fleet.bus.keys import FEATURE_KINDS, Keys, fleet_of
from fleet.logs.reader import McapContents

KINDS = (*FEATURE_KINDS, "control")


def kind_of(topic: str) -> str:
    try:
        return Keys(fleet_of(topic)).kind_of(topic)
    except ValueError:
        return "control"


def _robot_of(topic: str) -> str | None:
    try:
        parts = Keys(fleet_of(topic)).parse(topic)
    except ValueError:
        return None
    return parts[1] if len(parts) >= 2 and parts[0] in ("robot", "lci") else None


def _tally(msgs, robots: list[str]) -> tuple[dict[str, dict[str, int]], set[int], list[float]]:
    """From the LCIs' events, the clock's ticks and the demonstration records: each robot's
    demonstrations, corrections and undos, the episodes seen, the simulated times."""
    counts: dict[str, dict[str, int]] = defaultdict(lambda: {"demonstrations": 0, "corrections": 0, "undos": 0})
    episodes: set[int] = set()
    sim_times: list[float] = []
    names = {"demonstration": "demonstrations", "correction": "corrections", "undo": "undos"}
    for m in msgs:
        if m.schema == "flexmlfd.LciEvent":
            ev = json.loads(m.data)
            episodes.add(ev["episode"])
            if ev["kind"] in names:
                counts[ev["robot"]][names[ev["kind"]]] += 1
        elif m.schema == "flexmlfd.ClockTick":
            ck = json.loads(m.data)
            if not ck["stop"]:
                episodes.add(ck["episode"])
            sim_times.append(ck["time"])
        elif m.schema == "flexmlfd.LogRecord":
            rec = json.loads(m.data)
            episodes.add(rec["episode"])
            counts[rec["robot"]][names[rec["kind"]]] += 1
            sim_times.append(rec["time"])
    for r in robots:
        counts[r]  # every robot listed, also one without demonstrations
    return counts, episodes, sim_times


def info(c: McapContents) -> dict:
    """The rosbag-style summary of one log, as plain data."""
    msgs = c.messages
    per_channel = Counter(m.topic for m in msgs)
    schema_of = {m.topic: m.schema for m in msgs}
    per_kind = {k: 0 for k in KINDS}
    for t, n in per_channel.items():
        per_kind[kind_of(t)] += n
    robots = sorted({r for r in (_robot_of(t) for t in per_channel) if r})
    counts, episodes, sim_times = _tally(msgs, robots)
    undone = 0
    if c.kind == "demonstrations":
        recs = [json.loads(m.data) for m in msgs if m.schema == "flexmlfd.LogRecord"]
        undone = sum(1 for r in recs if r["kind"] == "undo")
    lt = [m.log_time for m in msgs]
    md = c.metadata.get("session") or c.metadata.get("flexmlfd") or {}
    return {
        "path": c.path,
        "type": c.kind,
        "fleet": md.get("fleet", ""),
        "truncated": c.truncated,
        "error": c.error,
        "bytes_read": c.bytes_read,
        "bytes_total": c.bytes_total,
        "chunks": c.chunks,
        "messages": len(msgs),
        "start_ns": min(lt) if lt else None,
        "end_ns": max(lt) if lt else None,
        "duration_s": (max(lt) - min(lt)) / 1e9 if lt else 0.0,
        "sim_duration_s": (max(sim_times) - min(sim_times)) if sim_times else None,
        "channels": {
            t: {"schema": schema_of[t], "messages": n, "kind": kind_of(t)} for t, n in sorted(per_channel.items())
        },
        "per_kind": per_kind,
        "robots": robots or sorted(counts),
        "episodes": len(episodes),
        "per_robot": {r: counts[r] for r in sorted(counts)},
        "undos_total": undone if c.kind == "demonstrations" else sum(v["undos"] for v in counts.values()),
        "metadata": {
            k: (v if k != "config" else {"json": f"({len(v.get('json', ''))} chars)"}) for k, v in c.metadata.items()
        },
    }


def format_info(i: dict) -> str:
    rows = [("file", i["path"]), ("type", i["type"] + (f" (fleet {i['fleet']})" if i["fleet"] else ""))]
    if i["truncated"]:
        pct = 100.0 * i["bytes_read"] / i["bytes_total"] if i["bytes_total"] else 0.0
        rows.append(
            (
                "status",
                f"TRUNCATED ({i['error']}): recovered {i['messages']} messages in {i['chunks']} "
                f"complete chunks, {i['bytes_read']} of {i['bytes_total']} bytes ({pct:.1f} %)",
            )
        )
    else:
        rows.append(("status", f"complete ({i['chunks']} chunks, {i['bytes_total']} bytes)"))
    if i["type"] == "demonstrations":  # an LCI's records: their simulated time (log time is wall, or sim in old logs)
        dur = f"{i['sim_duration_s'] or 0.0:.2f} s simulated, first to last record"
        ep = ("episodes", f"{i['episodes']} with a record")
    else:
        dur = f"{i['duration_s']:.2f} s log time"
        if i["sim_duration_s"] is not None:
            dur += f", {i['sim_duration_s']:.2f} s simulated"
        ep = ("episodes", f"{i['episodes']} seen")
    rows += [
        ("duration", dur),
        ("messages", i["messages"]),
        ("per kind", "  ".join(f"{k} {v}" for k, v in i["per_kind"].items())),
        ("robots", " ".join(i["robots"]) or "-"),
        ep,
    ]
    w = max(len(k) for k, _ in rows)
    lines = [f"{k:<{w}}  {v}" for k, v in rows]
    if i["per_robot"]:
        lines.append("")
        lines.append(f"{'robot':<12} {'demonstrations':>14} {'corrections':>11} {'undos':>5}")
        for r, v in i["per_robot"].items():
            lines.append(f"{r:<12} {v['demonstrations']:>14} {v['corrections']:>11} {v['undos']:>5}")
    if i["channels"]:
        lines.append("")
        tw = max(len(t) for t in i["channels"])
        lines.append(f"{'channel':<{tw}}  {'kind':<10} {'messages':>8}  schema")
        for t, v in i["channels"].items():
            lines.append(f"{t:<{tw}}  {v['kind']:<10} {v['messages']:>8}  {v['schema']}")
    return "\n".join(lines)
