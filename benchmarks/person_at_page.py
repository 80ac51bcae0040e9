"""A person model teaching a fleet from the real page (issue 29): ``flexmlfd run --teacher human`` in wall
time, the teacher's page in headless Chromium at 1366x768, and a model of one person at it.

The person reads only the page (the panels' text and the values they show), knows the task's rules (it
judges with the task's oracle, as a person who knows the task would) and does one thing at a time:

- a wrong autonomous step it saw (the step a panel showed while it was looking, its action not acceptable
  to the rules) is corrected at that step: after a reaction time it finds the step in the panel's strip
  by its tick, clicks it (the strip holds still under the pointer) and relabels it by click or Shift+digit;
- else it answers the first waiting panel after a reaction time, by ``n`` and a digit or by a click;
- else it follows the page's hint for a mode switch (the docs' rule).

A click is aimed where the target was ``aim`` seconds before (visuomotor latency): a panel that moved
under the pointer later than that is missed, as a person would miss it. Everything is counted: labels,
request shown -> acknowledged (wall), wrong steps seen vs corrected at the step judged, corrections that
landed on another tick (the robots' logs), whether the first panel was the queue's head at each answer,
clicks the page did not send, and the learned policies on fresh episodes (``evaluate``), beside the
simulated teacher's labels for the same config (the in-process trainer).

    .venv/bin/python benchmarks/person_at_page.py --robots 7 --policy individual --speed 2 --out runs/person-7
    .venv/bin/python benchmarks/person_at_page.py --quick --out runs/person-quick    # 2 robots, to learned
    .venv/bin/python benchmarks/person_at_page.py --grid --out runs/person-grid      # 3 and 7, both, speed 1-3
"""

# No `from __future__ import annotations`: tests/fleet/test_gui_person.py loads this file by path, without a
# sys.modules entry, and @dataclass then fails on string annotations (AttributeError: 'NoneType' object has no
# attribute '__dict__'); Python 3.11 evaluates these annotations as they are.
import argparse
import json
import os
import signal
import statistics
import sys
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.config import load_config  # noqa: E402
from fleet.launch.launcher import overrides_from, run  # noqa: E402

CONFIG = "beacon_homing"
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run", "--disable-quic"]  # fmt: skip

READ = """() => {
  const at = (e) => { if (!e) return null; const b = e.getBoundingClientRect();
                      return b.width > 0 && b.height > 0 ? [b.x + b.width / 2, b.y + b.height / 2] : null; };
  // a strip chip is seen (and can be clicked) only inside its strip's box: older ones are scrolled away
  const seen = (c) => { const b = c.getBoundingClientRect(), s = c.parentElement.getBoundingClientRect();
                        return b.top >= s.top - 1 && b.bottom <= s.bottom + 1 ? at(c) : null; };
  const buttons = (p, op) => Object.fromEntries([...p.querySelectorAll(`button[data-op="${op}"]`)]
      .map(b => [b.dataset.action, {at: at(b), enabled: !b.disabled}]));
  return {
    t: performance.now() / 1000,
    panels: [...document.querySelectorAll('#robots .panel')].map(p => ({
      robot: p.dataset.robot, bar: p.dataset.bar, mode: p.dataset.mode, pending: p.dataset.pending,
      reqTick: p.dataset.reqTick, kind: p.dataset.kind, tick: p.dataset.tick, action: p.dataset.action,
      rank: p.dataset.rank, hint: p.dataset.hint, target: p.dataset.target, rec: p.dataset.rec || null,
      features: Object.fromEntries([...p.querySelectorAll('[data-feature]')]
        .filter(c => c.dataset.value !== undefined).map(c => [c.dataset.feature, Number(c.dataset.value)])),
      demo: buttons(p, "demonstration"), corr: buttons(p, "correction"),
      strip: [...p.querySelectorAll('.strip .step')].map(c => ({tick: Number(c.dataset.tick),
                                                              corrected: c.dataset.corrected, at: seen(c)})),
      stripAt: at(p.querySelector('.strip')),
      hintAt: at(p.querySelector('.hint-btn')), held: p.dataset.held || "",
      holdAt: at(p.querySelector('button.hold')),
    })),
    queue: [...document.querySelectorAll('#queue li[data-robot]')].map(li => li.dataset.robot),
    finished: document.body.dataset.finished || "",
    selected: document.body.dataset.selected || "",
    end: (document.getElementById('end') || {}).innerText || "",
  };
}"""


