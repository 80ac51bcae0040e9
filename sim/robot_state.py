"""What a robot process has heard of its peers, by tick (``RobotState``, plain data; no Zenoh), and
when a lockstep tick may run. Used by the robot process, sim/robot_node.py.
"""

from __future__ import annotations

from fleet.bus.messages import ClockTick, Handover, Pose


def starts_episode(clk: ClockTick, tick: int, last_episode: int | None) -> bool:
    """Whether ``tick`` is the first a robot runs of ``clk``'s episode: the clock announces a reset, it is
    the session's first tick, or the episode is not the one of the last tick this robot ran (wall clock:
    a robot that missed the reset tick starts the episode at the tick it has)."""
    return clk.reset or tick == 0 or (last_episode is not None and clk.episode != last_episode)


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
        """Lockstep physics of ``tick``: the LCI's action of tick-1 and every teammate's puts of tick-1.
        Neither for the first tick after a restart: the LCI and the teammates put them before this robot
        listened (``Robot.rejoin`` read the teammates' values since). A teammate restarting at the same
        time cannot put them again before its own first tick, which waited for this robot's: two robots
        down at once waited for each other until ``peer_timeout_s`` (issue 27)."""
        if tick == first:
            return True
        return (self.lci_gone or (tick - 1) in self.actions) and all(
            self.heard_from(r, tick - 1, handovers=True) for r in self.poses
        )

    def ready_to_sense(self, tick: int) -> bool:
        """Sensing at a tick with no physics (not yet joined) still reads teammates' passive-shared values
        of tick-1: every put their poses of tick-1 announce. (An episode's first tick reads none.)"""
        return all(self.heard_from(r, tick - 1, handovers=False) for r in self.poses)

    def in_episode(self, r: str, clk: ClockTick) -> bool:
        """Whether teammate ``r`` has said it is in ``clk``'s episode: the pose the clock relays with the
        tick is of that episode (wall clock: a teammate that has not run the episode's first tick yet
        still shows the last one). A teammate with no pose relayed (the first tick after a clock's
        restart) is taken at its word of before."""
        p = clk.poses.get(r)
        return p is None or p.episode == clk.episode

    def peers(
        self, tick: int, clk: ClockTick, new_episode: bool
    ) -> tuple[dict[str, dict[str, float]], dict[str, Pose]]:
        """What this robot senses of its teammates at ``tick``: their passive-shared values and poses of
        tick-1, of this episode only. At an episode's first tick (``new_episode``) that is nothing: what
        they published at tick-1 belongs to the episode that ended, and nothing is published in an
        episode before its first tick. Their copies in the world stand at their start poses (placed by
        the world's ``reset``); each teammate counts as not yet heard, its passive-shared features at
        their not-seen value (the lockstep latency of one tick, as at every tick; never the state of
        another episode). A teammate gone (no liveliness) is absent."""
        if new_episode:
            return {}, {}
        live = [r for r in self.shared if r not in self.gone_robots]
        shared = {r: self.shared_at(r, tick - 1) for r in live if self.in_episode(r, clk)}
        poses = {
            r: p
            for r in self.poses
            if r not in self.gone_robots
            for p in [self.poses[r].get(tick - 1)]
            if p is not None and p.episode == clk.episode
        }
        return shared, poses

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
