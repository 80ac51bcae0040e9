"""What a robot process has heard of its peers, by tick (``RobotState``, plain data; no Zenoh), and
when a lockstep tick may run. Used by the robot process, sim/robot_node.py.
"""

from __future__ import annotations

from fleet.bus.messages import ClockTick, Handover, Pose


class RobotState:
    """What the robot process knows of its peers, by tick (plain data)."""

    def __init__(self, me: str, ids: list[str]):
        self.me = me
        self.ids = ids
        self.clock: dict[int, ClockTick] = {}
        self.actions: dict[int, str | None] = {}
        self.poses: dict[str, dict[int, Pose]] = {r: {} for r in ids if r != me}
        # passive-shared history: peer -> feature -> [(tick, value)]
        self.shared: dict[str, dict[str, list[tuple[int, float]]]] = {r: {} for r in ids if r != me}
        self.shared_version: dict[str, int] = {r: 0 for r in ids if r != me}
        self.handovers: dict[str, list[Handover]] = {r: [] for r in ids if r != me}  # addressed to me, not taken
        self.handovers_seen: dict[str, int] = {r: 0 for r in ids if r != me}  # the sender's seq, to anyone
        # peers whose liveliness token went away: not waited for, hidden. Until a token is seen going,
        # a peer counts as present, so a lockstep run never depends on when liveliness news arrives.
        self.gone_robots: set[str] = set()
        self.lci_gone = False

    def heard_from(self, r: str, tick: int, handovers: bool) -> bool:
        """Teammate ``r``'s puts of ``tick`` are in: the passive-shared version (and, with ``handovers``,
        the objects handed over) that its pose of ``tick`` announces. A teammate gone, or with no pose of
        ``tick`` relayed (gone or restarting: the clock relays an older one), is not waited for."""
        pose = self.poses[r].get(tick)
        if r in self.gone_robots or pose is None:
            return True
        return self.shared_version[r] >= pose.shared_version and (
            not handovers or self.handovers_seen[r] >= pose.handovers
        )

    def ready_to_step(self, tick: int, first: int) -> bool:
        """Lockstep physics of ``tick``: the LCI's action of tick-1 (not for the first tick after a
        restart: the LCI put it before this robot listened) and every teammate's puts of tick-1."""
        return (self.lci_gone or tick == first or (tick - 1) in self.actions) and all(
            self.heard_from(r, tick - 1, handovers=True) for r in self.poses
        )

    def ready_to_sense(self, tick: int) -> bool:
        """Sensing at a tick with no physics (reset, not yet joined) still reads teammates' passive-shared
        values of tick-1: every put their poses of tick-1 announce."""
        return all(self.heard_from(r, tick - 1, handovers=False) for r in self.poses)

    def shared_at(self, rid: str, tick: int) -> dict[str, float]:
        """Peer ``rid``'s passive-shared values as of ``tick`` (a feature never heard of is absent)."""
        out = {}
        for name, hist in self.shared.get(rid, {}).items():
            for t, val in hist:
                if t <= tick:
                    out[name] = val
        return out

    def prune(self, tick: int) -> None:
        for hist in self.poses.values():
            for t in [t for t in hist if t < tick - 2]:
                del hist[t]
        for t in [t for t in self.clock if t < tick - 2]:
            del self.clock[t]
        for t in [t for t in self.actions if t < tick - 2]:
            del self.actions[t]
        for per in self.shared.values():
            for name, hist in per.items():
                if len(hist) > 8:
                    keep = [(t, v) for t, v in hist if t >= tick - 2]
                    older = [(t, v) for t, v in hist if t < tick - 2]
                    per[name] = older[-1:] + keep
