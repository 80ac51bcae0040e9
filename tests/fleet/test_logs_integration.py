"""Session logs of a real run: one 5-robot fleet (every component its own process, real Zenoh peers)
recorded by `run --record` and by a second `flexmlfd record` that is SIGKILLed mid-run; then the
session log alone gives back the run's summary, a replay delivers every message byte-identical and
in order to a real subscriber, and policies fitted from the demonstration logs are evaluated."""

import json
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict

import pytest
import zenoh

from fleet.bus.keys import Keys
from fleet.bus.zconfig import ZenohSettings, build_config, free_port
from fleet.cli import main as cli
from fleet.launch.launcher import overrides_from, run
from fleet.logs.info import info
from fleet.logs.reader import read_mcap, session_summary
from fleet.logs.replay import remapped, replay
from fleet.metrics import FROM_TEACHER_LOGS
from lci.log import effective, read_log
from tests.conftest import CONFIG

pytestmark = pytest.mark.integration

WALL = ("wall_time_s", "clock_wall_time_s", "ticks_per_s")
KILL_AT_BYTES = 120_000


@pytest.fixture(scope="module")
def run5(tmp_path_factory):
    out = tmp_path_factory.mktemp("run5")
    state = {}

    def second_recorder(procs, settings):
        f = open(out / "killed-recorder.log", "wb")
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fleet.cli",
                "record",
                str(out / "config.json"),
                "--out",
                str(out / "killed.mcap"),
                "--id",
                "killed",
                *settings.to_args(),
            ],
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        state["popen"] = p

        def watch():
            path = out / "killed.mcap"
            while p.poll() is None and "done" not in state:
                if path.exists() and path.stat().st_size > KILL_AT_BYTES:
                    p.send_signal(signal.SIGKILL)
                    state["killed_mid_run"] = True
                    return
                time.sleep(0.05)

        threading.Thread(target=watch, daemon=True).start()

    s = run(
        str(CONFIG),
        str(out),
        overrides_from(5, "individual", 1, extra={"clock.max_training_s": 250.0}),
        on_started=second_recorder,
        record=str(out / "session.mcap"),
    )
    state["done"] = True
    p = state["popen"]
    if p.poll() is None:
        p.send_signal(signal.SIGKILL)
    p.wait()
    return out, s, state


def test_the_session_log_alone_gives_back_the_runs_summary(run5):
    out, s, _ = run5
    c = read_mcap(out / "session.mcap")
    assert not c.truncated and c.kind == "session"
    again = session_summary(c)
    expected = {k: v for k, v in s.items() if k not in WALL + FROM_TEACHER_LOGS}
    assert again == expected
    assert json.loads((out / "summary.json").read_text()) == s
    # demonstrations and corrections per robot: session log == demonstration logs == summary
    i = info(c)
    assert i["robots"] == [f"robot{k}" for k in range(1, 6)]
    for rid in i["robots"]:
        recs = [r for _, r, _ in read_log(out / "logs" / f"{rid}.mcap").records]
        assert (
            i["per_robot"][rid]["demonstrations"]
            == s["demonstrations_per_robot"][rid]
            == sum(r.kind == "demonstration" for r in recs)
        )
        assert (
            i["per_robot"][rid]["corrections"]
            == s["corrections_per_robot"][rid]
            == sum(r.kind == "correction" for r in recs)
        )
    assert set(i["per_kind"]) == {"private", "shared", "calculated", "control"}
    # one private and one calculated state per robot and tick (more if a stalled tick was re-announced)
    assert i["per_kind"]["private"] == i["per_kind"]["calculated"] >= 5 * s["ticks"]
    assert sum(i["per_kind"].values()) == i["messages"]
    md = c.metadata
    assert md["session"]["seed"] == "1" and json.loads(md["config"]["json"])["robots"]["count"] == 5
    assert int(md["recorder"]["written"]) + int(md["recorder"]["scenes"]) == len(c.messages)
    assert md["recorder"]["dropped_malformed"] == "0" and int(md["recorder"]["scenes"]) > 0
    # the demonstration logs: wall-clock log time (a viewer's date is the run's), simulated publish time
    started = int(md["session"]["started_unix_ns"])
    for m in read_mcap(out / "logs" / "robot1.mcap").messages:
        assert m.log_time > started and m.publish_time == int(json.loads(m.data)["time"] * 1e9)


def test_log_info_reads_session_and_demonstration_logs(run5, capsys):
    out, s, _ = run5
    demo = sorted(str(p) for p in (out / "logs").glob("*.mcap"))
    assert cli(["log", "info", str(out / "session.mcap"), *demo, "--json"]) == 0
    infos = json.loads(capsys.readouterr().out)
    assert [i["type"] for i in infos] == ["session"] + ["demonstrations"] * 5
    for i in infos[1:]:
        (rid,) = i["robots"]
        assert i["per_robot"][rid]["demonstrations"] == s["demonstrations_per_robot"][rid]
    assert cli(["log", "info", str(out / "session.mcap")]) == 0
    text = capsys.readouterr().out
    assert "complete" in text and "robot5" in text and "flexmlfd/beacon/lci/robot1/event" in text
    assert (
        cli(
            [
                "log",
                "cat",
                str(out / "session.mcap"),
                "--topics",
                "flexmlfd/beacon/lci/*/event",
                "--start",
                "0",
                "--end",
                "1000",
            ]
        )
        == 0
    )
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines and all(x["schema"] == "flexmlfd.LciEvent" for x in lines)
    assert cli(["log", "cat", str(out / "session.mcap"), "--topics", "nothing/here"]) == 2
    assert "matches no channel" in capsys.readouterr().err


