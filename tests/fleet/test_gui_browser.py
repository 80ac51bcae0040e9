"""The teacher's page in a real headless Chromium (Debian's chromium, driven by Playwright), in front of a
real fleet: separate processes, real Zenoh peers, real PyBullet worlds, real MCAP logs read back.

The test plays a person: it reads each robot's state off the page, decides with the task's rules, and
answers by clicking and by keyboard; every click's acknowledgement is then looked up in the logs."""

import contextlib
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest

from fleet.bus.keys import Keys
from fleet.bus.node import Node
from fleet.bus.zconfig import ZenohSettings, free_port
from fleet.config import SHIPPED, load_config
from fleet.domains import load_domain
from fleet.gui.view import STRIP
from fleet.launch.launcher import overrides_from, run
from fleet.launch.processes import plan
from fleet.launch.summary import read_records
from lci.log import read_log
from tests.conftest import CONFIG, ROOT

pytestmark = pytest.mark.integration

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(os.environ.get("FLEXMLFD_ARTIFACTS", ROOT / "test-artifacts"))
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]

# the page's view of each robot: what a person reads off the panel
READ_PANELS = """() => [...document.querySelectorAll('.panel')].map(p => ({
  robot: p.dataset.robot, bar: p.dataset.bar, mode: p.dataset.mode, pending: p.dataset.pending,
  kind: p.dataset.kind, tick: p.dataset.tick, action: p.dataset.action,
  features: Object.fromEntries([...p.querySelectorAll('[data-feature]')]
      .filter(td => td.dataset.value !== undefined).map(td => [td.dataset.feature, Number(td.dataset.value)])),
}))"""


