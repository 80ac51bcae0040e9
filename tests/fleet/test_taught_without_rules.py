"""A task a person teaches needs no code beyond its world (issue 24): a domain with no task rules is
taught at the real page in Chromium; the person demonstrates and ends each episode with the page's
"episode done" control; the fleet learns; ``evaluate`` then reports what it can without rules."""

from __future__ import annotations

import json
import threading
import time

import pytest

from fleet.config import load_config
from fleet.inproc.offline import evaluate, fit_from_logs, format_report
from fleet.launch.launcher import run
from fleet.lockstep.episodes import ReportedDone
from tests.fleet.test_gui_browser import browser, open_page, wait_file  # noqa: F401 (browser: a fixture)

TASK = "tests.fleet.toy_domains:NO_RULES"


def config(tmp_path):
    path = tmp_path / "line.toml"
    path.write_text(
        "features = [{ name = 'x', kind = 'private', min = -5.0, max = 5.0, unit = 'm' }]\n"
        "actions = ['Left', 'Right', 'Stop']\n"
        f"[fleet]\nname = 'line'\ntask = '{TASK}'\n"
        "[robots]\ncount = 1\nplatform = 'cart'\n"
        "[policy]\nmin_points = 3\n"
        "[teacher]\nkind = 'human'\n"
        "[clock]\nmode = 'wall'\nspeed = 4.0\nclean_episodes = 2\nmax_training_s = 600.0\nmax_episode_s = 30.0\n"
        "[gui]\nport = 0\n"
    )
    return path


def test_without_rules_an_episode_ends_when_a_world_says_so():
    rule = ReportedDone()
    assert not rule.episode_done({"r1": {"x": 1.0, "world": {}}}, None)
    assert rule.episode_done({"r1": {"x": 1.0, "world": {"episode_done": 1.0}}, "r2": {"world": {}}}, None)


@pytest.mark.integration
def test_a_person_teaches_a_domain_without_rules_and_ends_its_episodes_at_the_page(tmp_path, browser):  # noqa: F811
    path = config(tmp_path)
    out = tmp_path / "run"
    result: dict = {}

    def go():
        try:
            result["summary"] = run(str(path), str(out))
        except Exception as exc:  # reported below
            result["error"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    page, _acks, errors = open_page(browser, wait_file(out / "gui-main.url"))
    ended = 0
    deadline = time.monotonic() + 240
    last_end_tick = -1
    while t.is_alive() and time.monotonic() < deadline:
        s = page.evaluate("async () => (await fetch('/api/state')).json()")
        if s.get("finished"):
            break
        r = s["robots"][0]
        req = r.get("request")
        x = ((req or r).get("state") or {}).get("private", {}).get("x")  # the x the page shows
        if req is not None and x is not None:  # the person: right until x = 2 m, then stop
            action = "Right" if x < 2.0 - 1e-6 else "Stop"
            page.evaluate(
                "([id, a]) => send('robot1', {op: 'demonstration', action: a, request_id: id})", [req["id"], action]
            )
        elif x is not None and x >= 2.0 - 1e-6 and r.get("action") == "Stop" and r["tick"] != last_end_tick:
            page.click("#episode-end")  # the goal is reached: the person ends the episode
            last_end_tick = r["tick"]
            ended += 1
        time.sleep(0.1)
    t.join(timeout=60)
    assert "error" not in result, result.get("error")
    summary = result["summary"]
    assert summary["learned"] is True, json.dumps(summary)[:2000]
    assert ended >= 2 and not errors
    assert summary["episodes_completed"] >= 2  # ended at the page: a completed episode, as the teacher judged it

    # evaluate without rules: completion only from a world's fact (this world reports none), confidence,
    # the requests CBA would have made, and a word on what it cannot judge
    cfg = load_config(path, {"teacher.kind": "human"})
    rep = evaluate(cfg, fit_from_logs([str(out / "logs")], "individual"), 2, 1001)
    assert rep["agreement"] is None and "no task rules" in rep["cannot"]
    assert rep["states"] > 0 and 0.0 <= rep["confident_fraction"] <= 1.0 and rep["would_request"] >= 0
    assert "no task rules to judge the actions by" in format_report(rep)
