"""Robot process: ``flexmlfd robot CONFIG --id ROBOT``. A thin shell around the task's world
(``sim.world``): it knows no task.

Each tick t (after the clock's tick t): take the objects teammates handed over at t-1; run the action
the LCI chose at t-1 for one tick of physics, with teammates' kinematic copies at their poses of t-1
(which the clock's tick t carries: the clock relays every robot's pose, so a robot hears its teammates'
poses in one message rather than one from each teammate);
publish what the world hands to teammates; sense; publish passive-shared features (only on change),
then private and calculated features, pose and status, all tagged with t. Everything a robot uses at
t was published at t-1, so a lockstep run is deterministic for a seed. At an episode's first tick it
uses nothing its teammates published: that belongs to the episode that ended (``RobotState.peers``).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from fleet import trace
from fleet.bus.keys import Keys
from fleet.bus.messages import ClockTick, FeatureValues, Handover, Pose, RobotStatus, SharedFeature
from fleet.bus.node import Item, Node, id_of
from fleet.bus.trust import out_of_range
from fleet.bus.zconfig import ZenohSettings
from fleet.config import Config
from fleet.domains import ContractError, domain_of, world_of
from fleet.domains.check import check_members
from fleet.domains.interface import Peers
from fleet.lockstep.loop import Waiter

from .robot_state import RobotState, starts_episode

log = logging.getLogger(__name__)
REJOIN_READ_S = 1.5  # a restarted robot reads its teammates' passive-shared values for at most this long


class Robot:
    """The robot process around its world: what it heard (``RobotState``), what it last said, and the
    tick loop (join or rejoin, physics, sensing, publishing) in the order DESIGN.md gives."""

    def __init__(self, cfg: Config, rid: str, node: Node, world, stop):
        self.cfg, self.rid, self.node, self.world, self.stop = cfg, rid, node, world, stop
        self.keys, self.ids = node.keys, cfg.robot_ids
        me = cfg.index_of(rid)
        entries = cfg.robot_entries()
        domain = domain_of(cfg)
        platform = domain.platform(entries[me].platform)
        self.platform_name = platform.name
        self.where = f"robot {rid} (platform {platform.name!r} of domain {domain.name!r})"
        self.rng = np.random.default_rng([cfg.fleet.seed, me, 7])
        mine = cfg.for_robot(rid)  # this robot's own state and action set
        self.priv = [f.name for f in mine.features_of("private")]
        self.calc = [f.name for f in mine.features_of("calculated")]
        # every passive-shared feature the platform offers is published (teammates may compute theirs from
        # it); a robot not yet in the fleet publishes each at its minimum (myBeaconID -1: at no beacon)
        self.shared_names = [f.name for f in platform.features if f.kind == "shared"]
        self.absent = {f.name: f.not_seen for f in platform.features if f.kind == "shared"}
        # what it may publish: the config's ranges for its features, the platform's for the rest
        self.ranges = {f.name: (f.min, f.max) for f in platform.features}
        self.ranges.update({f.name: (f.min, f.max) for f in mine.features})
        self.platforms = {j: e.platform for j, e in enumerate(entries) if j != me}
        self.handed = 0  # objects handed to teammates so far
        self.lockstep = cfg.clock.mode == "lockstep"
        self.st = RobotState(rid, self.ids)
        self.start_s = cfg.start_time(rid)  # staggered: out of the arena, not moving, until this simulated time
        self.joined = self.start_s <= 0
        self.shared_now: dict[str, tuple[float, int, int]] = {}  # name -> (value, tick, version)
        self.version = 0
        self.tick: int | None = None  # the first tick heard: 0, or the clock's current tick after a restart
        self.episode: int | None = None  # the episode of the last tick run
        self.new_episode = False  # the tick being run is the first this robot runs of its episode
        self.sent: dict[int, list] = {}  # the last tick's messages, resent if the clock announces that tick again

    def take(self, item) -> None:
        st, rid, keys = self.st, self.rid, self.keys
        if item.tag == "clock":
            if self.tick is not None and item.msg.tick in self.sent and item.msg.tick == self.tick - 1:
                for key, msg in self.sent[item.msg.tick]:
                    self.node.publish(key, msg)
                return
            st.clock[item.msg.tick] = item.msg
            trace.mark("clock", item.msg.tick)
            for r, p in item.msg.poses.items():
                if r != rid and r in st.poses:
                    st.poses[r][p.tick] = p
        elif item.tag == "action":
            trace.mark("action", item.msg.tick)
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
            for name, (val, t, v) in self.shared_now.items():
                self.node.reply(
                    item, SharedFeature(tick=t, value=val, version=v), key=keys.shared(rid, name), final=False
                )
            item.query.drop()
        elif item.tag == "alive_robot":
            (st.gone_robots.discard if item.msg else st.gone_robots.add)(id_of(item.key))
        elif item.tag == "alive_lci":
            if id_of(item.key) == rid:
                st.lci_gone = not item.msg

    def wait_for(self, ready, what: str) -> bool:
        return Waiter(
            self.node,
            self.take,
            ready,
            what=f"robot {self.rid}: {what}",
            stop=self.stop,
            give_up_s=self.cfg.clock.peer_timeout_s,
        ).run()

    def rejoin(self) -> None:
        """A restart (the fleet runs already): come back where this robot was, its last pose as the clock
        relays it, with the counters (passive-shared version, objects handed over) teammates and the LCI
        compare against."""
        st, tick = self.st, self.tick
        clk = st.clock[tick]
        # teammates' passive-shared values as they are now (put long ago, only on change): read until
        # every version their relayed poses announce is in, for at most REJOIN_READ_S (the first get may
        # go out before this session has routes to them; a teammate restarting too has nothing to give
        # before its first tick, and is heard from at that tick). Between reads this robot answers its
        # own inbox (teammates' reads of its values): two robots restarting at once each waited out the
        # other's unanswered get, 10 times 1.2 s (issue 27)
        deadline = time.monotonic() + REJOIN_READ_S
        while not self.stop.is_set() and time.monotonic() < deadline:
            short = [
                r
                for r, p in clk.poses.items()
                if r in st.shared_version and r not in st.gone_robots and st.shared_version[r] < p.shared_version
            ]
            if not short:
                break
            for key, msg in self.node.get(self.keys.shared_any("*"), None, timeout=0.3):
                self.take(Item("shared", key, msg))
            while not self.node.inbox.empty():
                self.take(self.node.inbox.get())
            if any(st.shared_version[r] < clk.poses[r].shared_version for r in short):
                time.sleep(0.1)
        own = clk.poses.get(self.rid)
        if own is not None:
            self.version, self.handed = own.shared_version, own.handovers
        if not clk.reset:
            restore = getattr(self.world, "resume", None)
            if own is not None and own.episode == clk.episode and restore is not None:
                restore(clk.episode, (own.x, own.y, own.yaw))
            else:
                self.world.reset(clk.episode)  # a world that cannot resume (or no pose): the episode's start
        log.info(
            "robot %s rejoined at tick %d (episode %d) %s",
            self.rid,
            tick,
            clk.episode,
            f"at its last pose of tick {own.tick}" if own is not None else "with no pose of its own",
        )
        self.joined = self.joined or clk.time + 1e-9 >= self.start_s  # a staggered robot that had joined stays
        self.episode = clk.episode  # back in this episode, not starting it (unless the tick is a reset)

    def run(self) -> None:
        st = self.st
        log.info("robot %s up (platform %s, %d substeps per tick)", self.rid, self.platform_name, self.world.substeps)
        while self.tick is None and not self.stop.is_set():
            self.wait_for(lambda: bool(st.clock), "the clock's first tick")
            if st.clock:
                self.tick = min(st.clock)
        if self.tick is not None and self.tick > 0:
            self.rejoin()
        first = self.tick
        while not self.stop.is_set():
            tick = self.tick
            # wall clock: ticks this robot missed (its link was down) are gone; go on from the next it has
            if not self.wait_for(
                lambda tick=tick: tick in st.clock or (not self.lockstep and any(t > tick for t in st.clock)),
                f"clock tick {tick}",
            ):
                if self.stop.is_set():
                    break
                continue
            if tick not in st.clock:
                skipped, self.tick = tick, min(t for t in st.clock if t > tick)
                log.info(
                    "robot %s: missed clock ticks %d..%d, going on from %d", self.rid, skipped, self.tick - 1, self.tick
                )
            clk = st.clock[self.tick]
            if clk.stop:
                break
            self.new_episode = starts_episode(clk, self.tick, self.episode)
            self.physics(clk, first)
            self.sense_and_publish(clk)
            self.episode = clk.episode
            st.prune(self.tick)
            self.tick += 1

    def physics(self, clk: ClockTick, first: int) -> None:
        """One tick of the world: a reset, nothing (not yet joined), or the action of tick-1 with the
        teammates at their poses of tick-1 and the objects they handed over."""
        st, tick, world, ids = self.st, self.tick, self.world, self.ids
        was_joined, self.joined = self.joined, self.joined or clk.time + 1e-9 >= self.start_s
        if self.new_episode:
            world.reset(clk.episode)
        elif not self.joined:
            pass  # not in the fleet yet: no physics, teammates see it outside the arena
        else:
            if not was_joined:
                world.place_self(clk.episode)  # joins now, at its start pose of this episode
            if self.lockstep:
                # teammates' poses come with the clock's tick: wait for what a pose of t-1 announces (a
                # teammate the clock relays at an older pose is gone or restarting: nothing to wait for)
                self.wait_for(lambda: st.ready_to_step(tick, first), f"action and teammates' poses of tick {tick - 1}")
            for r in st.poses:
                p = st.poses[r].get(tick - 1) or (max(st.poses[r].items())[1] if st.poses[r] else None)
                if r in st.gone_robots:
                    world.hide_teammate(ids.index(r))
                elif p is not None and p.episode == clk.episode:
                    world.set_teammates({ids.index(r): (p.x, p.y, p.yaw)})
            for r in st.handovers:  # in the order each sender handed them, senders in robot order
                for h in sorted(st.handovers[r], key=lambda h: h.seq):
                    if h.tick <= tick - 1 or not self.lockstep:
                        try:
                            world.receive(ids.index(r), h.item)
                        except ValueError as exc:  # an object this world cannot take: dropped, said
                            log.warning("robot %s: dropped malformed handover from %s: %s", self.rid, r, exc)
                st.handovers[r] = [h for h in st.handovers[r] if h.tick > tick - 1 and self.lockstep]
            action = st.actions.get(tick - 1) if self.lockstep else (max(st.actions.items())[1] if st.actions else None)
            trace.mark("physics", tick)
            world.step(None if st.lci_gone else action)
            trace.mark("physics_end", tick)
            for j, item in world.take_handovers():
                self.handed += 1
                self.node.publish(
                    self.keys.handover(self.rid, ids[j]), Handover(tick=tick, to=ids[j], seq=self.handed, item=item)
                )
        if self.new_episode:
            for r in st.handovers:
                st.handovers[r].clear()  # a new episode: objects in flight belong to the old one

    def sense_and_publish(self, clk: ClockTick) -> None:
        """Sense with the teammates' passive-shared values of tick-1; put the passive-shared features that
        changed, then pose, private and calculated state and status, all tagged with the tick."""
        st, tick = self.st, self.tick
        if self.lockstep and not self.joined and not self.new_episode:
            # no physics this tick, but sensing still reads teammates' passive-shared values of t-1: wait for
            # every put their poses of t-1 announce (they come with the clock's tick), or the calculated
            # features would depend on what happened to arrive first. An episode's first tick reads none
            # (``RobotState.peers``): what teammates put at t-1 belongs to the episode that ended.
            self.wait_for(lambda: st.ready_to_sense(tick), f"teammates' passive-shared values of tick {tick - 1}")
        values = self.world.sense(self.rng, self.teammates(tick, clk))
        bad = out_of_range(values, self.ranges)
        if bad:  # an error at its source, not a silent drop at the LCI (docs/robot-contract.md)
            raise ContractError(f"{self.where} at tick {tick}: {bad}")
        self.put_shared(values, tick)
        out = self.tick_messages(clk, tick, values)
        for key, msg in out:
            self.node.publish(key, msg)
        trace.mark("published", tick)
        self.sent.clear()
        self.sent[tick] = out

    def teammates(self, tick: int, clk: ClockTick) -> Peers:
        """What this robot senses of its teammates: their passive-shared values and poses of tick-1, of
        this episode only (none at its first tick: ``RobotState.peers``)."""
        ids = self.ids
        shared, poses = self.st.peers(tick, clk, self.new_episode)
        return Peers(
            shared={ids.index(r): v for r, v in shared.items()},
            poses={ids.index(r): (p.x, p.y, p.yaw) for r, p in poses.items()},
            platforms=self.platforms,
        )

    def put_shared(self, values: dict, tick: int) -> None:
        """Put the passive-shared features whose value changed, each with a new version."""
        # the passive-shared features this world senses (a platform may offer more than a task uses)
        svals = {k: (values[k] if self.joined else self.absent[k]) for k in self.shared_names if k in values}
        for name in svals:
            if name not in self.shared_now or self.shared_now[name][0] != svals[name]:
                self.version += 1
                self.shared_now[name] = (svals[name], tick, self.version)
                self.node.publish(
                    self.keys.shared(self.rid, name), SharedFeature(tick=tick, value=svals[name], version=self.version)
                )

    def tick_messages(self, clk: ClockTick, tick: int, values: dict) -> list:
        """The tick's (key, message) puts: pose, private and calculated state, status."""
        st, rid, keys, world = self.st, self.rid, self.keys, self.world
        x, y, yaw = world.pose() if self.joined else world.hidden_pose()
        last = None if self.new_episode else st.actions.get(tick - 1)
        version = self.version
        out = [
            (
                keys.pose(rid),
                Pose(
                    tick=tick,
                    time=clk.time,
                    episode=clk.episode,
                    x=x,
                    y=y,
                    yaw=yaw,
                    radius=world.radius,
                    shared_version=version,
                    handovers=self.handed,
                ),
            ),
            (
                keys.state(rid, "private"),
                FeatureValues(
                    tick=tick, time=clk.time, values={k: values[k] for k in self.priv}, shared_version=version
                ),
            ),
        ]
        if self.calc:
            out.append(
                (
                    keys.state(rid, "calculated"),
                    FeatureValues(
                        tick=tick, time=clk.time, values={k: values[k] for k in self.calc}, shared_version=version
                    ),
                )
            )
        out.append(
            (
                keys.status(rid),
                RobotStatus(tick=tick, status="executing" if last else "idle", action=last, world=world.facts()),
            )
        )
        return out


def main(cfg: Config, rid: str, settings: ZenohSettings) -> int:
    keys = Keys(cfg.fleet.name)
    world = world_of(cfg).make(cfg, rid)
    check_members(world, "world", domain_of(cfg).where)
    log.info("robot %s: world made; opening its Zenoh session", rid)
    with Node(keys, "robot", rid, settings) as node:
        stop = node.stop_on_signals()
        robot = Robot(cfg, rid, node, world, stop)
        node.subscribe(keys.clock(), "clock")
        node.subscribe(keys.action(rid), "action")
        # teammates' puts only: its own shared values and handovers would come straight back. Teammates'
        # poses come with the clock's ticks.
        node.subscribe(keys.shared_any("*"), "shared", remote_only=True)
        node.subscribe(keys.handover("*", "*"), "handover", remote_only=True)
        node.queryable(keys.shared_any(rid), "shared_get", plain=True)
        node.watch_alive("robot", "alive_robot")
        node.watch_alive("lci", "alive_lci")
        # a late joiner reads teammates' current passive-shared values
        for key, msg in node.get(keys.shared_any("*"), None, timeout=0.5):
            robot.take(Item("shared", key, msg))
        robot.run()
        world.close()
    return 0