@pytest.fixture(scope="module")
def browser():
    if not os.path.exists(CHROMIUM):
        pytest.fail(f"{CHROMIUM} is missing: `make test` installs Debian's chromium package")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def wait_file(path: Path, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().strip():
            return path.read_text().strip()
        time.sleep(0.1)
    raise AssertionError(f"{path} never appeared")


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    acks: list[dict] = []
    page.on("response", lambda r: acks.append(r.json()) if r.url.endswith("/api/command") else None)
    page.on("request", lambda r: SENT.append(r.url) if r.url.endswith("/api/command") else None)
    page.goto(url)
    page.wait_for_selector(".panel[data-bar]")
    return page, acks, errors


SENT: list[str] = []  # every command request any page of this test module sent


# the newest error row and whether it is the guard's "not sent: its panel moved / showed a new request"
MOVED = """() => { const e = document.querySelector('#errors .err');
                    return e ? [e.textContent, / its panel (moved|showed)/.test(e.textContent)] : ["", false]; }"""


def acked(page, acks: list, act, op: str | None = None) -> dict | None:
    """Do ``act`` (a click or key press that sends one command) and return the command's reply (the first
    new one of that ``op``: a reply to an earlier command may still come in); None if the control was
    disabled by the time it was clicked, or the page sent nothing (it moved on: the robot it was meant for
    had nothing to demonstrate by the time the key arrived). A click the page did not send because the
    panel had just moved or shown a new request under the pointer (issue 29's guard) is made again after
    the guard's second, as a person told to look again would, at most three times."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    n = len(acks)
    for _ in range(3):
        sent, moved = len(SENT), page.evaluate(MOVED)
        try:
            act()
        except PlaywrightTimeout:
            return None
        went_out = time.monotonic() + 5
        while len(SENT) == sent and time.monotonic() < went_out and page.evaluate(MOVED) == moved:
            page.wait_for_timeout(20)
        if len(SENT) > sent:
            break
        newest = page.evaluate(MOVED)
        if newest == moved or not newest[1]:
            return None  # no command left the page, and not for the guard
        page.wait_for_timeout(1100)  # the guard refused it: look again
    else:
        return None
    deadline = time.monotonic() + 120  # a command went out: its reply must come (a loaded machine is slow)
    while True:
        new = [a for a in acks[n:] if op is None or a.get("op") == op]
        if new:
            return new[0]
        assert time.monotonic() < deadline, "the page never got a reply to its command"
        page.wait_for_timeout(20)


EVIL_PAGE = "<!doctype html><title>evil</title><p>a page of another site</p>"
CROSS_SITE = """async (url) => {
  const body = JSON.stringify({robot: "robot2", op: "mode", mode: "manual", teacher: "evil"});
  const out = {};
  try {  // the issue's attack: a "simple" request the browser sends without asking first
    const r = await fetch(url + "api/command",
                          {method: "POST", mode: "no-cors", headers: {"Content-Type": "text/plain"}, body});
    out.simple = r.type;
  } catch (e) { out.simple = "failed: " + e; }
  try {  // as JSON: the browser asks first (CORS preflight), and the GUI does not allow another origin
    const r = await fetch(url + "api/command", {method: "POST", headers: {"Content-Type": "application/json"}, body});
    out.json = r.status;
  } catch (e) { out.json = "failed: " + e; }
  out.ws = await new Promise(done => {  // the fleet's state is not for other sites to read either
    const ws = new WebSocket(url.replace("http", "ws") + "ws");
    ws.onmessage = () => { done("read the state"); ws.close(); };
    ws.onclose = () => done("closed");
    ws.onerror = () => done("error");
  });
  return out;
}"""


def http_post(url: str, body: bytes, headers: dict) -> int:
    import urllib.error
    import urllib.request

    req = urllib.request.Request(url + "api/command", data=body, method="POST", headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=15) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def cross_site_attempts(browser, url: str) -> tuple[dict, list[int]]:
    """A page of another site tries to change robot2's mode through a person's browser; then the same by
    plain HTTP with every header an attacker can choose but the page token. Returns what each got."""
    ctx = browser.new_context()
    ctx.route("http://evil.example/**", lambda route: route.fulfill(body=EVIL_PAGE, content_type="text/html"))
    evil = ctx.new_page()
    evil.goto("http://evil.example/")
    seen = evil.evaluate(CROSS_SITE, url)
    ctx.close()
    body = json.dumps({"robot": "robot2", "op": "mode", "mode": "manual", "teacher": "evil"}).encode()
    origin = url.rstrip("/")
    codes = [
        http_post(url, body, {"Content-Type": "text/plain", "Origin": "http://evil.example"}),
        http_post(
            url,
            body,
            {"Content-Type": "application/json", "Origin": "http://evil.example", "X-Flexmlfd-Token": "guessed"},
        ),
        http_post(url, body, {"Content-Type": "application/json", "Origin": origin}),  # no token
        http_post(url, body, {"Content-Type": "application/json", "Origin": origin, "X-Flexmlfd-Token": "x"}),
    ]
    return seen, codes


def shot(page, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / name
    page.screenshot(path=str(path), full_page=True)
    return path


def test_a_person_teaches_the_fleet_from_the_page_until_it_has_learned(tmp_path, browser):
    # learned after one clean episode (DESIGN.md's rule; the shipped config asks for 3 and each robot's
    # certificate of 60 steps, issue 25): this test is about the page, and a person's wall-clock session stays short
    over = overrides_from(
        1,
        "individual",
        1,
        "human",
        {"gui.port": 0, "clock.speed": 4.0, "clock.clean_episodes": 1, "clock.certify_steps": 0},
    )
    cfg = load_config(CONFIG, over)
    task = load_domain(cfg.fleet.task).rules()
    ctx = task.context(cfg)
    result: dict = {}
    procs: list = []

    def go():
        try:
            result["summary"] = run(str(CONFIG), str(tmp_path), over, on_started=lambda ps, _s: procs.extend(ps))
        except Exception as exc:  # reported by the test below
            result["error"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    page, acks, errors = open_page(browser, wait_file(tmp_path / "gui-main.url"))
    key_of = {a: f"Digit{i + 1}" for i, a in enumerate(cfg.actions)}
    done = {"undo": False, "manual": False, "click": 0, "key": 0}

    def complete(feats: dict) -> bool:
        return len(feats) == len(cfg.features)

    def demonstrate(p: dict) -> dict | None:
        if (done["click"] + done["key"]) % 2 == 0:  # by mouse
            best, _ok = task.oracle(p["features"], ctx)
            done["click"] += 1
            return checked(
                p,
                acked(
                    page,
                    acks,
                    lambda: page.click(
                        f'.panel[data-robot="{p["robot"]}"] button[data-op="demonstration"][data-action="{best}"]',
                        timeout=3000,
                    ),
                    "demonstration",
                ),
            )
        # by keyboard: take the next request from the queue, read its state, pick the action
        page.locator("aside h2").first.click()  # focus the page, not a control
        page.keyboard.press("n")
        rid = page.evaluate("document.body.dataset.selected")
        q = next((q for q in page.evaluate(READ_PANELS) if q["robot"] == rid), None)
        if q is None or q["bar"] != "waiting" or not complete(q["features"]):
            return None
        best, _ok = task.oracle(q["features"], ctx)
        done["key"] += 1
        return checked(q, acked(page, acks, lambda: page.keyboard.press(key_of[best]), "demonstration"))

    def checked(seen: dict, a: dict) -> dict:
        """The page moved on between reading and clicking (a new request, a newer step): the label was for
        another state. Undo it, as a careful person would."""
        if a is None:  # the control was disabled by then: nothing was sent
            return None
        if (
            a.get("ok")
            and a.get("seq")
            and (
                (a["op"] == "demonstration" and str(a.get("request_id")) != seen["pending"])
                or (a["op"] == "correction" and str(a.get("tick")) != seen["tick"])
            )
        ):
            u = acked(page, acks, lambda: page.click(f'.panel[data-robot="{a["robot"]}"] button.undo'), "undo")
            assert u["ok"] and u["op"] == "undo", u
            return None
        return a

    def teach_once() -> bool:
        """Look at the page once and give at most one command; True if one was given."""
        for p in page.evaluate(READ_PANELS):
            rid, feats = p["robot"], p["features"]
            if p["bar"] == "waiting" and p["mode"] == "cba" and complete(feats):
                a = demonstrate(p)
                if a and not done["undo"] and a.get("ok") and a.get("seq") and a["op"] == "demonstration":
                    # undo the demonstration just given, from the keyboard
                    page.click(f'.panel[data-robot="{a["robot"]}"] .bar')
                    u = acked(page, acks, lambda: page.keyboard.press("u"), "undo")
                    assert u["ok"] and u["op"] == "undo" and u["robot"] == a["robot"], u
                    done["undo"] = True
                return True
            if p["bar"] == "executing" and p["kind"] == "autonomous" and complete(feats):
                best, ok = task.oracle(feats, ctx)
                if p["action"] not in ok:  # a wrong autonomous step: correct it
                    checked(
                        p,
                        acked(
                            page,
                            acks,
                            lambda rid=rid, best=best: page.click(
                                f'.panel[data-robot="{rid}"] button[data-op="correction"][data-action="{best}"]',
                                timeout=3000,
                            ),
                            "correction",
                        ),
                    )
                    return True
        return False

    def manual_mode() -> None:
        """From the page: manual mode, where a button drives the robot and nothing is learned; back to CBA."""
        rid = cfg.robot_ids[-1]
        acked(page, acks, lambda: page.select_option(f'.panel[data-robot="{rid}"] select', "manual"), "mode")
        page.wait_for_selector(f'.panel[data-robot="{rid}"][data-mode="manual"]')
        m = acked(
            page,
            acks,
            lambda: page.click(f'.panel[data-robot="{rid}"] button[data-op="demonstration"][data-action="Search"]'),
            "demonstration",
        )
        assert m["ok"] and m["seq"] is None and m["mode"] == "manual", m
        # the robot runs the driven action on its next tick (the panel says so), then back to CBA
        page.wait_for_selector(f'.panel[data-robot="{rid}"][data-last-manual$=":Search"]')
        acked(page, acks, lambda: page.select_option(f'.panel[data-robot="{rid}"] select', "cba"), "mode")
        page.wait_for_selector(f'.panel[data-robot="{rid}"][data-mode="cba"]')
        done["manual"] = True

    deadline = time.monotonic() + 480
    try:
        while t.is_alive() and time.monotonic() < deadline:
            if not done["manual"] and done["click"] + done["key"] >= 6:
                manual_mode()
            if not teach_once():
                page.wait_for_timeout(30)
        shot(page, "gui-human-teacher.png")
        page.close()
    finally:
        if t.is_alive():  # not learned in time: end the run as Ctrl-C would, leave no process behind
            clock = next((p for p in procs if p.role == "clock"), None)
            if clock is not None and clock.popen.poll() is None:
                clock.popen.send_signal(signal.SIGTERM)
        t.join(timeout=60)
    assert "error" not in result, result.get("error")
    assert "summary" in result, "the fleet did not learn within the test's time"
    s = result["summary"]
    assert s["learned"] is True
    assert not errors, errors
    assert done["click"] > 0 and done["key"] > 0 and done["undo"] and done["manual"]
    # every demonstration and correction the page had acknowledged is in the robot's log, as given
    recs = {rid: {r.seq: r for _, r, _ in read_log(tmp_path / "logs" / f"{rid}.mcap").records} for rid in cfg.robot_ids}
    made = [a for a in acks if a.get("ok") and a.get("seq")]
    assert len([a for a in made if a["op"] == "demonstration"]) == s["demonstrations_total"]
    for a in made:
        r = recs[a["robot"]][a["seq"]]
        assert r.kind == a["op"] and r.teacher == "gui:teacher"
        if a["op"] != "undo":
            assert r.action == a["action"]
    for undo in (a for a in made if a["op"] == "undo"):  # each undid one of the robot's records
        assert recs[undo["robot"]][recs[undo["robot"]][undo["seq"]].undoes].kind in ("demonstration", "correction")
    assert sum(a["op"] == "correction" for a in made) == s["corrections_total"]
    # the manual-mode click drove the robot for a tick (in the records too) and taught nothing
    events = read_records(tmp_path)
    assert any(e.robot == cfg.robot_ids[-1] and e.kind == "manual" and e.action == "Search" for e in events)


def test_a_killed_lci_shows_not_connected_and_the_buttons_refuse(tmp_path, browser):
    over = overrides_from(2, "individual", 1, "human", {"gui.port": 0})
    cfg = load_config(CONFIG, over)
    resolved = tmp_path / "config.json"
    resolved.write_text(cfg.model_dump_json())
    port = free_port()
    child = ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"])
    procs = plan(cfg, resolved, tmp_path, child, gui=True)  # started by hand: nobody restarts the LCI
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with Node(Keys(cfg.fleet.name), "launcher", "test", ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"])):
        for p in procs:
            p.start(env)
        try:
            page, acks, errors = open_page(browser, wait_file(tmp_path / "gui-main.url"))
            for rid in cfg.robot_ids:
                page.wait_for_selector(f'.panel[data-robot="{rid}"][data-bar="waiting"]', timeout=60000)
            # another site cannot change a mode through the person's browser, nor anyone without the page
            seen, codes = cross_site_attempts(browser, wait_file(tmp_path / "gui-main.url"))
            assert seen["json"] != 200 and seen["ws"] != "read the state", seen
            assert codes == [415, 403, 403, 403], codes
            gui_log = (tmp_path / "proc" / "gui-main.log").read_text()
            assert (
                "refused gui/api/command from http://evil.example: commands must be sent as application/json" in gui_log
            )
            assert "commands need this page's token" in gui_log
            lci = next(p for p in procs if p.role == "lci" and p.ident == "robot1")
            lci.popen.send_signal(signal.SIGKILL)
            lci.popen.wait()
            page.wait_for_selector('.panel[data-robot="robot1"][data-bar="disconnected"]', timeout=30000)
            assert "not connected" in page.inner_text('.panel[data-robot="robot1"] .bar')
            # its controls are disabled; the keyboard still asks, and the GUI says why it cannot
            page.wait_for_selector(
                '.panel[data-robot="robot1"] button[data-op="demonstration"][data-action="Search"]:disabled'
            )
            assert page.is_disabled('.panel[data-robot="robot1"] select')
            page.click('.panel[data-robot="robot1"] .bar')
            page.locator("aside h2").first.click()  # focus the page, not a control
            r1 = acked(
                page, acks, lambda: page.keyboard.press(f"Digit{cfg.actions.index('Search') + 1}"), "demonstration"
            )
            assert r1["ok"] is False and r1["robot"] == "robot1"
            err = page.wait_for_selector("#errors .err")
            assert "robot1" in err.inner_text() and "not connected" in err.inner_text()
            page.wait_for_selector('.panel[data-robot="robot1"] .ack:has-text("not done")')
            # the rest of the fleet is untouched: robot2 is still connected and takes a demonstration
            assert page.get_attribute('.panel[data-robot="robot2"]', "data-bar") == "waiting"
            r2 = acked(
                page,
                acks,
                lambda: page.click('.panel[data-robot="robot2"] button[data-op="demonstration"][data-action="Search"]'),
            )
            # recorded (seq 1), so robot2 is still in cba mode, not the manual mode the other site asked for
            assert r2["ok"] is True and r2["robot"] == "robot2" and r2["seq"] == 1 and r2["mode"] == "cba", r2
            # a second tab sees the same state
            page2, _, _ = open_page(browser, wait_file(tmp_path / "gui-main.url"))
            page2.wait_for_selector('.panel[data-robot="robot1"][data-bar="disconnected"]')
            shot(page, "gui-lci-killed.png")
            assert not errors, errors
        finally:
            clock = next(p for p in procs if p.role == "clock")
            clock.popen.send_signal(signal.SIGTERM)  # the stop tick ends every other role
            for p in procs:
                try:
                    p.popen.wait(timeout=20)
                except Exception:
                    p.popen.kill()
    recs = [r for _, r, _ in read_log(tmp_path / "logs" / "robot2.mcap").records]
    assert [r.action for r in recs if r.kind == "demonstration"] == ["Search"]


def test_panels_adapt_to_each_robots_own_features_and_actions(tmp_path, browser):
    """A heterogeneous fleet (the playground: humanoids and quadrupeds): each panel shows its robot's own
    features and buttons, the digit keys follow the selected robot's actions, and a demonstration of a
    quadruped-only action reaches the quadruped's log."""
    path = SHIPPED / "playground.toml"
    cfg = load_config(path, {"teacher.kind": "human", "clock.mode": "wall", "gui.port": 0})
    resolved = tmp_path / "config.json"
    resolved.write_text(cfg.model_dump_json())
    port = free_port()
    child = ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"])
    procs = plan(cfg, resolved, tmp_path, child, gui=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    hum = next(e.id for e in cfg.robot_entries() if e.platform == "humanoid")
    quad = next(e.id for e in cfg.robot_entries() if e.platform == "quadruped")
    with Node(Keys(cfg.fleet.name), "launcher", "test", ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"])):
        for p in procs:
            p.start(env)
        try:
            page, acks, errors = open_page(browser, wait_file(tmp_path / "gui-main.url"))
            for rid in (hum, quad):
                page.wait_for_selector(f'.panel[data-robot="{rid}"][data-bar="waiting"]', timeout=60000)

            def buttons(rid):
                return page.eval_on_selector_all(
                    f'.panel[data-robot="{rid}"] button[data-op="demonstration"]', "bs => bs.map(b => b.dataset.action)"
                )

            def features(rid):
                return page.eval_on_selector_all(
                    f'.panel[data-robot="{rid}"] [data-feature]', "ts => ts.map(t => t.dataset.feature)"
                )

            for rid in (hum, quad):
                mine = cfg.for_robot(rid)
                assert buttons(rid) == mine.actions
                assert sorted(features(rid)) == sorted(mine.feature_names)
            assert "Play" not in buttons(hum) and "Talk" not in buttons(quad)
            # the humanoid by mouse, the quadruped by keyboard: select it, press the digit of "Play"
            r1 = acked(
                page,
                acks,
                lambda: page.click(f'.panel[data-robot="{hum}"] button[data-op="demonstration"][data-action="Talk"]'),
            )
            assert r1["ok"] is True and r1["robot"] == hum, r1
            page.click(f'.panel[data-robot="{quad}"] .bar')
            page.locator("aside h2").first.click()  # focus the page, not a control
            digit = cfg.for_robot(quad).actions.index("Play") + 1
            r2 = acked(page, acks, lambda: page.keyboard.press(f"Digit{digit}"))
            assert r2["ok"] is True and r2["robot"] == quad, r2
            shot(page, "gui-heterogeneous.png")
            assert not errors, errors
        finally:
            clock = next(p for p in procs if p.role == "clock")
            clock.popen.send_signal(signal.SIGTERM)
            for p in procs:
                try:
                    p.popen.wait(timeout=20)
                except Exception:
                    p.popen.kill()
    for rid, action in ((hum, "Talk"), (quad, "Play")):
        log = read_log(tmp_path / "logs" / f"{rid}.mcap")
        recs = [r for _, r, _ in log.records if r.kind == "demonstration"]
        assert [r.action for r in recs] == [action]
        assert list(json.loads(log.metadata["features"]["order"])) == cfg.for_robot(rid).feature_names


# the README's screenshots: written to docs/ only when asked (FLEXMLFD_SCREENSHOTS=docs), else with the others
DOCS = ROOT / "docs" if os.environ.get("FLEXMLFD_SCREENSHOTS") == "docs" else ARTIFACTS
READ_LAYOUT = """() => ({
  panels: [...document.querySelectorAll('#robots .panel')].map(p => {
    const b = p.getBoundingClientRect();
    return {robot: p.dataset.robot, bar: p.dataset.bar, bottom: b.bottom, right: b.right,
            demo: [...p.querySelectorAll('button[data-op="demonstration"]')].every(x => !x.disabled),
            corr: [...p.querySelectorAll('button[data-op="correction"]')].some(x => !x.disabled),
            undo: !p.querySelector('button.undo').disabled, conf: p.dataset.confidence, kind: p.dataset.kind,
            doing: p.querySelector('.doing').textContent};
  }),
  queue: [...document.querySelectorAll('#queue li[data-robot]')].map(li => li.dataset.robot),
  cells: [...document.querySelectorAll('[data-feature][data-value]')].map(c => ({
    name: c.dataset.feature, value: Number(c.dataset.value), text: c.querySelector('b').textContent})),
})"""


def test_seven_robots_fit_a_laptop_screen_and_a_replay_shows_them(tmp_path, browser):
    """Seven robots on a 1366x768 screen: every panel visible without scrolling, waiting robots first in the
    selection function's order, features with units and "not seen", controls enabled only when they can act,
    the executing action's confidence; then the run's recording replayed to the page (``log replay --gui``)
    shows the robots as "replay" with their recorded requests. Screenshots: docs/gui-7-robots.png and
    docs/gui-replay.png (with FLEXMLFD_SCREENSHOTS=docs)."""
    import re
    import subprocess
    import sys

    # a common policy: the first robots act on their own after a few demonstrations between them (the page is
    # what this test is about, not how fast seven individual policies learn)
    over = overrides_from(7, "common", 1, "human", {"gui.port": 0, "clock.speed": 3.0})
    cfg = load_config(CONFIG, over)
    task = load_domain(cfg.fleet.task).rules()
    ctx = task.context(cfg)
    result: dict = {}
    procs: list = []
    record = tmp_path / "session.mcap"

    def go():
        try:
            result["summary"] = run(
                str(CONFIG), str(tmp_path), over, on_started=lambda ps, _s: procs.extend(ps), record=str(record)
            )
        except Exception as exc:
            result["error"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    try:
        page, acks, errors = open_page(browser, wait_file(tmp_path / "gui-main.url", 120))
        page.set_viewport_size({"width": 1366, "height": 768})
        for rid in cfg.robot_ids:
            page.wait_for_selector(f'.panel[data-robot="{rid}"][data-bar="waiting"]', timeout=120000)
        lay = page.evaluate(READ_LAYOUT)
        assert len(lay["panels"]) == 7
        assert all(p["bottom"] <= 768 and p["right"] <= 1366 for p in lay["panels"]), lay["panels"]
        waiting = [p["robot"] for p in lay["panels"] if p["bar"] == "waiting"]
        assert [p["robot"] for p in lay["panels"]][: len(waiting)] == waiting  # waiting ones first ...
        assert waiting == [q for q in lay["queue"] if q in waiting]  # ... in the queue's (f(D)'s) order
        for p in lay["panels"]:
            assert p["demo"] and not p["corr"] and not p["undo"], p  # a request, no autonomous step, no record
        unseen = [c for c in lay["cells"] if c["name"].endswith("_d") and c["value"] == 4000.0]
        seen = [c for c in lay["cells"] if c["name"].endswith("_d") and c["value"] < 4000.0]
        assert all(c["text"] == "not seen" for c in unseen) and all(c["text"].endswith(" mm") for c in seen)
        assert all(
            c["text"].endswith(" rad") or c["text"] == "not seen" for c in lay["cells"] if c["name"].endswith("_a")
        )
        # teach a few requests by mouse, until some robot executes on its own and shows its confidence
        deadline = time.monotonic() + 240
        confident = None
        while time.monotonic() < deadline and confident is None:
            for p in page.evaluate(READ_PANELS):
                if p["bar"] == "waiting" and p["mode"] == "cba" and len(p["features"]) == len(cfg.features):
                    best, _ok = task.oracle(p["features"], ctx)
                    acked(
                        page,
                        acks,
                        lambda p=p, best=best: page.click(
                            f'.panel[data-robot="{p["robot"]}"] button[data-op="demonstration"][data-action="{best}"]',
                            timeout=2000,
                        ),
                    )
                    break
            lay = page.evaluate(READ_LAYOUT)
            confident = next(  # (a panel may first say why its request went: withdrawn, the policy sure)
                (
                    p
                    for p in lay["panels"]
                    if p["kind"] == "autonomous" and p["conf"] and re.search(r"\(conf\. \d\.\d\d\)", p["doing"])
                ),
                None,
            )
            page.wait_for_timeout(50)
        assert confident is not None, "no robot executed on its own, showing its confidence"
        # the order is f(D)'s at all times, the pointer over the panels or not: waiting ones first, the head marked
        page.mouse.move(700, 300)
        page.wait_for_timeout(400)
        lay = page.evaluate(READ_LAYOUT)
        waiting = [p["robot"] for p in lay["panels"] if p["bar"] == "waiting"]
        assert [p["robot"] for p in lay["panels"]][: len(waiting)] == waiting, lay["panels"]
        assert waiting == [q for q in lay["queue"] if q in waiting]
        if waiting:
            assert page.get_attribute(f'.panel[data-robot="{lay["queue"][0]}"]', "data-rank") == "1"
        DOCS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(DOCS / "gui-7-robots.png"))
        assert not errors, errors
        page.close()
    finally:
        clock = next((p for p in procs if p.role == "clock"), None)
        if clock is not None and clock.popen.poll() is None:
            clock.popen.send_signal(signal.SIGTERM)  # end the run as Ctrl-C would
        t.join(timeout=120)
    assert "error" not in result, result.get("error")
    # the recording, replayed to the page: robots are "replay", waiting ones show their recorded request
    rep = subprocess.Popen(
        [sys.executable, "-m", "fleet.cli", "log", "replay", str(record), "--gui", "--port", "0", "-r", "1"],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        url = None
        for line in rep.stderr:
            m = re.search(r"replay's page: (\S+)", line)
            if m:
                url = m.group(1)
                break
        assert url, "the replay's page never came up"
        threading.Thread(target=rep.stderr.read, daemon=True).start()  # keep the pipe drained
        page, _acks, errors = open_page(browser, url)
        page.set_viewport_size({"width": 1366, "height": 768})
        page.wait_for_selector('.panel[data-bar="waiting"]', timeout=60000)
        page.wait_for_selector('.panel[data-bar="replay"]', timeout=60000)
        lay = page.evaluate(READ_LAYOUT)
        assert not any(p["bar"] == "disconnected" for p in lay["panels"]), lay["panels"]
        assert all(not p["demo"] and not p["corr"] and not p["undo"] for p in lay["panels"])
        assert lay["queue"], "the recorded requests are not in the queue"
        assert "replay" in page.inner_text("header") and "down" not in page.inner_text("#policy")
        # and a command that gets past the page (its token, JSON, its origin) is refused: nobody records it
        status, why = page.evaluate("""async () => {
          const token = document.querySelector('meta[name="flexmlfd-token"]').content;
          const r = await fetch('/api/command', {method: 'POST', body: JSON.stringify({robot: 'robot1', op: 'undo'}),
            headers: {'Content-Type': 'application/json', 'X-Flexmlfd-Token': token}});
          return [r.status, (await r.json()).error];
        }""")
        assert status == 409 and "replay" in why, (status, why)
        page.screenshot(path=str(DOCS / "gui-replay.png"))
        assert not errors, errors
    finally:
        rep.send_signal(signal.SIGINT)
        try:
            rep.wait(timeout=20)
        except subprocess.TimeoutExpired:
            rep.kill()


FILL_STATES = """() => {  // every robot waiting, with a full state (no fleet runs: nothing overwrites it)
  for (const r of S.robots) {
    const st = {private: {}, shared: {}, calculated: {}};
    Object.entries(r.features).forEach(([n, k], i) => {
      const m = r.meta[n] || {};
      st[k][n] = m.unit === "mm" ? (i % 3 ? 1234.0 : 4000.0) : m.unit === "rad" ? (i % 3 ? 0.25 : 1.8) : 1.0;
    });
    const recent = [...Array(8).keys()].map((i) => ({tick: 1000 + i, episode: 12, action: "Forward",
                                                    confidence: 0.93, confident: true, corrected: null}));
    Object.assign(r, {bar: "waiting", mode: "cba", kind: "request", tick: 1007, state: st,
                      robot_alive: true, lci_alive: true,
                      request: {id: 3, tick: 1007, since: 0, recommendation: "Right", confidence: 0.42, tau_conf: 0.6,
                                sure: false, state: st},
                      last_autonomous: {tick: 1006, action: "Forward"}, recent,
                      episodes: [10, 11, 12, 13].map((k) => ({episode: k, requests: 12, corrections: 3,
                                                              modes: ["cba"], done: k < 13})),
                      hint: {to: "autonomous",
                             why: "its last 2 whole episodes in CBA asked at most 1 time and needed no correction"},
                      can: {demonstrate: true, correct: true, undo: true, mode: true}});
  }
  render();
  return [...document.querySelectorAll('#robots .panel')].map(p => p.getBoundingClientRect().bottom);
}"""


def test_ten_panels_fit_1440x900(tmp_path, browser):
    """Ten robots' panels, each filled as a waiting robot's (the longest a panel gets: a full strip of
    steps, episode counts, a mode hint), fit a 1440x900 screen: the page alone, no fleet behind it."""
    import subprocess
    import sys

    gui = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fleet.cli",
            "gui",
            str(CONFIG),
            "--out",
            str(tmp_path),
            "--port",
            "0",
            "--stay",
            "--set",
            "robots.count=10",
            "--zenoh-listen",
            "tcp/127.0.0.1:0",
        ],
        cwd=ROOT,
    )
    try:
        page, _acks, errors = open_page(browser, wait_file(tmp_path / "gui-main.url"))
        page.set_viewport_size({"width": 1440, "height": 900})
        page.wait_for_function("document.querySelectorAll('#robots .panel').length === 10")
        bottoms = page.evaluate(FILL_STATES)
        assert len(bottoms) == 10 and max(bottoms) <= 900, bottoms
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "gui-10-robots.png"))  # a made-up state: not for docs/
        assert not errors, errors
    finally:
        gui.terminate()
        gui.wait(timeout=20)