def test_a_sigkilled_recorder_leaves_a_readable_log(run5, capsys):
    out, _, state = run5
    assert state.get("killed_mid_run"), "the second recorder was not killed during the run"
    c = read_mcap(out / "killed.mcap")
    full = read_mcap(out / "session.mcap")
    i = info(c)
    assert i["truncated"] and i["messages"] > 0 and i["chunks"] > 0
    assert i["bytes_read"] <= i["bytes_total"]
    # every recovered message is one the clean recorder got too, and no complete chunk is missing:
    # per channel, sequences run 1, 2, 3, ... without a gap
    have = Counter((m.topic, m.data) for m in full.messages)
    # (the Foxglove scene is each recorder's own, stamped with its receipt times)
    assert all(have[(m.topic, m.data)] for m in c.messages if not m.schema.startswith("foxglove."))
    seqs = defaultdict(list)
    for m in c.messages:
        seqs[(m.topic, m.encoding)].append(m.sequence)
    assert all(v == list(range(1, len(v) + 1)) for v in seqs.values())
    assert cli(["log", "info", str(out / "killed.mcap")]) == 0
    text = capsys.readouterr().out
    assert "TRUNCATED" in text and f"recovered {i['messages']} messages" in text


def test_replay_at_rate_0_delivers_every_message_in_order_byte_identical(run5):
    out, _, _ = run5
    msgs = read_mcap(out / "session.mcap").messages
    port = free_port()
    got = []
    sub_session = zenoh.open(build_config(ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"])))
    try:
        sub = sub_session.declare_subscriber(
            Keys("replayed").all(),
            lambda smp: got.append((str(smp.key_expr), str(smp.encoding), smp.payload.to_bytes())),
        )
        plan = remapped(msgs, "replayed")
        sent = replay(plan, ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"]), rate=0, wait_s=10)
        deadline = time.monotonic() + 30
        while len(got) < len(plan) and time.monotonic() < deadline:
            time.sleep(0.05)
        sub.undeclare()
    finally:
        sub_session.close()
    assert sent == len(plan) == sum(not m.schema.startswith("foxglove.") for m in msgs)  # the scene: not replayed
    expected = [(k, m.encoding, m.data) for k, m in plan]
    assert all(k.startswith("flexmlfd/replayed/") for k, _, _ in expected)
    assert len(got) == len(expected)
    assert got == expected


def test_policies_fitted_from_the_logs_are_evaluated(run5, tmp_path, capsys):
    out, s, _ = run5
    demo = sorted(str(p) for p in (out / "logs").glob("*.mcap"))
    for mode in ("individual", "common"):
        assert cli(["policy", "fit", *demo, "--policy", mode, "--out", str(tmp_path / f"{mode}.joblib")]) == 0
    fit_out = capsys.readouterr().out
    points = {}
    for rid in s["demonstrations_per_robot"]:
        points[rid] = len(effective([r for _, r, _ in read_log(out / "logs" / f"{rid}.mcap").records]))
        assert f"{rid}: {points[rid]} points" in fit_out
    assert f"common: {sum(points.values())} points" in fit_out
    reports = {}
    common = [
        "evaluate",
        str(CONFIG),
        "--robots",
        "5",
        "--episodes",
        "20",
        "--seed",
        "9",
        "--max-episode-s",
        "30",
        "--json",
    ]
    assert (
        cli(
            common
            + [
                "--policy-file",
                str(tmp_path / "individual.joblib"),
                "--policy",
                "individual",
                "--out",
                str(tmp_path / "ind.json"),
            ]
        )
        == 0
    )
    reports["individual"] = json.loads(capsys.readouterr().out)
    assert cli(common + ["--from-logs", str(out / "logs"), "--policy", "common"]) == 0
    reports["common"] = json.loads(capsys.readouterr().out)
    assert json.loads((tmp_path / "ind.json").read_text()) == reports["individual"]
    for mode, r in reports.items():
        assert r["policy"] == mode and r["robots"] == 5 and r["episodes"] == 20 and len(r["per_episode"]) == 20
        done = [e["ticks"] for e in r["per_episode"] if e["completed"]]
        assert r["completed"] == len(done) and r["success_rate"] == pytest.approx(len(done) / 20)
        assert r["states"] == 5 * sum(e["ticks"] for e in r["per_episode"])
        assert all(e["ticks"] <= r["max_episode_ticks"] for e in r["per_episode"])
        assert (r["steps_to_finish"] is None) == (not done)
        if done:
            assert r["steps_to_finish"]["min"] == min(done) and r["steps_to_finish"]["max"] == max(done)
        assert 0.0 <= r["agreement_best"] <= r["agreement"] <= 1.0
    assert reports["individual"]["points"] == points
    assert reports["common"]["points"] == {"common": sum(points.values())}