def panel_of(v: dict, robot: str) -> dict | None:
    """A robot's panel in a read of the page (None: not on it)."""
    return next((q for q in v["panels"] if q["robot"] == robot), None)


@dataclass
class Person:
    """How the modelled person behaves (wall seconds)."""

    demo_reaction: tuple[float, float] = (1.5, 3.0)  # request on the first panel -> the answer's key or click
    corr_reaction: tuple[float, float] = (1.5, 2.5)  # a wrong step seen -> its correction begins
    mode_reaction: tuple[float, float] = (1.0, 2.0)  # a hint seen -> the switch
    hold: bool = True  # hold a robot seen erring (the page's hold), correct what it saw, then let it go on
    hold_reaction: tuple[float, float] = (1.0, 1.5)  # a wrong step seen -> the hold click
    next_correction: tuple[float, float] = (0.4, 0.8)  # a held robot: one correction -> the next
    aim: tuple[float, float] = (0.3, 0.6)  # a click lands where its target was this long ago
    glance_s: float = 0.15  # how often the page is read
    inputs: str = "mixed"  # keys | clicks | mixed (alternate)
    seed: int = 1


@dataclass
class Plan:
    kind: str  # demonstration | correction | mode | hold | release
    robot: str
    due: float
    action: str
    request: int | None = None
    tick: int | None = None
    head: bool = False  # a demonstration: the first panel was the queue's head when read


@dataclass
class Tally:
    demonstrations: int = 0
    corrections: int = 0
    modes: int = 0
    holds: int = 0
    waits: list = field(default_factory=list)  # request first shown -> acknowledged (wall s)
    answers_head_first: int = 0  # answers at which the first panel was the queue's head
    answers_checked: int = 0
    not_sent: int = 0  # clicks or keys the page did not send (a panel that just moved or changed, ...)
    refused: int = 0  # commands the LCI refused
    misdirected: int = 0  # an acknowledged demonstration for another robot or request than the one read
    withdrawn_before: int = 0  # requests withdrawn while the person was about to answer
    head_moved: int = 0  # n selected another robot than the one read
    wrong_seen: int = 0
    wrong_corrected: int = 0  # at the step judged (acknowledged with its tick)
    wrong_lost: int = 0  # had left the strip when the person came to it
    corrections_other_tick: int = 0  # from the logs: a correction whose tick is not the one the person judged
    errors: list = field(default_factory=list)
    outcomes: dict = field(default_factory=dict)  # how each wrong step seen ended: outcome -> count


def rules(cfg):
    try:
        from fleet.domains import rules_of

        return rules_of(cfg)
    except ImportError:  # before domains were plug-ins
        from fleet.tasks import get_task

        return get_task(cfg.fleet.task)


