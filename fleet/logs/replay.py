"""``flexmlfd log replay FILE``: republish a log over Zenoh with its original timing scaled.

Payloads go out byte-identical with the encoding they were recorded with, in file order (= the
order the recorder received them), from one session, reliable and with congestion control BLOCK
(a fast replay waits for the network instead of dropping). ``--remap FLEET`` moves every key to
``flexmlfd/FLEET/...`` so a replay never collides with a live fleet.

Pacing (``--clock``): ``wall`` follows the recorder's receipt times (log time), ``sim`` the messages'
simulated time (publish time), so a lockstep run that was slowed by its teacher replays at the pace of
its simulated clock. Channels the recorder derived rather than received (``foxglove.*``, for viewers)
are not republished.
"""

from __future__ import annotations

import logging
import time

from fleet.bus.keys import ROOT, Keys, check_chunk, fleet_of
from fleet.logs.reader import LogError, LogMessage

log = logging.getLogger(__name__)


def target_fleet(remap: str | None) -> str | None:
    """--remap takes a fleet name or a whole prefix flexmlfd/<fleet>."""
    if remap is None:
        return None
    r = remap.strip("/")
    if r.startswith(ROOT + "/"):
        r = r[len(ROOT) + 1 :]
    try:
        return check_chunk(r, "--remap fleet")
    except ValueError as exc:
        raise LogError(f"--remap {remap!r}: give a fleet name or {ROOT}/<fleet> ({exc})") from None


CLOCKS = {"wall": "log_time", "sim": "publish_time", "log": "log_time", "publish": "publish_time"}


def republished(m: LogMessage) -> bool:
    """Whether a recorded message goes back onto the bus (a derived viewer channel does not)."""
    return not m.schema.startswith("foxglove.")


def remapped(msgs: list[LogMessage], fleet: str | None) -> list[tuple[str, LogMessage]]:
    msgs = [m for m in msgs if republished(m)]
    if fleet is None:
        return [(m.topic, m) for m in msgs]
    to = Keys(fleet)
    out = []
    for m in msgs:
        try:
            out.append((Keys(fleet_of(m.topic)).rebase(m.topic, to), m))
        except ValueError:
            raise LogError(f"--remap: topic {m.topic!r} is not under {ROOT}/<fleet>/ and cannot be remapped") from None
    return out


def schedule(msgs: list[LogMessage], rate: float, clock: str = "wall") -> list[float]:
    """Seconds after the start at which each message goes out (rate 0: all at once, in order), paced
    by receipt time (``clock="wall"``) or by simulated time (``"sim"``); file order is kept."""
    if rate < 0:
        raise LogError(f"--rate {rate}: must be >= 0 (0 = as fast as possible)")
    if clock not in CLOCKS:
        raise LogError(f"--clock {clock!r}: choose wall or sim")
    if not msgs or rate == 0:
        return [0.0] * len(msgs)
    attr = CLOCKS[clock]
    t0 = min(getattr(m, attr) for m in msgs)
    due, last = [], 0.0
    for m in msgs:
        last = max(last, (getattr(m, attr) - t0) / 1e9 / rate)  # never earlier than the message before
        due.append(last)
    return due


def unheard(matching: dict[str, bool]) -> str | None:
    """The warning for keys no subscriber listens to (None if every key has one)."""
    none = sorted(k for k, m in matching.items() if not m)
    if not none:
        return None
    if len(none) == len(matching):
        return (
            f"no subscriber for any of the {len(none)} keys: the replay goes to nobody (start the "
            f"subscribers first, or give --zenoh-connect / --wait)"
        )
    return f"no subscriber for {len(none)} of {len(matching)} keys, e.g. {none[0]}"


def replay(
    plan: list[tuple[str, LogMessage]],
    settings,
    rate: float = 1.0,
    loop: bool = False,
    wait_s: float = 2.0,
    linger_s: float = 1.0,
    on_round=None,
    clock: str = "wall",
) -> int:
    """The shell: one Zenoh session, one publisher per (key, encoding). Returns messages sent."""
    import zenoh

    from fleet.bus.zconfig import build_config

    due = schedule([m for _, m in plan], rate, clock)
    sent = 0
    session = zenoh.open(build_config(settings))
    pubs: dict[tuple[str, str], object] = {}
    try:
        for key, m in plan:
            if (key, m.encoding) not in pubs:
                pubs[(key, m.encoding)] = session.declare_publisher(
                    key, encoding=zenoh.Encoding(m.encoding), congestion_control=zenoh.CongestionControl.BLOCK
                )
        # give subscribers a moment to be known: until every key has one, or wait_s
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not all(p.matching_status.matching for p in pubs.values()):
            time.sleep(0.02)
        heard = {f"{k} ({e})": bool(p.matching_status.matching) for (k, e), p in pubs.items()}
        why = unheard(heard)
        if why:  # nobody at all: a warning; some keys unheard (a page listens to a few): for the log
            (log.info if any(heard.values()) else log.warning)("replay: %s", why)
        rounds = 0
        while True:
            start = time.monotonic()
            for (key, m), d in zip(plan, due):
                if d:
                    left = start + d - time.monotonic()
                    if left > 0:
                        time.sleep(left)
                pubs[(key, m.encoding)].put(m.data)
                sent += 1
            rounds += 1
            if on_round:
                on_round(rounds, sent)
            if not loop:
                break
        time.sleep(linger_s)  # let the last puts leave before the session goes
    finally:
        for p in pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        session.close()
    return sent
