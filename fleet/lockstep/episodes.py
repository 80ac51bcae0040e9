"""The one episode judge: when an episode ends, whether it was clean, when training has learned.

Plain logic on plain data, used alike by the clock (fleet/lockstep/clock.py), the in-process trainer
(fleet/inproc/training.py), rules-only runs and offline evaluation (fleet/inproc/worlds.py,
fleet/inproc/offline.py) and the log summary (fleet/logs/reader.py), so that all of them decide an
episode the same way:

- a tick ends the episode when the task's ``episode_done`` holds over the robots that take part: those
  that have joined (``robots.stagger_s``) and are in a mode in which they act (``episode_verdict``);
- an episode is clean when it completed with no request, no demonstration and no correction and
  started with every robot in; ``clock.clean_episodes`` clean episodes in a row: learned (``Episodes``),
  if every robot that acts has also acted on its own policy for ``clock.certify_steps`` steps in a row
  with no request and no correction (each robot's own certificate, not only the fleet's last episodes).
"""

from __future__ import annotations

from fleet import metrics
from fleet.bus.messages import LciEvent, flat
from fleet.config import Config
from fleet.domains import rules_of
from fleet.domains.interface import EPISODE_DONE_FACT


def robot_state(features: dict[str, float], action: str | None, facts: dict | None = None) -> dict:
    """One robot's entry of what ``episode_done`` takes: its features, its action, its world's facts."""
    return {**features, "action": action, "world": facts or {}}


def states_of(events: dict[str, LciEvent], facts: dict[str, dict] | None = None) -> dict[str, dict]:
    """``episode_done``'s input from the LCIs' events of one tick (and the worlds' status facts)."""
    facts = facts or {}
    return {r: robot_state(flat(e.state), e.action, facts.get(r)) for r, e in events.items() if e.state is not None}


def episode_verdict(task, ctx, states: dict[str, dict], modes: dict[str, str], joined) -> bool:
    """Whether this tick ends the episode: the task's ``episode_done`` over the robots that take part,
    i.e. have joined and are in a mode in which they act. A robot the teacher has switched off or to
    manual does not hold the episode up (DESIGN.md); one switched to autonomous does. ``states[rid]``:
    the robot's features with its action (as ``episode_done`` takes them); ``modes[rid]``: its mode."""
    who = [r for r in joined if modes.get(r, "cba") in metrics.ACTIVE]
    return bool(who) and all(r in states for r in who) and task.episode_done({r: states[r] for r in who}, ctx)


class Episodes:
    """Episode bookkeeping on plain data."""

    def __init__(
        self, tick_s: float, max_episode_s: float, all_in_s: float = 0.0, clean_needed: int = 1, certify_steps: int = 0
    ):
        self.tick_s, self.max_ticks = tick_s, max(1, int(round(max_episode_s / tick_s)))
        self.all_in_s = all_in_s  # staggered robots: only an episode started with every robot in can be clean
        self.clean_needed = clean_needed  # learned: this many clean episodes in a row (DESIGN.md: one)
        self.certify_steps = certify_steps  # ... and every acting robot this many clean steps in a row
        self.streak: dict[str, int] = {}  # robot -> steps in a row on its policy, no request, no correction
        self.modes: dict[str, str] = {}  # robot -> its mode at the last tick
        self.seen_corrections: dict[str, int] = {}
        self.clean_run = 0
        self.episode = 0
        self.start_tick = 0
        self.start_counts: dict[str, tuple[int, int]] | None = None
        self.requests = 0
        self.list: list[dict] = []
        self.learned = False
        self.pending_verdict: dict | None = None

    def counts(self, events: dict[str, LciEvent]) -> dict[str, tuple[int, int]]:
        return {r: (e.demonstrations, e.corrections) for r, e in events.items()}

    def count_steps(self, events: dict[str, LciEvent]) -> None:
        """Each robot's run of steps acted on its own policy (kind ``autonomous``: CBA was confident, or
        the robot is in autonomous mode) with no request, no demonstration and no correction in between.
        A robot off or in manual mode starts again from 0 when it is back."""
        for r, e in events.items():
            self.modes[r] = e.mode
            corrected = e.corrections > self.seen_corrections.get(r, e.corrections)
            self.seen_corrections[r] = e.corrections
            if e.mode not in metrics.ACTIVE or corrected or e.kind in ("request", "waiting", "demonstrated"):
                self.streak[r] = 0
            elif e.kind == "autonomous":
                self.streak[r] = self.streak.get(r, 0) + 1

    def uncertified(self) -> dict[str, int]:
        """The robots that act but have not yet acted ``certify_steps`` clean steps in a row: robot -> its run."""
        if self.certify_steps <= 0:
            return {}
        return {
            r: n
            for r, n in sorted(self.streak.items())
            if self.modes.get(r) in metrics.ACTIVE and n < self.certify_steps
        }

    def on_tick(self, tick: int, now: float, events: dict[str, LciEvent], done: bool) -> bool:
        """Record tick ``tick``; return True if the next tick starts a new episode."""
        counts = self.counts(events)
        if self.pending_verdict is not None:  # first tick of the next episode: the counts cover the last
            v = self.pending_verdict
            demos = sum(counts[r][0] - v["counts"][r][0] for r in counts if r in v["counts"])
            corrs = sum(counts[r][1] - v["counts"][r][1] for r in counts if r in v["counts"])
            v["record"].update(demonstrations=demos, corrections=corrs)
            v["record"]["clean"] = (
                v["record"]["completed"]
                and demos == 0
                and corrs == 0
                and v["record"]["requests"] == 0
                and v["record"]["start_tick"] * self.tick_s + 1e-9 >= self.all_in_s
            )
            self.clean_run = self.clean_run + 1 if v["record"]["clean"] else 0
            if not self.learned and self.clean_run >= self.clean_needed:
                short = self.uncertified()
                if short:  # the fleet's episodes are clean, but not every robot has shown enough yet
                    v["record"]["uncertified"] = short
                else:
                    self.learned = True
                    v["record"]["learned"] = True
            self.pending_verdict = None
        self.count_steps(events)
        if self.start_counts is None:
            self.start_counts = counts
        self.requests += sum(1 for e in events.values() if e.kind == "request")
        timed_out = tick - self.start_tick + 1 >= self.max_ticks
        if done or timed_out:
            rec = {
                "episode": self.episode,
                "start_tick": self.start_tick,
                "end_tick": tick,
                "duration_s": (tick - self.start_tick + 1) * self.tick_s,
                "end_time": now + self.tick_s,
                "completed": bool(done),
                "requests": self.requests,
            }
            self.list.append(rec)
            self.pending_verdict = {"record": rec, "counts": self.start_counts}
            self.episode += 1
            self.start_tick = tick + 1
            self.start_counts = None
            self.requests = 0
            return True
        return False