class PersonAtPage:
    def __init__(self, page, cfg, person: Person, acks: list, sent: list):
        self.page, self.cfg, self.p = page, cfg, person
        self.task = rules(cfg)
        self.ctx = self.task.context(cfg)
        for_robot = getattr(self.task, "for_robot", None)
        self.ctxs = {r: (for_robot(self.ctx, r) if for_robot else self.ctx) for r in cfg.robot_ids}
        self.rng = np.random.default_rng([person.seed, 29])
        self.acks, self.sent = acks, sent
        self.t = Tally()
        self.views: deque = deque(maxlen=40)  # recent reads, for aiming
        self.first_shown: dict[tuple[str, int], float] = {}
        self.wrong: dict[tuple[str, int], dict] = {}  # (robot, tick) -> {seen, best, state: open|done|lost}
        self.intended: dict[tuple[str, int], int] = {}  # (robot, seq) of a correction -> the tick judged
        self.attempted: dict[tuple[str, int], str] = {}  # (robot, tick) -> the label of a correction begun
        self.plan: Plan | None = None
        self.holding: set[str] = set()  # robots this person holds still
        self.n_inputs = 0
        self.t0 = time.monotonic()

    # ------------------------------------------------------------ reading
    def now(self) -> float:
        return time.monotonic() - self.t0

    def read(self) -> dict:
        v = self.page.evaluate(READ)
        v["wall"] = self.now()
        self.views.append(v)
        for p in v["panels"]:
            if p["pending"]:
                self.first_shown.setdefault((p["robot"], int(p["pending"])), v["wall"])
        return v

    def complete(self, p: dict) -> bool:
        return len(p["features"]) == len(self.cfg.for_robot(p["robot"]).features)

    def judge(self, p: dict) -> tuple[str, list[str]]:
        return self.task.oracle(p["features"], self.ctxs[p["robot"]])

    def answer(self, p: dict) -> str:
        """What the person demonstrates for a request: as the simulated teacher does, the task's choice
        given the suggestion the page shows (beacon homing: the suggestion when the rules accept it)."""
        choose = getattr(self.task, "demonstration", None)
        if choose is not None:
            return choose(p["features"], self.ctxs[p["robot"]], p["rec"])
        return self.judge(p)[0]

    def see_wrong_steps(self, v: dict) -> None:
        """The steps the panels show now: a wrong autonomous one is noted (seen)."""
        for p in v["panels"]:
            if p["bar"] != "executing" or p["kind"] != "autonomous" or not p["tick"] or not self.complete(p):
                continue
            key = (p["robot"], int(p["tick"]))
            if key in self.wrong:
                continue
            best, ok = self.judge(p)
            if p["action"] not in ok:
                self.wrong[key] = {"seen": v["wall"], "best": best, "action": p["action"], "state": "open",
                                   "mode": p["mode"]}  # fmt: skip
                self.t.wrong_seen += 1

    def aimed(self, robot: str, where) -> list | None:
        """Where the person aims: the target's position ``aim`` seconds ago (``where(panel)``)."""
        lag = float(self.rng.uniform(*self.p.aim))
        cut = self.now() - lag
        for v in reversed(self.views):
            if v["wall"] <= cut:
                p = panel_of(v, robot)
                return where(p) if p else None
        return None

    def chip(self, plan: Plan) -> tuple[dict | None, dict | None]:
        """The page read now: the robot's panel and the strip chip of the step the person judged."""
        p = panel_of(self.read(), plan.robot)
        return p, p and next((s for s in p["strip"] if s["tick"] == plan.tick), None)

    def ended(self, w: dict, outcome: str) -> None:
        """A wrong step seen is done with: ``corrected`` (acknowledged at its tick), ``left_strip`` (gone
        from the strip before the person came to it), ``gone_at_click`` (gone when the person went to
        click it), ``not_scrolled_to`` (in the strip, but the person did not scroll it into view),
        ``mark_not_taken`` (two clicks on it did not mark it), ``not_sent`` (the page sent no
        correction), ``refused``, ``acked_other_tick``."""
        w["state"] = "done" if outcome == "corrected" else "lost"
        w["outcome"], w["ended"] = outcome, self.now()
        self.t.outcomes[outcome] = self.t.outcomes.get(outcome, 0) + 1
        if outcome in ("left_strip", "gone_at_click", "not_scrolled_to", "mark_not_taken"):
            self.t.wrong_lost += 1

    # ------------------------------------------------------------ deciding
    def open_wrong(self, by: dict) -> list[tuple[str, int, dict]]:
        """The wrong steps seen and not yet corrected that the strips still show, oldest first (the others
        are lost: they left the strip before the person came to them)."""
        out = []
        for (rid, tick), w in sorted(self.wrong.items(), key=lambda kv: kv[1]["seen"]):
            if w["state"] != "open":
                continue
            p = by.get(rid)
            if p is None or not any(s["tick"] == tick for s in p["strip"]):
                self.ended(w, "left_strip")
                continue
            out.append((rid, tick, w))
        return out

    def next_plan(self, v: dict) -> Plan | None:
        now = v["wall"]
        by = {p["robot"]: p for p in v["panels"]}
        # a wrong step seen and not yet corrected: first (it leaves the strip soon; a request waits). With
        # ``hold``, the robot is held still first, every wrong step of it seen is corrected, then it goes on
        wrong = self.open_wrong(by)
        # every robot the page shows held (amber) is one this person holds, also when it missed the reply
        for rid in sorted(self.holding | {p["robot"] for p in v["panels"] if p["held"]}):
            mine = [(r, t, w) for r, t, w in wrong if r == rid]
            if mine:
                _r, tick, w = mine[0]
                return Plan(
                    "correction", rid, now + float(self.rng.uniform(*self.p.next_correction)), w["best"], tick=tick
                )
            return Plan("release", rid, now + float(self.rng.uniform(0.2, 0.5)), "")
        if wrong:
            rid, tick, w = wrong[0]
            p = by[rid]
            if self.p.hold and p["holdAt"] and p["mode"] in ("cba", "autonomous") and not w.get("nohold"):
                return Plan("hold", rid, max(now, w["seen"] + float(self.rng.uniform(*self.p.hold_reaction))), "")
            due = max(now, w["seen"] + float(self.rng.uniform(*self.p.corr_reaction)))
            return Plan("correction", rid, due, w["best"], tick=tick)
        first = v["panels"][0] if v["panels"] else None
        if first and first["bar"] == "waiting" and first["pending"] and first["mode"] in ("cba", "non_interactive"):
            if self.complete(first):
                best = self.answer(first)
                head = bool(v["queue"]) and v["queue"][0] == first["robot"]
                due = now + float(self.rng.uniform(*self.p.demo_reaction))
                return Plan("demonstration", first["robot"], due, best, request=int(first["pending"]), head=head)
        for p in v["panels"]:
            if p["hint"] and p["hintAt"]:
                return Plan("mode", p["robot"], now + float(self.rng.uniform(*self.p.mode_reaction)), p["hint"])
        return None

    # ------------------------------------------------------------ acting
    def use_keys(self) -> bool:
        self.n_inputs += 1
        return self.p.inputs == "keys" or (self.p.inputs == "mixed" and self.n_inputs % 2 == 0)

    def command(self, act, op: str) -> dict | None:
        """Do ``act``; the reply of the command it sent, or None if the page sent none."""
        n_acks, n_sent = len(self.acks), len(self.sent)
        act()
        went = time.monotonic() + 0.8
        while len(self.sent) == n_sent:
            if time.monotonic() > went:
                self.t.not_sent += 1
                return None
            self.page.wait_for_timeout(20)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            new = [a for a in self.acks[n_acks:] if a.get("op") == op]
            if new:
                if not new[0].get("ok"):
                    self.t.refused += 1
                    self.t.errors.append(new[0].get("error", ""))
                return new[0]
            self.page.wait_for_timeout(20)
        self.t.errors.append(f"no reply to a {op}")
        return None

    def click(self, xy) -> None:
        self.page.mouse.move(xy[0], xy[1], steps=4)
        self.page.mouse.click(xy[0], xy[1])

    def demonstrate(self, plan: Plan, v: dict) -> None:
        p = panel_of(v, plan.robot)
        if p is None or p["pending"] != str(plan.request):
            self.t.withdrawn_before += 1
            return
        digit = self.cfg.for_robot(plan.robot).actions.index(plan.action) + 1
        self.t.answers_checked += 1
        self.t.answers_head_first += bool(v["panels"]) and bool(v["queue"]) and v["panels"][0]["robot"] == v["queue"][0]
        if self.use_keys():
            self.page.keyboard.press("n")
            self.page.wait_for_timeout(int(1000 * float(self.rng.uniform(0.15, 0.35))))
            if self.page.evaluate("document.body.dataset.selected") != plan.robot:
                self.t.head_moved += 1  # the person sees another robot selected: reads again
                return
            ack = self.command(lambda: self.page.keyboard.press(f"Digit{digit}"), "demonstration")
        else:
            xy = self.aimed(plan.robot, lambda q: (q["demo"].get(plan.action) or {}).get("at"))
            if xy is None:
                return
            ack = self.command(lambda: self.click(xy), "demonstration")
        if ack and ack.get("ok") and ack.get("seq"):
            self.t.demonstrations += 1
            if ack["robot"] != plan.robot or ack.get("request_id") != plan.request:
                self.t.misdirected += 1
            shown = self.first_shown.get((ack["robot"], ack.get("request_id") or -1))
            if shown is not None:
                self.t.waits.append(self.now() - shown)

    def correct(self, plan: Plan) -> None:
        w = self.wrong[(plan.robot, plan.tick)]
        for _attempt in range(2):  # find the step in the strip by its tick, click it, check the mark
            p, chip = self.chip(plan)
            for _scroll in range(12):  # scrolled away (older than the rows shown): scroll the strip to it
                if not chip or chip["at"] or not p["stripAt"]:
                    break
                self.page.mouse.move(*p["stripAt"])  # the strip holds still under the pointer
                self.page.mouse.wheel(0, 26)  # about two rows a turn of the wheel
                self.page.wait_for_timeout(int(1000 * float(self.rng.uniform(0.2, 0.4))))
                p, chip = self.chip(plan)
            if not chip or not chip["at"]:
                self.ended(w, "gone_at_click" if not chip else "not_scrolled_to")
                return
            self.click(chip["at"])
            self.page.wait_for_timeout(int(1000 * float(self.rng.uniform(0.2, 0.4))))
            if self.page.get_attribute(f'.panel[data-robot="{plan.robot}"]', "data-target") == str(plan.tick):
                break
        else:
            self.ended(w, "mark_not_taken")
            return
        digit = self.cfg.for_robot(plan.robot).actions.index(plan.action) + 1
        self.attempted[(plan.robot, plan.tick)] = plan.action
        if self.use_keys():
            ack = self.command(lambda: self.page.keyboard.press(f"Shift+Digit{digit}"), "correction")
        else:
            p = panel_of(self.read(), plan.robot)
            xy = (p["corr"].get(plan.action) or {}).get("at") if p else None
            ack = self.command(lambda: self.click(xy), "correction") if xy else None
        if ack and ack.get("ok") and ack.get("seq"):
            self.t.corrections += 1
            self.intended[(ack["robot"], ack["seq"])] = plan.tick
            if ack.get("tick") == plan.tick:
                self.t.wrong_corrected += 1
                self.ended(w, "corrected")
            else:
                self.ended(w, "acked_other_tick")
        else:
            self.ended(w, "not_sent" if ack is None else "refused")

    def hold(self, plan: Plan, on: bool) -> None:
        p = panel_of(self.read(), plan.robot)
        if p is None or bool(p["held"]) == on:  # already so (a mode switch lets a held robot go on)
            (self.holding.add if on else self.holding.discard)(plan.robot)
            return
        xy = self.aimed(plan.robot, lambda q: q["holdAt"])
        ack = self.command(lambda: self.click(xy), "hold") if xy else None
        if on and ack and ack.get("ok"):
            self.holding.add(plan.robot)
            self.t.holds += 1
        elif on:  # not held: correct without holding
            for (rid, _t), w in self.wrong.items():
                if rid == plan.robot and w["state"] == "open":
                    w["nohold"] = True
        elif ack and ack.get("ok"):  # let go; else it still shows held and is let go again
            self.holding.discard(plan.robot)

    def switch(self, plan: Plan) -> None:
        xy = self.aimed(plan.robot, lambda q: q["hintAt"])
        if xy is None:
            return
        ack = self.command(lambda: self.click(xy), "mode")
        if ack and ack.get("ok"):
            self.t.modes += 1

    # ------------------------------------------------------------ the loop
    def teach(self, alive, deadline_s: float) -> dict:
        self.page.mouse.click(5, 300)  # focus the page (the aside's margin), not a control
        while alive() and self.now() < deadline_s:
            v = self.read()
            if v["finished"]:
                return v
            if self.plan is None:
                self.see_wrong_steps(v)
                self.plan = self.next_plan(v)
            elif v["wall"] >= self.plan.due:
                plan, self.plan = self.plan, None
                if plan.kind == "demonstration":
                    self.demonstrate(plan, v)
                elif plan.kind == "correction":
                    self.correct(plan)
                elif plan.kind in ("hold", "release"):
                    self.hold(plan, plan.kind == "hold")
                else:
                    self.switch(plan)
                continue
            self.page.wait_for_timeout(int(1000 * self.p.glance_s))
        return self.read()