# the page's own logic, on a made-up state (a standalone GUI, no fleet; commands answered by the test)
ACKED = "(rid) => document.querySelector(`.panel[data-robot='${rid}'] .ack`).textContent.includes('✓')"
SET_ROBOT = """([rid, fields]) => {
  const r = S.robots.find((x) => x.id === rid);
  Object.assign(r, {robot_alive: true, lci_alive: true, mode: "autonomous", bar: "executing", kind: "autonomous",
                    request: null, pending_id: null, can: {demonstrate: false, correct: true, undo: true, mode: true}},
                fields);
  render();
}"""


IN_STRIP = """(sel) => { const c = document.querySelector(sel), s = c.parentElement.getBoundingClientRect(),
                         b = c.getBoundingClientRect(); return b.top >= s.top - 1 && b.bottom <= s.bottom + 1; }"""


def steps(ticks, corrected=None):
    return [
        {"tick": t, "episode": 1, "action": "Forward", "confidence": 0.9, "confident": True, "corrected": corrected}
        for t in ticks
    ]


def ok_reply(route, body: dict, seq: int) -> None:
    """The GUI's reply to a command, as a page that routes /api/command itself fulfils it: accepted."""
    route.fulfill(
        status=200,
        content_type="application/json",
        body=json.dumps({"ok": True, "robot": body["robot"], "op": body["op"], "seq": seq, **body}),
    )


