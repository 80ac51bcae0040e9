"""Robot process: ``flexmlfd robot CONFIG --id ROBOT``. A thin shell around the task's world
(``sim.world``): it knows no task.

Each tick t (after the clock's tick t): take the objects teammates handed over at t-1; run the action
the LCI chose at t-1 for one tick of physics, with teammates' kinematic copies at their poses of t-1
(which the clock's tick t carries: the clock relays every robot's pose, so a robot hears its teammates'
poses in one message rather than one from each teammate);
publish what the world hands to teammates; sense; publish passive-shared features (only on change),
then private and calculated features, pose and status, all tagged with t. Everything a robot uses at
t was published at t-1, so a lockstep run is deterministic for a seed.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from fleet.bus.keys import Keys
from fleet.bus.messages import ActionCommand, ClockTick, FeatureValues, Handover, Pose, RobotStatus, SharedFeature
from fleet.bus.node import Item, Node, id_of
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.lockstep.loop import Waiter

from .platforms import PLATFORMS
from .world import Peers, world_kind

log = logging.getLogger(__name__)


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
        return (self.shared_version[r] >= pose.shared_version
                and (not handovers or self.handovers_seen[r] >= pose.handovers))

    def ready_to_step(self, tick: int, first: int) -> bool:
        """Lockstep physics of ``tick``: the LCI's action of tick-1 (not for the first tick after a
        restart: the LCI put it before this robot listened) and every teammate's puts of tick-1."""
        return ((self.lci_gone or tick == first or (tick - 1) in self.actions)
                and all(self.heard_from(r, tick - 1, handovers=True) for r in self.poses))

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