def from_logs(out: Path, cfg, intended: dict, attempted: dict | None = None) -> dict:
    """Corrections as the robots' logs hold them, against the ticks the person judged: one is on another
    tick if its acknowledgement named another one than judged, or, never acknowledged to the person
    (a reply it did not see), if the person never set out to give that robot's step at that tick that label."""
    from lci.log import log_path, read_log

    other, total, unacked = 0, 0, []
    for rid in cfg.robot_ids:
        p = log_path(cfg, out, rid)
        if not p.exists():
            continue
        for _t, r, _m in read_log(p).records:
            if r.kind == "correction":
                total += 1
                judged = intended.get((rid, r.seq))
                if judged is None:
                    unacked.append({"robot": rid, "seq": r.seq, "tick": r.tick, "action": r.action})
                    other += attempted is not None and attempted.get((rid, r.tick)) != r.action
                else:
                    other += judged != r.tick
    return {"corrections_logged": total, "corrections_other_tick": other, "corrections_not_acknowledged": unacked}


def simulated_labels(over: dict) -> dict:
    """The simulated teacher's labels for the same config (in-process, lockstep)."""
    from fleet.inproc.training import train

    sim = dict(over, **{"teacher.kind": "simulated", "clock.mode": "lockstep"})
    sim.pop("gui.port", None)
    r = train(load_config(CONFIG, sim))
    return {
        "learned": r.learned,
        "demonstrations": r.demonstrations_total,
        "corrections": sum(r.corrections.values()),
        "labels": r.demonstrations_total + sum(r.corrections.values()),
        "training_time_s": r.training_time_s,
    }