class ReportedDone:
    """The episode rule of a domain without task rules (one a person teaches): an episode is done when
    a robot's world reports it (its fact ``episode_done`` set) or the teacher ends it at the page (the
    clock's ``EpisodeEnd`` input)."""

    uses_world_facts = True

    def context(self, cfg) -> None:
        return None

    def episode_done(self, states: dict[str, dict], ctx) -> bool:
        return any(s.get("world", {}).get(EPISODE_DONE_FACT, 0.0) >= 0.5 for s in states.values())


def episode_rule(cfg: Config):
    """What decides a config's episodes: its domain's rules, or ``ReportedDone`` without them."""
    return rules_of(cfg) or ReportedDone()


class Judge:
    """The episode judge of one fleet: the task's rule, who has joined when, the episode bookkeeping."""

    def __init__(self, cfg: Config):
        self.task = episode_rule(cfg)
        self.ctx = self.task.context(cfg)
        self.ids = cfg.robot_ids
        self.starts = {r: cfg.start_time(r) for r in self.ids}  # once: cfg.start_time rebuilds the robot list
        self.episodes = Episodes(
            cfg.clock.tick_s,
            cfg.clock.max_episode_s,
            cfg.all_started_s,
            cfg.clock.clean_episodes,
            cfg.clock.certify_steps,
        )

    def joined(self, now: float | None) -> list[str]:
        """The robots in the fleet at simulated time ``now`` (None: all, as in an unstaggered fleet)."""
        return [r for r in self.ids if now is None or now + 1e-9 >= self.starts[r]]  # all unless staggered

    def done(self, now: float | None, states: dict[str, dict], modes: dict[str, str] | None = None) -> bool:
        """Whether ``states`` (robot -> ``robot_state``) end the episode at simulated time ``now``
        (None: every robot is in, as in fresh episodes in one process)."""
        return episode_verdict(self.task, self.ctx, states, modes or {}, self.joined(now))

    def tick(
        self,
        tick: int,
        now: float,
        events: dict[str, LciEvent],
        facts: dict[str, dict] | None = None,
        ended: bool = False,
    ) -> tuple[bool, bool]:
        """Judge tick ``tick`` from the LCIs' events: (done, reset: the next tick starts a new episode).
        ``ended``: a teacher ended the episode at the page (it counts as completed: the teacher judged it)."""
        done = ended or self.done(now, states_of(events, facts), {r: e.mode for r, e in events.items()})
        return done, self.episodes.on_tick(tick, now, events, done)
