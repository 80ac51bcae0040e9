"""What the teacher's page shows, as plain data: the fleet's live state folded from the messages the
GUI node hears. No Zenoh here and no learning state: everything is rebuilt from what the robots,
LCIs and the clock publish, so any number of pages (and a restarted GUI) see the same thing.

``FleetView.snapshot()`` is the JSON the page renders.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fleet import metrics
from fleet.bus.messages import PER_TICK, ClockTick, DemoRequest, LciEvent, Pose, RobotStatus
from fleet.teacher.selection import Pending, SelectionState, get_selection, scale

# autonomous steps a panel keeps (tick, action, confidence): what a correction can name. 24: 12 s at speed 2,
# long enough for one person busy with other robots to come back to a step (docs/results/person_at_page.md);
# the page shows the newest two rows and scrolls to the rest
STRIP = 24
EPISODES = 4  # episodes a panel counts requests and corrections of (the last ones, the current one last)
WITHDRAW_REASONS = {
    "confident": "another label made the policy sure of it",
    "episode": "a new episode began",
    "mode": "the mode was switched",
    "answered": "answered",
}


def bar(robot_alive: bool, lci_alive: bool, pending: bool, replay: bool = False, finished: bool = False) -> str:
    """The paper's colour bar: not connected / waiting for a demonstration / executing; in a replay
    (nobody alive, nothing to command) a robot is "replay", or "waiting" while its recorded request is;
    once the session has ended, "finished"."""
    if finished:
        return "finished"
    if replay:
        return "waiting" if pending else "replay"
    if not (robot_alive and lci_alive):
        return "disconnected"
    return "waiting" if pending else "executing"


def feature_meta(kind: str, type_: str, unit: str = "", unseen: float | None = None) -> dict:
    """How the page shows a feature: its unit and the value that means "not seen", both as the robot's
    platform declares them (``fleet.domains.interface.FeatureSpec``: ``unit``, ``absent``)."""
    return {"kind": kind, "type": type_, "unit": unit, "unseen": unseen}


def can_act(
    mode: str | None,
    lci_alive: bool,
    pending: bool,
    last_autonomous: bool,
    records: int,
    replay: bool = False,
    finished: bool = False,
) -> dict[str, bool]:
    """Which of a panel's controls can act now, by the LCI's own rules (lci/cba.py): a demonstration in
    manual mode, or in cba / non_interactive with a request pending; a correction of an autonomous step
    in cba, autonomous or non_interactive; an undo while a record is left to undo; a mode change while
    the LCI is there. Nothing in a replay or once the session has ended."""
    live = lci_alive and not replay and not finished
    return {
        "demonstrate": live and (mode == "manual" or (mode in ("cba", "non_interactive") and pending)),
        "correct": live and mode in ("cba", "autonomous", "non_interactive") and last_autonomous,
        "undo": live and records > 0,
        "mode": live,
    }


def mode_hint(mode: str | None, episodes: list[dict], rule: tuple[int, int, int]) -> dict | None:
    """When the docs' rule for a mode switch holds (README, "Configuration"; the simulated teacher's
    ``autonomy_after``, ``autonomy_requests``, ``cba_after``): a robot in CBA whose last k whole episodes,
    each spent in CBA, asked at most q times and needed no correction has shown it knows the task (to
    autonomous); an autonomous robot corrected j times in its current episode should ask again (to CBA).
    A robot sent back to CBA starts its k episodes again (as the simulated teacher's streak does): no
    hint to autonomous in an episode it has been autonomous in (else the two hints alternate for the
    rest of the episode, the correction still counted). ``episodes``: the robot's episodes, oldest
    first, each {episode, requests, corrections, modes, done}. None: no switch to suggest (or the rule
    is off, k = 0 / j = 0)."""
    k, q, j = rule
    if mode == "cba" and k > 0:
        whole = [e for e in episodes if e["done"]][-k:]
        now = episodes[-1] if episodes and not episodes[-1]["done"] else None
        if (
            len(whole) == k
            and all(e["modes"] == ["cba"] and e["requests"] <= q and e["corrections"] == 0 for e in whole)
            and (now is None or "autonomous" not in now["modes"])
        ):
            return {
                "to": "autonomous",
                "why": f"last {k} episodes in CBA: at most {q} request{'s' * (q != 1)}, no correction",
            }
    if mode == "autonomous" and j > 0 and episodes and not episodes[-1]["done"]:
        n = episodes[-1]["corrections"]
        if n >= j:
            return {"to": "cba", "why": f"{n} correction{'s' * (n != 1)} in this episode"}
    return None


def panel_order(robots: list[str], waiting: list[str]) -> list[str]:
    """The panels' order: the waiting robots first, in the order the selection function takes their
    requests (``FleetView.queue``), then the others in the config's order."""
    first = [r for r in waiting if r in robots]
    return first + [r for r in robots if r not in first]


def queue_order(
    pending: list[Pending],
    selection: str,
    last: str | None,
    robots: list[str],
    seed: int = 0,
    now: float = 0.0,
    waited: dict[str, float] | None = None,
    radius: float = 0.1,
) -> list[str]:
    """The pending requests in the order the selection function f(D) would take them, one after the
    other (for ``random``, one fixed draw per call)."""
    select = get_selection(selection)
    state = SelectionState(
        rng=np.random.default_rng(seed),
        last=last,
        robots=list(robots),
        now=now,
        waited=dict(waited or {}),
        radius=radius,
    )
    left = list(pending)
    out: list[str] = []
    while left:
        rid = select(left, state)
        out.append(rid)
        state.last = rid
        left = [p for p in left if p.robot != rid]
    return out


@dataclass
class RobotView:
    id: str
    platform: str = ""
    actions: list[str] = field(default_factory=list)  # this robot's own actions (a heterogeneous fleet)
    features: dict[str, str] = field(default_factory=dict)  # its own features: name -> kind, in order
    ranges: list[tuple[float, float]] = field(default_factory=list)
    meta: dict[str, dict] = field(default_factory=dict)  # name -> feature_meta (unit, "not seen" value)
    robot_alive: bool = False
    lci_alive: bool = False
    mode: str | None = None
    kind: str | None = None  # the LCI's last per-tick event
    action: str | None = None  # what the robot executes now
    tick: int | None = None
    episode: int = 0
    policy: str = ""
    state: dict[str, dict[str, float]] = field(default_factory=dict)  # by kind: private / shared / calculated
    confidence: float | None = None
    confident: bool | None = None  # the policy's own test passed for the action (False: it is unsure)
    request: DemoRequest | None = None
    pending_id: int | None = None  # the request its last per-tick event says is pending
    held: bool = False  # a teacher holds it still (its last per-tick event says so)
    withdrawn: dict | None = None  # its last request withdrawn unanswered: {id, tick, time, reason, mode}
    last_autonomous: dict | None = None  # {tick, action}: its last autonomous step
    recent: deque = field(default_factory=lambda: deque(maxlen=STRIP))  # its last autonomous steps
    episodes: dict = field(default_factory=dict)  # episode -> {requests, corrections, modes}: the last ones
    last_manual: dict | None = None  # {tick, action}: the last step the teacher drove in manual mode
    demonstrations: int = 0
    corrections: int = 0
    undos: int = 0
    pose: dict | None = None
    status: str | None = None


class FleetView:
    """The fleet as the page shows it; every ``on_*`` folds one message in and bumps ``version``."""

    def __init__(
        self,
        fleet: str,
        robots: list[tuple[str, str]],
        actions: list[str],
        features: dict[str, str],
        selection: str,
        tick_s: float,
        window_s: float,
        arena: dict,
        teacher: str,
        clock_mode: str,
        activity: int = 60,
        refresh_s: float = 0.5,
        wall=time.monotonic,
        ranges: list[tuple[float, float]] | None = None,
        policy_of: dict[str, str] | None = None,
        settle_radius: float = 0.1,
        spaces: dict[str, dict] | None = None,
        replay: bool = False,
        mode_rule: tuple[int, int, int] = (0, 0, 0),
    ):
        """``spaces``: per robot {"actions", "features" (name -> kind), "ranges", "meta"} where robots
        differ; a robot not in it has the fleet-wide ``actions``, ``features`` and ``ranges``. ``replay``:
        the page watches a replayed log (nobody to command, nobody's liveliness). ``mode_rule``: the docs'
        rule for mode switches, (autonomy_after, autonomy_requests, cba_after), for ``mode_hint``."""
        self.replay, self.mode_rule = replay, tuple(mode_rule)
        self.fleet, self.actions, self.features = fleet, list(actions), dict(features)
        self.selection, self.tick_s, self.window_s = selection, tick_s, window_s
        self.arena, self.teacher, self.clock_mode = arena, teacher, clock_mode
        self.ranges, self.policy_of, self.settle_radius = list(ranges or []), dict(policy_of or {}), settle_radius
        self.spaces = dict(spaces or {})
        self.robots: dict[str, RobotView] = {rid: self._new(rid, platform) for rid, platform in robots}
        self.waited: dict[str, float] = {}  # per robot: waiting of its answered requests (longest_wait)
        self.policy_alive = False
        self.clock: ClockTick | None = None
        self.records: list[metrics.EventRecord] = []
        self.activity: deque = deque(maxlen=activity)
        self.last_answered: str | None = None
        self.finished = False
        self.end: dict | None = None  # once the session has ended: the verdict, the summary, the files
        self.version = 0
        self._figures: dict | None = None
        self._figures_at = -1
        self._figures_wall = -1e9
        self.refresh_s, self.wall = refresh_s, wall  # record-based figures: recomputed at most every refresh_s

    def _new(self, rid: str, platform: str = "") -> RobotView:
        sp = self.spaces.get(rid, {})
        return RobotView(
            rid,
            platform,
            actions=list(sp.get("actions", self.actions)),
            features=dict(sp.get("features", self.features)),
            ranges=list(sp.get("ranges", self.ranges)),
            meta=dict(sp.get("meta", {})),
        )

    def actions_of(self, rid: str) -> list[str]:
        return self.robots[rid].actions if rid in self.robots else list(self.actions)

    def robot(self, rid: str) -> RobotView:
        if rid not in self.robots:  # a robot the config did not name (a replay of another fleet)
            self.robots[rid] = self._new(rid)
        return self.robots[rid]

    # ------------------------------------------------------------ folding messages in
    def on_clock(self, msg: ClockTick) -> None:
        self.clock = msg
        self.finished = msg.stop
        self.version += 1

    def _episode(self, r: RobotView, episode: int, mode: str) -> dict:
        """The counts of ``r``'s episode (made when first heard of; the oldest beyond EPISODES dropped)."""
        e = r.episodes.get(episode)
        if e is None:
            e = r.episodes[episode] = {"requests": 0, "corrections": 0, "modes": []}
            for old in sorted(r.episodes)[:-EPISODES]:
                del r.episodes[old]
        if mode not in e["modes"]:
            e["modes"].append(mode)
        return e

    def on_event(self, ev: LciEvent) -> None:
        r = self.robot(ev.robot)
        r.mode, r.policy, r.episode = ev.mode, ev.policy, ev.episode
        r.demonstrations, r.corrections, r.undos = ev.demonstrations, ev.corrections, ev.undos
        if ev.kind in PER_TICK:
            if r.tick is not None and ev.tick < r.tick:
                return  # an older tick's event (a copy put again): the panel shows the newest tick only
            r.kind, r.tick, r.action, r.confidence = ev.kind, ev.tick, ev.action, ev.confidence
            r.confident = ev.confident
            r.pending_id = ev.request_id if ev.pending else None
            r.held = ev.held
            e = self._episode(r, ev.episode, ev.mode) if ev.kind != "idle" or ev.mode != "off" else None
            if e is not None and ev.kind == "request":
                e["requests"] += 1
            if ev.state is not None:
                r.state = {
                    "private": dict(ev.state.private),
                    "shared": dict(ev.state.shared),
                    "calculated": dict(ev.state.calculated),
                }
            if ev.kind == "autonomous":
                r.last_autonomous = {"tick": ev.tick, "action": ev.action}
                r.recent.append(
                    {
                        "tick": ev.tick,
                        "episode": ev.episode,
                        "action": ev.action,
                        "confidence": ev.confidence,
                        "confident": ev.confident,
                        "corrected": None,
                    }
                )
            elif ev.kind == "manual":
                r.last_manual = {"tick": ev.tick, "action": ev.action}
            if not ev.pending or (r.request is not None and r.request.request_id != ev.request_id):
                r.request = None  # the request the tick's event names is the one pending
            self.records.append(metrics.EventRecord.of(ev))
        else:
            if ev.kind == "demonstration":
                self.last_answered = ev.robot
            if ev.kind == "correction":
                self._episode(r, ev.episode, ev.mode)["corrections"] += 1
                for s in r.recent:
                    if s["tick"] == ev.step:
                        s["corrected"] = ev.action
            self.activity.appendleft(
                {"time": ev.time, "robot": ev.robot, "kind": ev.kind, "action": ev.action, "mode": ev.mode}
            )
        self.version += 1

    def on_request(self, req: DemoRequest) -> None:
        r = self.robot(req.robot)
        if req.pending:
            if r.request is None or req.request_id >= r.request.request_id:
                r.request = req
                r.withdrawn = None
        elif r.request is not None and r.request.request_id == req.request_id:
            if req.reason == "answered":
                self.waited[req.robot] = self.waited.get(req.robot, 0.0) + max(0.0, self.now() - req.time)
            else:  # withdrawn unanswered: the panel says so, and why
                r.withdrawn = {"id": req.request_id, "tick": req.tick, "time": self.now(), "reason": req.reason}
            r.request = None
        self.version += 1

    def on_pose(self, rid: str, p: Pose) -> None:
        self.robot(rid).pose = {"x": p.x, "y": p.y, "yaw": p.yaw, "r": p.radius, "tick": p.tick}
        self.version += 1

    def on_status(self, rid: str, s: RobotStatus) -> None:
        self.robot(rid).status = s.status
        self.version += 1

    def on_alive(self, role: str, ident: str, present: bool) -> None:
        if role == "robot":
            self.robot(ident).robot_alive = present
        elif role == "lci":
            r = self.robot(ident)
            r.lci_alive = present
            if not present:
                r.request = None  # its pending request died with it
        elif role == "policy":
            self.policy_alive = present
        self.version += 1

    # ------------------------------------------------------------ what the page shows
    def now(self) -> float:
        return self.clock.time if self.clock else 0.0

    def queue(self) -> list[dict]:
        pend = [
            (r.id, r.request) for r in self.robots.values() if r.request is not None and (r.lci_alive or self.replay)
        ]
        order = list(self.robots)
        d = [
            Pending(
                rid,
                q.request_id,
                q.time,
                q.confidence,
                order.index(rid),
                scale(q.state.vector, self.robots[rid].ranges if rid in self.robots else self.ranges),
                self.policy_of.get(rid, rid),
            )
            for rid, q in pend
        ]
        by_id = dict(pend)
        now = self.now()
        return [
            {
                "robot": rid,
                "request_id": by_id[rid].request_id,
                "since": by_id[rid].time,
                "wait_s": round(max(0.0, now - by_id[rid].time), 3),
                "recommendation": by_id[rid].recommendation,
                "confidence": by_id[rid].confidence,
            }
            for rid in queue_order(
                d, self.selection, self.last_answered, order, now=now, waited=self.waited, radius=self.settle_radius
            )
        ]

    def figures(self) -> dict:
        """Live figures, from the same metric functions as summary.json (the record-based ones are
        recomputed only when new ticks came in)."""
        n = len(self.records)
        now = self.wall()
        if self._figures is None or (self._figures_at != n and now - self._figures_wall >= self.refresh_s):
            rec = self.records
            per_robot_auto = {}
            for rid in self.robots:
                s = metrics.autonomy_series(rec, self.tick_s, self.window_s, robot=rid)
                per_robot_auto[rid] = s[-1][1] if s else 0.0
            self._figures = {
                "autonomy": per_robot_auto,
                "autonomy_series": metrics.autonomy_series(rec, self.tick_s, self.window_s)[-200:],
                "longest_request_period_s": metrics.longest_request_period(rec, self.tick_s),
                "mean_wait_s": round(metrics.mean_wait(rec, self.tick_s), 3),
            }
            self._figures_at, self._figures_wall = n, now
        demos = {rid: r.demonstrations for rid, r in self.robots.items()}
        return {
            **self._figures,
            "demonstrations": demos,
            "demonstrations_total": sum(demos.values()),
            "corrections_total": sum(r.corrections for r in self.robots.values()),
        }

    def episodes_json(self, r: RobotView) -> list[dict]:
        """``r``'s last episodes, oldest first: requests, corrections, the modes it was in, and whether
        the episode is over (a later one has begun)."""
        current = self.clock.episode if self.clock else max(r.episodes, default=0)
        return [{"episode": k, **r.episodes[k], "done": k < max(current, r.episode)} for k in sorted(r.episodes)]

    def robot_json(self, r: RobotView) -> dict[str, Any]:
        """One robot's panel in the snapshot: every value of it from the same tick (``tick``: the last
        per-tick event's; a request newer than it shows its own tick and state)."""
        req = r.request
        waiting = req is not None or r.pending_id is not None
        episodes = self.episodes_json(r)
        return {
            "id": r.id,
            "platform": r.platform,
            "actions": r.actions,
            "features": r.features,
            "meta": r.meta,
            "robot_alive": r.robot_alive,
            "lci_alive": r.lci_alive,
            "bar": "held"
            if r.held and not waiting and bar(r.robot_alive, r.lci_alive, False) == "executing" and not self.finished
            else bar(r.robot_alive, r.lci_alive, waiting, self.replay, self.finished),
            "held": r.held,
            "can": can_act(
                r.mode,
                r.lci_alive,
                req is not None,  # a request whose state the page shows
                bool(r.recent),
                r.demonstrations + r.corrections - r.undos,
                self.replay,
                self.finished,
            ),
            "mode": r.mode,
            "kind": r.kind,
            "action": r.action,
            "tick": r.tick,
            "episode": r.episode,
            "policy": r.policy,
            "state": r.state,
            "confidence": r.confidence,
            "confident": r.confident,
            "status": r.status,
            "pending_id": r.pending_id,
            "withdrawn": r.withdrawn,
            "request": None
            if req is None
            else {
                "id": req.request_id,
                "tick": req.tick,
                "since": req.time,
                "recommendation": req.recommendation,
                "confidence": req.confidence,
                "tau_conf": req.tau_conf,
                # the suggestion is one to follow only if the policy reached its own bar for it
                "sure": req.confidence is not None and req.tau_conf is not None and req.confidence >= req.tau_conf,
                "state": {"private": req.state.private, "shared": req.state.shared, "calculated": req.state.calculated},
            },
            "last_autonomous": r.last_autonomous,
            "recent": list(r.recent),
            "episodes": episodes,
            "hint": None if self.finished or self.replay else mode_hint(r.mode, episodes, self.mode_rule),
            "last_manual": r.last_manual,
            "demonstrations": r.demonstrations,
            "corrections": r.corrections,
            "undos": r.undos,
            "pose": r.pose,
        }

    def snapshot(self) -> dict[str, Any]:
        queue = self.queue()
        robots = [self.robot_json(r) for r in self.robots.values()]
        c = self.clock
        return {
            "fleet": self.fleet,
            "actions": self.actions,
            "features": self.features,
            "selection": self.selection,
            "teacher": self.teacher,
            "clock_mode": self.clock_mode,
            "arena": self.arena,
            "clock": None if c is None else {"tick": c.tick, "time": c.time, "episode": c.episode},
            "finished": self.finished,
            "end": self.end,
            "policy_alive": self.policy_alive,
            "robots": robots,
            "queue": queue,
            "order": panel_order(list(self.robots), [q["robot"] for q in queue]),
            "replay": self.replay,
            "figures": self.figures(),
            "activity": list(self.activity),
            "version": self.version,
        }
