"""A fleet that cannot form says so (issue 15): the pure part (who is missing, why, in one text) and one
real 2-robot run in which an LCI's process is alive but never declares its liveliness token."""

import os
import signal
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from fleet.launch import formation
from fleet.launch.formation import ProcState, explain, form_timeout_s, missing
from fleet.launch.launcher import overrides_from, run
from tests.conftest import CONFIG


def test_missing_lists_every_absent_peer_in_the_topology_order():
    want = [("policy", "service"), ("robot", "robot1"), ("robot", "robot2"), ("lci", "robot1"), ("lci", "robot2")]
    seen = {"policy": {"service"}, "robot": {"robot1"}, "lci": set()}
    assert missing(want, seen) == ["robot/robot2", "lci/robot1", "lci/robot2"]
    assert missing(want, {"policy": {"service"}, "robot": {"robot1", "robot2"}, "lci": {"robot1", "robot2"}}) == []


def test_explain_says_for_each_missing_process_why():
    states = {
        "lci/robot7": ProcState(11, 1, 3, "proc/lci-robot7.log", "ValueError: bad gamma"),
        "robot/robot24": ProcState(4242, None, 0, "proc/robot-robot24.log", "robot robot24: starting"),
    }
    text = explain(["lci/robot7", "robot/robot24", "recorder/x"], states, 60.0, 49)
    lines = text.splitlines()
    assert lines[0].startswith("the fleet did not form: 3 of 49 processes never came up within 60 s")
    assert lines[1] == (
        "  lci/robot7 never came up: its process exited 1 (restarted 3 times), "
        "see proc/lci-robot7.log: ValueError: bad gamma"
    )
    assert lines[2].startswith("  robot/robot24: process alive (pid 4242) but no liveliness token after 60 s")
    assert lines[2].endswith("robot robot24: starting")
    assert "recorder/x: no process of this run is it" in lines[3]
    seen_up = ProcState(7, None, 0, "proc/lci-robot3.log", "lci robot3 up (policy robot3, mode cba)", logged_up=True)
    assert "did not reach the clock in 60 s (Zenoh discovery)" in explain(
        ["lci/robot3"], {"lci/robot3": seen_up}, 60.0, 49
    )


def test_the_formation_timeout_grows_with_the_fleet_unless_set():
    cfg = SimpleNamespace(clock=SimpleNamespace(peer_timeout_s=20.0, form_timeout_s=0.0))
    assert form_timeout_s(cfg, 15) == 150.0 and form_timeout_s(cfg, 121) == 362.0
    cfg.clock.form_timeout_s = 7.0
    assert form_timeout_s(cfg, 121) == 7.0


def test_last_line_and_the_clock_record_round_trip(tmp_path):
    log = tmp_path / "x.log"
    log.write_text("one\ntwo\n\n")
    assert formation.last_line(log) == "two"
    assert formation.last_line(tmp_path / "none.log").startswith("(cannot read it")
    formation.write_failure(tmp_path, ["lci/robot2"], 12.34, 7)
    assert formation.read_failure(tmp_path) == {"missing": ["lci/robot2"], "waited_s": 12.3, "total": 7}


@pytest.mark.integration
def test_a_fleet_that_cannot_form_ends_the_run_naming_who_is_missing(tmp_path):
    """LCI robot2 is frozen (SIGSTOP) as soon as it starts: its process is alive, its token never comes.
    The run ends within the formation timeout, naming it, instead of waiting for ever."""
    frozen: list = []

    def freeze(procs, _settings):
        lci = next(p for p in procs if p.role == "lci" and p.ident == "robot2")
        clock = next(p for p in procs if p.role == "clock")
        os.kill(lci.popen.pid, signal.SIGSTOP)
        frozen.append(lci.popen.pid)

        def thaw():  # once the clock has given up, let it see the launcher's SIGTERM
            clock.popen.wait()
            os.kill(lci.popen.pid, signal.SIGCONT)

        threading.Thread(target=thaw, daemon=True).start()

    with pytest.raises(RuntimeError) as err:
        run(
            str(CONFIG),
            str(tmp_path),
            overrides_from(2, "individual", 1, extra={"clock.form_timeout_s": 25.0}),
            on_started=freeze,
        )
    msg = str(err.value)
    assert "the fleet did not form: 1 of 6 processes never came up" in msg, msg
    assert f"lci/robot2: process alive (pid {frozen[0]}) but no liveliness token after" in msg, msg
    assert "proc/lci-robot2.log" in msg, msg
    assert "robot/robot1" not in msg and "lci/robot1" not in msg, msg
    assert not (Path(tmp_path) / "summary.json").exists()
