"""``flexmlfd experiment`` end to end with real runs (every fleet component its own process over Zenoh),
kept small: 1 and 2 robots, a common policy, one seed."""

import json
from pathlib import Path

import pytest

from fleet import cli
from fleet.launch.launcher import overrides_from, run
from fleet.launch.summary import read_records
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration

FIGS = [
    "autonomy.png",
    "training_time.png",
    "demos_per_robot.png",
    "demos_total.png",
    "attention.png",
    "simultaneous.png",
    "delay.png",
    "waiting_over_time.png",
    "rohe.png",
]


def test_scalability_experiment_writes_results_report_and_plots_and_resumes(tmp_path):
    out = tmp_path / "exp"
    argv = [
        "experiment",
        "scalability",
        "--robots",
        "1,2",
        "--seeds",
        "1",
        "--policy",
        "common",
        "--jobs",
        "2",
        "--set",
        "clock.max_training_s=900",
        "--out",
        str(out),
    ]
    assert cli.main(argv) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["meta"]["finished"] == res["meta"]["planned"] == 2
    for f in FIGS:
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
    report = (out / "report.md").read_text()
    assert "training_time.png" in report and "| 2 | 1 |" in report
    assert "| common-capacity-bool-fifo | 2 | tune | 1 |" in report  # the seed sets' table: seed 1 is a tuning seed
    # the numbers in results.json are the runs' own summaries
    for r in res["runs"]:
        d = out / "runs" / r["run"]
        own = json.loads((d / "summary.json").read_text())
        for k in ("demonstrations_total", "training_time_s", "mean_wait_s", "longest_request_period_s", "learned"):
            assert r[k] == own[k]
        assert (d / "logs" / "robot1.mcap").stat().st_size > 0  # every run keeps its MCAP logs
        agg = res["aggregates"]["common-capacity-bool-fifo@tune"]["by_robots"][str(own["robots"])]
        assert agg["demonstrations_total"]["mean"] == own["demonstrations_total"]
        assert agg["training_time_s"]["n"] == 1
    # a second invocation runs nothing: every run is finished
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/summary.json")}
    assert cli.main(argv) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/summary.json")} == stamps
    assert len(json.loads((out / "results.json").read_text())["meta"]["invocations"]) == 1


def test_a_staggered_robot_joins_later_and_the_fleet_still_learns(tmp_path):
    s = run(
        str(CONFIG),
        str(tmp_path),
        overrides_from(2, "common", 1, extra={"robots.stagger_s": 15.0, "clock.max_training_s": 900.0}),
    )
    recs = read_records(Path(tmp_path))
    r2 = [r for r in recs if r.robot == "robot2"]
    assert all(r.mode == "off" for r in r2 if r.time < 15.0 - 1e-9)
    joined = [r for r in r2 if r.time >= 15.0 - 1e-9]
    assert joined[0].mode == "cba"  # it joins in CBA; later the teacher may switch it to autonomous
    assert all(r.mode in ("cba", "autonomous") for r in joined)
    assert any(r.kind == "request" for r in r2)
    assert s["learned"] and s["training_time_s"] > 15.0
    run_eps = json.loads((Path(tmp_path) / "episodes.json").read_text())
    eps, tick_s = run_eps["episodes"], run_eps["tick_s"]  # the config's clock.tick_s (1 s in beacon_homing)
    assert not any(e.get("clean") for e in eps if e["start_tick"] * tick_s < 15.0)
