"""Is a lockstep input plausible for the receiver's own view of time? Plain functions, one per role;
each returns None (take it) or the reason to drop it. The process shells (clock, LCI, simulated
teacher) call them on every message they take and hand a reason to ``Node.refuse``.

Why these bounds (``docs/ARCHITECTURE.md``, "Processes and the lockstep tick"): the clock puts t+1 only
once every LCI has put its event of t, and an LCI runs t+1 only once the teacher is done with t. So in
lockstep nobody can have heard of a tick more than one past its own; a robot's state of t or an LCI's
event of t can arrive just before the clock's t (they travel on other keys), never two ticks early;
and the teacher is never done with a tick the clock has not put. A message that says otherwise is
not from the process it claims to be from, or that process is broken: either way it is dropped and
logged, and the run goes on as if it had never come.
"""

from __future__ import annotations

from fleet.bus.trust import out_of_range, tick_ahead


def wrong_robot(named: str, key_robot: str) -> str | None:
    """A message that names another robot than the key it came on."""
    return None if named == key_robot else f"names robot {named!r} but came on the key of robot {key_robot!r}"


def for_clock(tag: str, msg, key_robot: str, tick: int, ids) -> str | None:
    """The clock at tick ``tick`` (it has put ``tick``, nothing later)."""
    if tag in ("event", "pose", "status"):
        if key_robot not in ids:
            return f"robot {key_robot!r} is not in this fleet"
        if tag == "event":
            why = wrong_robot(msg.robot, key_robot)
            if why:
                return why
        return tick_ahead(msg.tick, tick, 0)
    if tag == "teacher":
        why = tick_ahead(msg.tick, tick, 0)
        return f"a teacher's done for a tick not yet run: {why}" if why else None
    return None


def for_lci(
    tag: str,
    msg,
    latest_clock: int | None,
    next_tick: int | None,
    lockstep: bool,
    ranges: dict[str, tuple[float, float]],
) -> str | None:
    """An LCI that has heard the clock up to ``latest_clock`` and runs ``next_tick`` next (None: not yet)."""
    if tag == "clock":
        return tick_ahead(msg.tick, next_tick, 1) if lockstep else None
    if tag in ("private", "calculated"):
        return out_of_range(msg.values, ranges) or (tick_ahead(msg.tick, latest_clock, 1) if lockstep else None)
    if tag == "teacher_done":
        if latest_clock is None:
            return "a teacher's done before this LCI has heard the clock"
        why = tick_ahead(msg.tick, latest_clock, 0)
        return f"a teacher's done for a tick not yet run: {why}" if why else None
    return None


def shared_value(name: str, value: float, ranges: dict[str, tuple[float, float]]) -> str | None:
    """A passive-shared value outside its feature's declared range."""
    return out_of_range({name: value}, ranges)


def for_teacher(
    tag: str, msg, key_robot: str | None, tick: int | None, latest_clock: int | None, lockstep: bool
) -> str | None:
    """The simulated teacher at ``tick`` (the next tick it works on; None: not started), having heard
    the clock up to ``latest_clock``."""
    if tag == "clock":
        return tick_ahead(msg.tick, tick, 2) if lockstep else None
    if tag in ("request", "event"):
        why = wrong_robot(msg.robot, key_robot)
        if why:
            return why
        return tick_ahead(msg.tick, latest_clock, 1) if lockstep else None
    if tag == "claim":  # another teacher's done (and claim) of a tick: it may come just before that tick's clock
        why = tick_ahead(msg.tick, latest_clock, 1) if lockstep else None
        return f"a teacher's done two ticks ahead: {why}" if why else None
    return None
