"""The LCI's copy of a shared policy (``policy.shared_replica``, lci/shared_copy.py) in a real fleet: every
component its own OS process over Zenoh. The same session as with every decision a query, event by
event, and as the in-process trainer's; with one teacher, and with a team whose commands of one tick
train the common policy concurrently (coalesced fits: an LCI's own train reply is not the newest model)."""

import re
from pathlib import Path

import pytest

from fleet.config import load_config
from fleet.inproc.training import train
from fleet.launch.launcher import overrides_from, run
from fleet.launch.summary import read_records
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration


def decisions(out: Path, rid: str) -> tuple[int, int]:
    """(decisions that asked the policy, of them answered by the LCI's own copy), from its last log line."""
    line = [x for x in (out / "proc" / f"lci-{rid}.log").read_text().splitlines() if "decisions:" in x][-1]
    m = re.search(r"\((\d+) asked the policy, (\d+) of them its copy here\)", line)
    return int(m[1]), int(m[2])


def by_tick(records) -> list:
    return sorted((e.as_json() for e in records), key=lambda e: (e["tick"], e["robot"]))


def test_an_lci_decides_with_its_copy_of_the_common_policy_as_the_service_would(tmp_path):
    over = overrides_from(3, "common", 2, extra={"clock.max_training_s": 150.0})
    run(str(CONFIG), str(tmp_path / "copy"), {**over, "policy.shared_replica": True})
    run(str(CONFIG), str(tmp_path / "service"), {**over, "policy.shared_replica": False})
    copy = read_records(tmp_path / "copy")
    assert copy == read_records(tmp_path / "service")
    assert copy == train(load_config(CONFIG, over), keep=True).records
    for rid in ("robot1", "robot2", "robot3"):
        asked, local = decisions(tmp_path / "copy", rid)
        assert asked > 50 and local > asked // 2, (rid, asked, local)
        assert decisions(tmp_path / "service", rid) == (asked, 0)


def test_a_team_teaching_one_common_policy_is_the_in_process_session_with_the_copies(tmp_path):
    over = overrides_from(
        4,
        "common",
        3,
        extra={
            "teacher.count": 2,
            "teacher.allocation": "shared",
            "clock.max_training_s": 120.0,
            "policy.shared_replica": True,
        },
    )
    run(str(CONFIG), str(tmp_path), over)
    r = train(load_config(tmp_path / "config.json"), keep=True)
    assert by_tick(read_records(tmp_path)) == by_tick(r.records)
    assert sum(decisions(tmp_path, rid)[1] for rid in ("robot1", "robot2", "robot3", "robot4")) > 100
