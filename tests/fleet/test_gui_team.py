"""Two people teach one fleet, each at their own page (a team of teachers, fleet/gui/team.py), in a real
headless Chromium in front of a real fleet: separate processes, real Zenoh peers, real MCAP logs.

Each person sees their own queue (partition: the robots dealt to them) and everyone else's; a closed page
hands its robots back; a take moves a robot to the taker's queue; two people answering one request at
once cannot both demonstrate (the LCI takes the first and refuses the second, naming who gave it)."""

import os
import signal
import time

import pytest

from fleet.bus.keys import Keys
from fleet.bus.node import Node
from fleet.bus.zconfig import ZenohSettings, free_port
from fleet.config import load_config
from fleet.launch.launcher import overrides_from
from fleet.launch.processes import plan
from lci.log import read_log
from tests.conftest import CONFIG
from tests.fleet.test_gui_browser import browser, open_page, shot, wait_file  # noqa: F401 (the fixture)

pytestmark = pytest.mark.integration

MY_QUEUE = "() => [...document.querySelectorAll('#queue li[data-robot]')].map(li => li.dataset.robot).sort()"
OTHERS = "() => [...document.querySelectorAll('#queue-others li[data-robot]')].map(li => li.dataset.robot).sort()"
# both pages answer robot4's request (the one their panel shows) as fast as a script can: who gets it
BOTH = """(rid) => { const r = S.robots.find(x => x.id === rid);
  window.__answer = demonstrate(rid, "Search", r.request.id); return r.request.id; }"""


def until(page, script: str, want, timeout: float = 60.0):
    """Poll ``script`` on ``page`` until it returns ``want``; the last value otherwise (the assert shows it)."""
    deadline = time.monotonic() + timeout
    got = None
    while time.monotonic() < deadline:
        got = page.evaluate(script)
        if got == want:
            return got
        page.wait_for_timeout(100)
    return got


def test_two_people_each_at_their_own_page_share_the_fleet(tmp_path, browser):  # noqa: F811
    over = overrides_from(
        4, "individual", 1, "human", {"gui.port": 0, "teacher.count": 2, "teacher.allocation": "partition"}
    )
    cfg = load_config(CONFIG, over)
    assert cfg.people == ["person1", "person2"]
    resolved = tmp_path / "config.json"
    resolved.write_text(cfg.model_dump_json())
    port = free_port()
    child = ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"])
    procs = plan(cfg, resolved, tmp_path, child)
    pages = {p.ident: p for p in procs if p.role == "teacher"}
    assert sorted(pages) == ["person1", "person2"] and all(p.argv[3] == "gui" for p in pages.values())
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with Node(Keys(cfg.fleet.name), "launcher", "test", ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"])):
        for p in procs:
            p.start(env)
        try:
            url1, url2 = (wait_file(tmp_path / f"gui-{t}.url") for t in ("person1", "person2"))
            ann, ann_acks, ann_errors = open_page(browser, url1)
            ben, ben_acks, ben_errors = open_page(browser, url2)
            for page in (ann, ben):
                for rid in cfg.robot_ids:
                    page.wait_for_selector(f'.panel[data-robot="{rid}"][data-bar="waiting"]', timeout=60000)
            # each sees their own queue: the robots partition deals them, the others' below with a take
            assert until(ann, MY_QUEUE, ["robot1", "robot3"]) == ["robot1", "robot3"]
            assert until(ben, MY_QUEUE, ["robot2", "robot4"]) == ["robot2", "robot4"]
            assert until(ann, OTHERS, ["robot2", "robot4"]) == ["robot2", "robot4"]
            assert ann.get_attribute('.panel[data-robot="robot2"]', "data-owner") == "person2"
            assert "you: person1" in ann.inner_text("#team") and "person2 here" in ann.inner_text("#team")
            assert ann.input_value("#teacher-name") == "person1" and ann.is_disabled("#teacher-name")
            shot(ann, "gui-team-person1.png")
            shot(ben, "gui-team-person2.png")
            # a closed page hands its robots back; opened again, they are dealt again
            ben.close()
            assert until(ann, MY_QUEUE, cfg.robot_ids) == cfg.robot_ids
            assert "person2 away" in ann.inner_text("#team")
            ben, ben_acks, ben_errors = open_page(browser, url2)
            assert until(ben, MY_QUEUE, ["robot2", "robot4"]) == ["robot2", "robot4"]
            assert until(ann, MY_QUEUE, ["robot1", "robot3"]) == ["robot1", "robot3"]
            # a take: robot2 into person1's queue, out of person2's
            ann.click('#queue-others button.take[data-robot="robot2"]')
            assert until(ann, MY_QUEUE, ["robot1", "robot2", "robot3"]) == ["robot1", "robot2", "robot3"]
            assert until(ben, MY_QUEUE, ["robot4"]) == ["robot4"]
            assert until(ben, OTHERS, ["robot1", "robot2", "robot3"]) == ["robot1", "robot2", "robot3"]
            # both answer robot4's request at once: one demonstration is recorded, the other refused
            ids = {ann.evaluate(BOTH, "robot4"), ben.evaluate(BOTH, "robot4")}
            assert len(ids) == 1, ids  # the same request on both pages
            replies = [page.evaluate("() => window.__answer") for page in (ann, ben)]
            ok = [r for r in replies if r["ok"]]
            refused = [r for r in replies if not r["ok"]]
            assert len(ok) == 1 and len(refused) == 1, replies
            assert "already answered by person" in refused[0]["error"], refused
            # a person's page killed: the other gets its robots back (liveliness)
            pages["person2"].popen.send_signal(signal.SIGKILL)
            pages["person2"].popen.wait()
            ann.wait_for_function(
                "() => S.team && S.team.teachers.find(t => t.id === 'person2').here === false"
                " && Object.values(S.team.owner).every(o => o === 'person1')",
                timeout=30000,
            )
            assert ann.get_attribute('.panel[data-robot="robot4"]', "data-owner") == "person1"
            assert not ann_errors and not ben_errors, (ann_errors, ben_errors)
        finally:
            clock = next(p for p in procs if p.role == "clock")
            clock.popen.send_signal(signal.SIGTERM)  # the stop tick ends every other role
            for p in procs:
                try:
                    p.popen.wait(timeout=20)
                except Exception:
                    p.popen.kill()
    recs = [r for _, r, _ in read_log(tmp_path / "logs" / "robot4.mcap").records if r.kind == "demonstration"]
    assert len(recs) == 1 and recs[0].teacher in ("person1", "person2"), recs
    assert recs[0].request_id == next(iter(ids))
    assert recs[0].teacher == ("person1" if replies[0]["ok"] else "person2")  # the label names its teacher