def fresh(out: Path, cfg, episodes: int) -> dict:
    from fleet.inproc.offline import evaluate, fit_from_logs

    logs = [str(p) for p in sorted((out / cfg.log.dir).glob("*.mcap"))]
    b = fit_from_logs(logs, cfg.policy.mode)
    r = evaluate(cfg, b, episodes, cfg.fleet.seed + 1000)
    return {"episodes": r["episodes"], "completed": r["completed"], "success_rate": r["success_rate"],
            "acceptable": r["agreement"]}  # fmt: skip


def session(robots: int, policy: str, speed: float, out: Path, person: Person, seed: int = 1,
            clean: int | None = None, max_wall_s: float = 3600.0, episodes: int = 20,
            reference: bool = True, certify: int | None = None) -> dict:  # fmt: skip
    """One session: a fleet taught by the person model from the page; its figures. ``clean`` and
    ``certify``: clock.clean_episodes and clock.certify_steps (None: the config's)."""
    from playwright.sync_api import sync_playwright

    extra = {"gui.port": 0, "clock.speed": speed}
    if clean is not None:
        extra["clock.clean_episodes"] = clean
    if certify is not None:
        extra["clock.certify_steps"] = certify
    over = overrides_from(robots, policy, seed, "human", extra)
    cfg = load_config(CONFIG, over)
    out.mkdir(parents=True, exist_ok=True)
    result: dict = {}
    procs: list = []

    def go():
        try:
            result["summary"] = run(CONFIG, str(out), over, on_started=lambda ps, _s: procs.extend(ps))
        except Exception as exc:
            result["error"] = repr(exc)

    wall0 = time.monotonic()
    th = threading.Thread(target=go, daemon=True)
    th.start()
    url_file = out / "gui-main.url"
    while not (url_file.exists() and url_file.read_text().strip()):
        if not th.is_alive():
            raise RuntimeError(f"the run ended before its page came up: {result.get('error')}")
        time.sleep(0.2)
    acks: list = []
    sent: list = []
    page_errors: list = []
    console: list = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        page.on("pageerror", lambda e: page_errors.append(str(e)))
        page.on("console", lambda m: console.append(m.text) if m.type == "error" else None)
        page.on("request", lambda r: sent.append(r.url) if r.url.endswith("/api/command") else None)

        def on_response(r):
            if r.url.endswith("/api/command"):
                try:
                    acks.append(r.json())
                except Exception as exc:  # the page's fetch still gets it; the model counts what it can read
                    acks.append({"ok": False, "error": f"unreadable reply: {exc}"})

        page.on("response", on_response)
        page.goto(url_file.read_text().strip())
        page.wait_for_selector(".panel[data-bar]")
        model = PersonAtPage(page, cfg, person, acks, sent)
        last: dict = {}  # (the finally below runs also when teaching raised)
        try:
            last = model.teach(th.is_alive, max_wall_s)
            if last.get("finished"):  # the page says it has ended: wait for its verdict and summary
                try:
                    page.wait_for_function(
                        "document.querySelector('#end h2') && !/being made/.test(document.querySelector('#end h2')"
                        ".textContent)",
                        timeout=10000,
                    )
                except Exception as exc:  # noted: the page never showed its verdict
                    model.t.errors.append(f"the page showed no verdict: {exc}")
                last = model.read()
            page.screenshot(path=str(out / "page-end.png"))
            console_at_end = len(console)
            page.wait_for_timeout(6000)  # the GUI goes away: the page must stop retrying
            after_end = console[console_at_end:]
        finally:
            if th.is_alive() and not last.get("finished"):
                clock = next((p for p in procs if p.role == "clock"), None)
                if clock is not None and clock.popen.poll() is None:
                    clock.popen.send_signal(signal.SIGTERM)
            th.join(timeout=120)
        browser.close()
    wall = time.monotonic() - wall0
    s = result.get("summary") or {}
    t = model.t
    logged = from_logs(out, cfg, model.intended, model.attempted)
    t.corrections_other_tick = logged["corrections_other_tick"]
    waits = sorted(t.waits)
    rep = {
        "robots": robots,
        "policy": policy,
        "speed": speed,
        "seed": seed,
        "person": asdict(person),
        "error": result.get("error"),
        "learned": s.get("learned"),
        "page_said": last.get("finished"),
        "end_text": last.get("end", ""),  # whole: the folder it names comes after the summary rows
        "wall_s": round(wall, 1),
        "training_time_s": s.get("training_time_s"),
        "demonstrations": s.get("demonstrations_total"),
        "corrections": s.get("corrections_total"),
        "mode_switches": s.get("mode_changes_total"),
        "labels": (s.get("demonstrations_total") or 0) + (s.get("corrections_total") or 0),
        "mean_wait_sim_s": s.get("mean_wait_s"),
        "wait_wall_s": {
            "n": len(waits),
            "median": round(statistics.median(waits), 2) if waits else None,
            "p90": round(waits[int(0.9 * (len(waits) - 1))], 2) if waits else None,
            "max": round(waits[-1], 2) if waits else None,
        },
        "wrong_steps": {
            "seen": t.wrong_seen,
            "corrected_at_step": t.wrong_corrected,
            "lost_from_strip": t.wrong_lost,
            "share_corrected": round(t.wrong_corrected / t.wrong_seen, 3) if t.wrong_seen else None,
            "corrections_on_another_tick": t.corrections_other_tick,
            "outcomes": dict(sorted(t.outcomes.items())),
            "still_open_at_end": sum(1 for w in model.wrong.values() if w["state"] == "open"),
            "by_mode_seen": {
                m: sum(1 for w in model.wrong.values() if w["mode"] == m)
                for m in sorted({w["mode"] for w in model.wrong.values()})
            },
            "steps": [
                {
                    "robot": r,
                    "tick": k,
                    **{x: (round(y, 2) if isinstance(y, float) else y) for x, y in w.items() if x != "state"},
                }
                for (r, k), w in sorted(model.wrong.items(), key=lambda kv: kv[1]["seen"])
            ],
        },
        "corrections_acknowledged": t.corrections,
        "corrections_logged": logged["corrections_logged"],
        "corrections_not_acknowledged": logged["corrections_not_acknowledged"],
        "mode_switches_by_person": t.modes,
        "head_first_at_answer": f"{t.answers_head_first}/{t.answers_checked}",
        "holds": t.holds,
        "not_sent": t.not_sent,
        "refused": t.refused,
        "refusals": sorted(set(t.errors))[:10],
        "misdirected_demonstrations": t.misdirected,
        "withdrawn_before_answer": t.withdrawn_before,
        "head_moved_under_n": t.head_moved,
        "page_errors": page_errors[:5],
        "console_errors": len(console),
        "console_errors_after_end": len(after_end),
    }
    (out / "person.json").write_text(json.dumps(rep, indent=1))  # before the slower parts below
    try:
        if s.get("learned") and episodes:
            rep["fresh"] = fresh(out, cfg, episodes)
        if reference:
            ref = simulated_labels(over)
            rep["simulated_teacher"] = ref
            rep["labels_vs_simulated"] = round(rep["labels"] / max(1, ref["labels"]), 2)
    except Exception as exc:  # the session's own figures stand; say what could not be added
        rep["after_error"] = repr(exc)
    (out / "person.json").write_text(json.dumps(rep, indent=1))
    return rep