@contextlib.contextmanager
def page_without_fleet(browser, tmp_path: Path, robots: int):
    """The page of a GUI with no fleet behind it (``gui --stay``), for tests of the page's own logic that set
    its robots' state themselves (SET_ROBOT); yields the GUI process, the page and its console errors."""
    import subprocess
    import sys

    gui = subprocess.Popen(
        [sys.executable, "-m", "fleet.cli", "gui", str(CONFIG), "--out", str(tmp_path), "--port", "0", "--stay",
         "--set", f"robots.count={robots}", "--zenoh-listen", "tcp/127.0.0.1:0"],
        cwd=ROOT,
    )  # fmt: skip
    try:
        page, _acks, errors = open_page(browser, wait_file(tmp_path / "gui-main.url"))
        page.wait_for_function(f"document.querySelectorAll('#robots .panel').length === {robots}")
        yield gui, page, errors
    finally:
        if gui.poll() is None:
            gui.terminate()
            gui.wait(timeout=20)


def test_a_correction_names_the_step_judged_and_a_moved_panel_takes_no_click(tmp_path, browser):
    """The strip of recent autonomous steps: a correction relabels the step clicked in it, or the step on screen
    when Shift went down, never a newer one that came meanwhile; a panel that moved or showed a new request
    under the pointer less than a second ago takes no click; a suggestion below its tau_conf is not highlighted;
    the end is said, and once the GUI has gone the page stops trying to reach it."""
    with page_without_fleet(browser, tmp_path, 3) as (gui, page, errors):
        page.set_viewport_size({"width": 1366, "height": 768})
        bodies: list[dict] = []

        def answer(route):
            b = json.loads(route.request.post_data)
            bodies.append(b)
            ok_reply(route, b, len(bodies))

        page.route("**/api/command", answer)
        page.evaluate(SET_ROBOT, ["robot1", {"tick": 5, "recent": steps(range(1, 6))}])
        page.wait_for_timeout(1100)  # the panel has been where it is for longer than the click guard
        # by mouse: the person judged t3 (it is still in the strip): click it, then the action
        page.click('.panel[data-robot="robot1"] .strip .step[data-tick="3"]')
        page.evaluate(SET_ROBOT, ["robot1", {"tick": 7, "recent": steps(range(1, 8))}])  # newer steps meanwhile
        assert page.get_attribute('.panel[data-robot="robot1"]', "data-target") == "3"
        page.click('.panel[data-robot="robot1"] button[data-op="correction"][data-action="Left"]')
        page.wait_for_function(ACKED, arg="robot1")
        assert bodies[-1] == {"op": "correction", "action": "Left", "tick": 3, "robot": "robot1", "teacher": "teacher"}
        # a full strip (view.STRIP steps) shows its newest rows; an older step is reached by scrolling it
        page.mouse.move(700, 5)
        page.evaluate(SET_ROBOT, ["robot1", {"tick": 40, "recent": steps(range(40 - STRIP + 1, 41))}])
        oldest = f'.panel[data-robot="robot1"] .strip .step[data-tick="{40 - STRIP + 2}"]'
        assert page.locator('.panel[data-robot="robot1"] .strip .step').count() == STRIP
        assert not page.evaluate(IN_STRIP, oldest)  # scrolled away, newest first
        box = page.locator('.panel[data-robot="robot1"] .strip').bounding_box()
        page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)  # the strip holds still
        for _ in range(10):
            if page.evaluate(IN_STRIP, oldest):
                break
            page.mouse.wheel(0, 13)
            page.wait_for_timeout(100)
        assert page.evaluate(IN_STRIP, oldest)
        chip = page.locator(oldest).bounding_box()
        page.mouse.click(chip["x"] + chip["width"] / 2, chip["y"] + chip["height"] / 2)
        assert page.get_attribute('.panel[data-robot="robot1"]', "data-target") == str(40 - STRIP + 2)
        page.mouse.move(700, 5)  # let go: the strip shows its newest rows again
        page.evaluate(SET_ROBOT, ["robot1", {"tick": 41, "recent": steps(range(41 - STRIP + 1, 42))}])
        assert page.evaluate("document.querySelector('.panel[data-robot=\"robot1\"] .strip').scrollTop") == 0
        # by keyboard: the step on screen when Shift went down, though newer ones come before the digit
        page.mouse.move(700, 5)  # the pointer off the panels
        page.evaluate(SET_ROBOT, ["robot2", {"tick": 9, "recent": steps(range(4, 10))}])
        page.click('.panel[data-robot="robot2"] .bar')
        page.mouse.move(700, 5)
        page.keyboard.down("Shift")
        page.evaluate(SET_ROBOT, ["robot2", {"tick": 11, "recent": steps(range(4, 12))}])
        page.keyboard.press("Digit2")
        page.keyboard.up("Shift")
        page.wait_for_function(ACKED, arg="robot2")
        assert bodies[-1]["op"] == "correction" and bodies[-1]["tick"] == 9 and bodies[-1]["action"] == "Left"
        # a step already corrected shows so, and its correction buttons wait for another step to be marked
        page.evaluate(SET_ROBOT, ["robot3", {"tick": 4, "recent": steps([4], corrected="Stop")}])
        assert page.get_attribute('.panel[data-robot="robot3"] .step[data-tick="4"]', "data-corrected") == "Stop"
        assert page.is_disabled('.panel[data-robot="robot3"] button[data-op="correction"][data-action="Left"]')
        # a request that just appeared under the pointer takes no click; the suggestion below tau is not highlighted
        n = len(bodies)
        req = {"id": 7, "tick": 12, "since": 0, "recommendation": "Forward", "confidence": 0.31, "tau_conf": 0.62,
               "sure": False, "state": {"private": {}, "shared": {}, "calculated": {}}}  # fmt: skip
        waiting = {"mode": "cba", "bar": "waiting", "kind": "request", "tick": 12, "request": req,
                   "can": {"demonstrate": True, "correct": False, "undo": True, "mode": True}}  # fmt: skip
        page.evaluate(SET_ROBOT, ["robot3", waiting])
        page.click('.panel[data-robot="robot3"] button[data-op="demonstration"][data-action="Forward"]')
        page.wait_for_selector("#errors .err:has-text('robot3: not sent')")
        assert len(bodies) == n
        assert page.locator('.panel[data-robot="robot3"] button.rec-btn').count() == 0
        assert "unsure" in page.inner_text('.panel[data-robot="robot3"] .rec')
        page.wait_for_timeout(1100)  # read for a second: now the click goes out, with the request id it showed
        page.click('.panel[data-robot="robot3"] button[data-op="demonstration"][data-action="Left"]')
        page.wait_for_function(ACKED, arg="robot3")
        assert bodies[-1]["op"] == "demonstration" and bodies[-1]["request_id"] == 7, bodies[-1]
        sure = dict(waiting, request=dict(req, id=8, confidence=0.9, sure=True))
        page.evaluate(SET_ROBOT, ["robot3", sure])
        assert page.get_attribute('.panel[data-robot="robot3"] button.rec-btn', "data-action") == "Forward"
        # the end: said on the page; once the GUI has gone, no more connection attempts
        end = {
            "learned": True,
            "why": "learned: 3 whole episodes in a row with no request and no correction",
            "rows": [["demonstrations", 12]],
            "files": {"folder": str(tmp_path)},
            "evaluate": "flexmlfd evaluate",
        }
        page.evaluate("(end) => { S.finished = true; S.end = end; render(); }", end)
        assert "Training is done" in page.inner_text("#end") and str(tmp_path) in page.inner_text("#end")
        sockets: list = []
        page.on("websocket", lambda ws: sockets.append(ws.url))
        gui.terminate()
        gui.wait(timeout=20)
        page.wait_for_selector("#link:has-text('session ended')")
        page.wait_for_timeout(3000)
        assert sockets == [], sockets
        shot(page, "gui-page-logic.png")
        assert not errors, errors