def main(cfg: Config, rid: str, settings: ZenohSettings) -> int:
    keys = Keys(cfg.fleet.name)
    ids = cfg.robot_ids
    me = cfg.index_of(rid)
    entries = cfg.robot_entries()
    platform = PLATFORMS[entries[me].platform]
    world = world_kind(cfg.fleet.task).make(cfg, rid)
    rng = np.random.default_rng([cfg.fleet.seed, me, 7])
    mine = cfg.for_robot(rid)  # this robot's own state and action set
    priv = [f.name for f in mine.features_of("private")]
    calc = [f.name for f in mine.features_of("calculated")]
    # every passive-shared feature the platform offers is published (teammates may compute theirs from
    # it); a robot not yet in the fleet publishes each at its minimum (myBeaconID -1: at no beacon)
    shared_names = [f.name for f in platform.features if f.kind == "shared"]
    absent = {f.name: f.min for f in platform.features if f.kind == "shared"}
    platforms = {j: e.platform for j, e in enumerate(entries) if j != me}
    handed = 0  # objects handed to teammates so far
    lockstep = cfg.clock.mode == "lockstep"
    timeout = cfg.clock.peer_timeout_s
    st = RobotState(rid, ids)
    start_s = cfg.start_time(rid)  # staggered: out of the arena, not moving, until this simulated time
    joined = start_s <= 0
    shared_now: dict[str, tuple[float, int, int]] = {}  # name -> (value, tick, version)
    version = 0
    with Node(keys, "robot", rid, settings) as node:
        stop = node.stop_on_signals()
        node.subscribe(keys.clock(), "clock")
        node.subscribe(keys.action(rid), "action")
        # teammates' puts only: its own shared values and handovers would come straight back. Teammates'
        # poses come with the clock's ticks.
        node.subscribe(keys.shared_any("*"), "shared", remote_only=True)
        node.subscribe(keys.handover("*", "*"), "handover", remote_only=True)
        node.queryable(keys.shared_any(rid), "shared_get", plain=True)
        node.watch_alive("robot", "alive_robot")
        node.watch_alive("lci", "alive_lci")
        late: list = []  # a late joiner reads teammates' current passive-shared values
        for key, msg in node.get(keys.shared_any("*"), None, timeout=0.5):
            late.append(Item("shared", key, msg))

        tick = None  # the first tick heard: 0, or the clock's current tick for a robot that was restarted
        sent: dict[int, list] = {}  # the last tick's messages, resent if the clock announces that tick again

        def take(item) -> None:
            if item.tag == "clock":
                if tick is not None and item.msg.tick in sent and item.msg.tick == tick - 1:
                    for key, msg in sent[item.msg.tick]:
                        node.publish(key, msg)
                    return
                st.clock[item.msg.tick] = item.msg
                for r, p in item.msg.poses.items():
                    if r != rid and r in st.poses:
                        st.poses[r][p.tick] = p
            elif item.tag == "action":
                st.actions[item.msg.tick] = item.msg.action
            elif item.tag == "shared":
                r = keys.robot_of(item.key)
                if r != rid and r in st.shared:
                    st.shared_version[r] = max(st.shared_version[r], item.msg.version)
                    st.shared[r].setdefault(id_of(item.key), []).append((item.msg.tick, item.msg.value))
            elif item.tag == "handover":
                r = keys.robot_of(item.key)
                if r != rid and r in st.handovers:
                    st.handovers_seen[r] = max(st.handovers_seen[r], item.msg.seq)
                    if item.msg.to == rid:
                        st.handovers[r].append(item.msg)
            elif item.tag == "shared_get":
                for name, (val, t, v) in shared_now.items():
                    node.reply(item, SharedFeature(tick=t, value=val, version=v), key=keys.shared(rid, name), final=False)
                item.query.drop()
            elif item.tag == "alive_robot":
                r = id_of(item.key)
                (st.gone_robots.discard if item.msg else st.gone_robots.add)(r)
            elif item.tag == "alive_lci":
                if id_of(item.key) == rid:
                    st.lci_gone = not item.msg

        def wait_for(ready, what: str) -> bool:
            return Waiter(node, take, ready, what=f"robot {rid}: {what}", stop=stop, give_up_s=timeout).run()

        for item in late:
            take(item)
        log.info("robot %s up (platform %s, %d substeps per tick)", rid, platform.name, world.substeps)
        while tick is None and not stop.is_set():
            wait_for(lambda: bool(st.clock), "the clock's first tick")
            if st.clock:
                tick = min(st.clock)
        rejoined = tick is not None and tick > 0  # a restart: the fleet runs already
        if rejoined:
            # come back where this robot was: its last pose, as the clock relays it, with the counters
            # (passive-shared version, objects handed over) teammates and the LCI compare against
            clk = st.clock[tick]
            # teammates' passive-shared values as they are now (put long ago, only on change): read until
            # every version their relayed poses announce is in (the first get may go out before this
            # session has routes to them)
            for _ in range(10):
                short = [r for r, p in clk.poses.items() if r in st.shared_version and r not in st.gone_robots
                         and st.shared_version[r] < p.shared_version]
                if not short or stop.is_set():
                    break
                for key, msg in node.get(keys.shared_any("*"), None, timeout=1.0):
                    take(Item("shared", key, msg))
                if any(st.shared_version[r] < clk.poses[r].shared_version for r in short):
                    time.sleep(0.2)
            own = clk.poses.get(rid)
            if own is not None:
                version, handed = own.shared_version, own.handovers
            if not clk.reset:
                restore = getattr(world, "resume", None)
                if own is not None and own.episode == clk.episode and restore is not None:
                    restore(clk.episode, (own.x, own.y, own.yaw))
                else:
                    world.reset(clk.episode)  # a world that cannot resume (or no pose): the episode's start
            log.info("robot %s rejoined at tick %d (episode %d) %s", rid, tick, clk.episode,
                     f"at its last pose of tick {own.tick}" if own is not None else "with no pose of its own")
            joined = joined or clk.time + 1e-9 >= start_s  # a staggered robot that had joined stays where it was
        first = tick
        while not stop.is_set():
            # wall clock: ticks this robot missed (its link was down) are gone; go on from the next it has
            if not wait_for(lambda: tick in st.clock or (not lockstep and any(t > tick for t in st.clock)),
                            f"clock tick {tick}"):
                if stop.is_set():
                    break
                continue
            if tick not in st.clock:
                skipped, tick = tick, min(t for t in st.clock if t > tick)
                log.info("robot %s: missed clock ticks %d..%d, going on from %d", rid, skipped, tick - 1, tick)
            clk = st.clock[tick]
            if clk.stop:
                break
            was_joined, joined = joined, joined or clk.time + 1e-9 >= start_s
            if clk.reset or tick == 0:
                world.reset(clk.episode)
            elif not joined:
                pass  # not in the fleet yet: no physics, teammates see it outside the arena
            else:
                if not was_joined:
                    world.place_self(clk.episode)  # joins now, at its start pose of this episode
                if lockstep:
                    # teammates' poses come with the clock's tick: wait for what a pose of t-1 announces (a
                    # teammate the clock relays at an older pose is gone or restarting: nothing to wait for).
                    # A restarted robot does not wait for the action of the tick before it came back: its
                    # LCI put that before this robot listened
                    wait_for(lambda: st.ready_to_step(tick, first), f"action and teammates' poses of tick {tick - 1}")
                for r in st.poses:
                    p = st.poses[r].get(tick - 1) or (max(st.poses[r].items())[1] if st.poses[r] else None)
                    if r in st.gone_robots:
                        world.hide_teammate(ids.index(r))
                    elif p is not None and p.episode == clk.episode:
                        world.set_teammates({ids.index(r): (p.x, p.y, p.yaw)})
                for r in st.handovers:  # in the order each sender handed them, senders in robot order
                    for h in sorted(st.handovers[r], key=lambda h: h.seq):
                        if h.tick <= tick - 1 or not lockstep:
                            try:
                                world.receive(ids.index(r), h.item)
                            except ValueError as exc:  # an object this world cannot take: dropped, said
                                log.warning("robot %s: dropped malformed handover from %s: %s", rid, r, exc)
                    st.handovers[r] = [h for h in st.handovers[r] if h.tick > tick - 1 and lockstep]
                action = st.actions.get(tick - 1) if lockstep else (max(st.actions.items())[1] if st.actions else None)
                world.step(None if st.lci_gone else action)
                for j, item in world.take_handovers():
                    handed += 1
                    node.publish(keys.handover(rid, ids[j]), Handover(tick=tick, to=ids[j], seq=handed, item=item))
            if clk.reset or tick == 0:
                for r in st.handovers:
                    st.handovers[r].clear()  # a new episode: objects in flight belong to the old one
            if lockstep and tick > 0 and (clk.reset or not joined):
                # no physics this tick, but sensing still reads teammates' passive-shared values of t-1:
                # wait for every put their poses of t-1 announce (they come with the clock's tick), or
                # the calculated features of a reset tick would depend on what happened to arrive first
                wait_for(lambda: st.ready_to_sense(tick), f"teammates' passive-shared values of tick {tick - 1}")
            peers = Peers(shared={ids.index(r): st.shared_at(r, tick - 1) for r in st.shared if r not in st.gone_robots},
                          poses={ids.index(r): (p.x, p.y, p.yaw) for r in st.poses if r not in st.gone_robots
                                 for p in [st.poses[r].get(tick - 1)] if p is not None},
                          platforms=platforms)
            values = world.sense(rng, peers)
            # the passive-shared features this world senses (a platform may offer more than a task uses)
            svals = {k: (values[k] if joined else absent[k]) for k in shared_names if k in values}
            for name in svals:
                if name not in shared_now or shared_now[name][0] != svals[name]:
                    version += 1
                    shared_now[name] = (svals[name], tick, version)
                    node.publish(keys.shared(rid, name), SharedFeature(tick=tick, value=svals[name], version=version))
            x, y, yaw = world.pose() if joined else world.hidden_pose()
            last = None if (clk.reset or tick == 0) else st.actions.get(tick - 1)
            out = [(keys.pose(rid), Pose(tick=tick, time=clk.time, episode=clk.episode, x=x, y=y, yaw=yaw,
                                         radius=world.radius, shared_version=version, handovers=handed)),
                   (keys.state(rid, "private"), FeatureValues(tick=tick, time=clk.time,
                                                              values={k: values[k] for k in priv},
                                                              shared_version=version))]
            if calc:
                out.append((keys.state(rid, "calculated"), FeatureValues(tick=tick, time=clk.time,
                                                                         values={k: values[k] for k in calc},
                                                                         shared_version=version)))
            out.append((keys.status(rid), RobotStatus(tick=tick, status="executing" if last else "idle", action=last,
                                                      world=world.facts())))
            for key, msg in out:
                node.publish(key, msg)
            sent.clear()
            sent[tick] = out
            st.prune(tick)
            tick += 1
        world.close()
    return 0