def table(reps: list[dict]) -> str:
    head = ("robots policy speed learned wall_s train_s labels sim_labels ratio wait_med wait_max "
            "wrong_seen corrected share other_tick head_first fresh_done fresh_ok").split()  # fmt: skip
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in reps:
        f = r.get("fresh") or {}
        ws = r["wrong_steps"]
        sim = r.get("simulated_teacher") or {}
        rows.append(
            "| "
            + " | ".join(
                str(x)
                for x in (
                    r["robots"],
                    r["policy"],
                    r["speed"],
                    r["learned"],
                    r["wall_s"],
                    r["training_time_s"],
                    r["labels"],
                    sim.get("labels", "-"),
                    r.get("labels_vs_simulated", "-"),
                    r["wait_wall_s"]["median"],
                    r["wait_wall_s"]["max"],
                    ws["seen"],
                    ws["corrected_at_step"],
                    ws["share_corrected"],
                    ws["corrections_on_another_tick"],
                    r["head_first_at_answer"],
                    f"{f.get('completed', '-')}/{f.get('episodes', '-')}",
                    f"{100 * f['acceptable']:.1f} %" if f else "-",
                )  # fmt: skip
            )
            + " |"
        )
    return "\n".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=7)
    ap.add_argument("--policy", choices=["individual", "common"], default="individual")
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--inputs", choices=["keys", "clicks", "mixed"], default="mixed")
    ap.add_argument("--no-hold", action="store_true", help="the person never holds a robot to correct it")
    ap.add_argument("--clean-episodes", type=int, help="clock.clean_episodes (default: the config's)")
    ap.add_argument("--episodes", type=int, default=20, help="fresh episodes to evaluate the learned policies on")
    ap.add_argument("--max-wall-s", type=float, default=3600.0)
    ap.add_argument("--no-reference", action="store_true", help="skip the simulated teacher's run")
    ap.add_argument(
        "--quick", action="store_true", help="2 robots, speed 3, one clean episode, no certificate (the suite's case)"
    )
    ap.add_argument("--grid", action="store_true", help="3 and 7 robots, individual and common, speed 1-3")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if not os.path.exists(CHROMIUM):
        sys.exit(f"{CHROMIUM} is missing: `make /usr/bin/chromium`")
    person = Person(inputs=a.inputs, seed=a.seed, hold=not a.no_hold)
    out = Path(a.out)
    if a.quick:
        cases = [(2, "individual", 3.0, 1)]
    elif a.grid:
        cases = [(n, pol, sp, a.clean_episodes) for n in (3, 7) for pol in ("individual", "common") for sp in (1, 2, 3)]
    else:
        cases = [(a.robots, a.policy, a.speed, a.clean_episodes)]
    reps = []
    for n, pol, sp, clean in cases:
        d = out / f"{n}-{pol}-speed{sp:g}" if len(cases) > 1 else out
        certify = 0 if a.quick else None  # the suite's case: one clean episode, no certificate
        r = session(n, pol, sp, d, person, a.seed, clean, a.max_wall_s, a.episodes, not a.no_reference, certify)
        reps.append(r)
        print(json.dumps(r, indent=1), flush=True)
    print(table(reps))
    (out / "person-table.md").write_text(table(reps) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