def test_a_key_corrects_the_robot_the_person_turned_to_when_an_earlier_answer_is_acknowledged(tmp_path, browser):
    """A demonstration's acknowledgement moves the keyboard on to the next request only if the person has not
    turned to another robot meanwhile: a person who answered robot1, then marked a step in robot2's strip, relabels
    that step of robot2 with Shift+digit even when robot1's acknowledgement comes in between (the page moved the
    keyboard back to robot1, and the correction went to another robot's step: benchmarks/person_at_page.py saw
    three such corrections in a 7-robot run)."""
    with page_without_fleet(browser, tmp_path, 2) as (_gui, page, errors):
        bodies: list[dict] = []
        held: list = []  # the demonstration's reply, kept back

        def answer(route):
            b = json.loads(route.request.post_data)
            bodies.append(b)
            if b["op"] == "demonstration":
                held.append((route, b))
            else:
                ok_reply(route, b, len(bodies))

        page.route("**/api/command", answer)
        req = {"id": 7, "tick": 6, "since": 0, "recommendation": "Left", "confidence": 0.9, "tau_conf": 0.5,
               "sure": True, "state": {"private": {}, "shared": {}, "calculated": {}}}  # fmt: skip
        waiting = {"mode": "cba", "bar": "waiting", "kind": "request", "tick": 6, "request": req,
                   "can": {"demonstrate": True, "correct": False, "undo": True, "mode": True}}  # fmt: skip
        page.evaluate(SET_ROBOT, ["robot1", waiting])
        page.evaluate(SET_ROBOT, ["robot2", {"tick": 6, "recent": steps(range(1, 7))}])
        page.wait_for_timeout(1100)  # both panels have been where they are for longer than the click guard
        page.click('.panel[data-robot="robot1"] button[data-op="demonstration"][data-action="Left"]')
        page.wait_for_function("() => document.body.dataset.selected === 'robot1'")
        deadline = time.monotonic() + 10
        while not held:
            assert time.monotonic() < deadline, "the demonstration never left the page"
            page.wait_for_timeout(20)
        page.click('.panel[data-robot="robot2"] .strip .step[data-tick="3"]')  # the person turns to robot2
        assert page.evaluate("() => document.body.dataset.selected") == "robot2"
        route, b = held.pop()
        ok_reply(route, b, len(bodies))  # robot1's acknowledgement arrives now
        page.wait_for_function(ACKED, arg="robot1")
        assert page.evaluate("() => document.body.dataset.selected") == "robot2"
        page.mouse.move(700, 5)
        page.keyboard.down("Shift")
        page.keyboard.press("Digit2")
        page.keyboard.up("Shift")
        page.wait_for_function(ACKED, arg="robot2")
        assert {k: bodies[-1][k] for k in ("robot", "op", "tick")} == {"robot": "robot2", "op": "correction", "tick": 3}
        assert not errors, errors
