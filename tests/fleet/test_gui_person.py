"""The short version of benchmarks/person_at_page.py (issue 29): a person model teaches two robots from the
real page in headless Chromium until they have learned, reading only the page, answering the first waiting
panel with ``n`` + digit or a click after 1.5-3 s, correcting wrong autonomous steps it saw at the step it
judged. What must hold whatever the machine's speed (no timing assertions): it learns, the page says so, every
answer was given with the queue's head as the first panel, no correction landed on another tick than the one
judged, no demonstration went to another request than the one read, and the page stops trying to reach the
GUI once the session has ended."""

import importlib.util
import os

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.integration


def bench():
    spec = importlib.util.spec_from_file_location("person_at_page", ROOT / "benchmarks" / "person_at_page.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_person_model_teaches_two_robots_from_the_page_until_learned(tmp_path):
    m = bench()
    if not os.path.exists(m.CHROMIUM):
        pytest.fail(f"{m.CHROMIUM} is missing: `make test` installs Debian's chromium package")
    # one clean episode and no 60-step certificate (the shipped config's 3 and 60, issue 25): this is the page's
    # test, and the benchmark runs the shipped rule
    # a quick person (reactions 1.1-1.6 s, just above the page's one-second guard on a panel that moved): the
    # page's flow is what is tested here; the benchmark's person has the slower defaults
    quick = m.Person(
        demo_reaction=(1.1, 1.6), corr_reaction=(1.1, 1.6), mode_reaction=(0.6, 1.0), hold_reaction=(0.6, 1.0)
    )
    r = m.session(
        2, "individual", 3.0, tmp_path, quick, clean=1, certify=0, max_wall_s=900, episodes=0, reference=False
    )
    assert r["error"] is None, r["error"]
    assert r["learned"] is True and r["page_said"] == "learned", r
    assert "Training is done" in r["end_text"] and str(tmp_path) in r["end_text"]
    answered, checked = map(int, r["head_first_at_answer"].split("/"))
    assert checked > 0 and answered == checked, r["head_first_at_answer"]
    assert r["wrong_steps"]["corrections_on_another_tick"] == 0
    assert r["misdirected_demonstrations"] == 0
    assert r["demonstrations"] > 0 and r["labels"] == r["demonstrations"] + r["corrections"]
    assert not r["page_errors"], r["page_errors"]
    assert r["console_errors_after_end"] == 0  # no retries once the session has ended
    assert (tmp_path / "person.json").exists()
