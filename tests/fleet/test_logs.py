"""Session logs, log reading, replay planning, policies from logs: the pure parts, on real MCAP files."""

import json

import jsonschema
import numpy as np
import pytest

from fleet.bus.keys import Keys, fleet_of
from fleet.bus.messages import ClockTick, FeatureValues, SharedFeature, StateSnapshot, encode
from fleet.logs.info import info
from fleet.logs.reader import LogError, read_mcap, select, topic_matcher
from fleet.logs.replay import remapped, schedule, target_fleet
from fleet.logs.writer import SessionWriter, publish_time_ns, session_metadata
from lci.log import DemoLog, LogRecord

K = Keys("beacon")


def write_session(path, cfg, n_ticks=30, flush_every=10):
    w = SessionWriter(path, session_metadata(cfg, [K.all()]), cfg.clock.tick_s, flush_s=1e9)
    sent = []
    w.sizes = []  # file size after each flush
    for t in range(n_ticks):
        for key, msg in (
            (K.clock(), ClockTick(tick=t, time=t * 0.5, episode=0)),
            (K.state("robot1", "private"), FeatureValues(tick=t, time=t * 0.5, values={"B1_d": 1.0})),
            (K.shared("robot1", "myBeaconID"), SharedFeature(tick=t, value=-1.0, version=t + 1)),
        ):
            w.add(key, msg.encoding(), encode(msg), 1_000_000_000 + t * 1000)
            sent.append((key, encode(msg)))
        if (t + 1) % flush_every == 0:
            w.flush()
            w.sizes.append(path.stat().st_size)
    return w, sent


def test_session_writer_channels_schemas_times_and_sequences(tmp_path, cfg):
    p = tmp_path / "s.mcap"
    w, sent = write_session(p, cfg)
    assert not w.add(K.clock(), "text/plain", b"junk", 5)  # malformed: dropped, never written
    assert not w.add(K.clock(), ClockTick.encoding(), b'{"tick": -1}', 5)
    w.close({"written": w.written})
    c = read_mcap(p)
    assert not c.truncated and c.kind == "session"
    assert [(m.topic, m.data) for m in c.messages] == sent
    assert w.dropped == 2
    by = {}
    for m in c.messages:
        by.setdefault(m.topic, []).append(m)
    assert [m.sequence for m in by[K.clock()]] == list(range(1, 31))
    assert by[K.clock()][4].publish_time == int(2.0 * 1e9)  # the message's simulated time
    assert by[K.shared("robot1", "myBeaconID")][4].publish_time == int(4 * cfg.clock.tick_s * 1e9)  # tick x tick_s
    assert by[K.clock()][0].encoding == ClockTick.encoding()
    for s in c.schemas.values():  # each schema is the model's JSON schema and validates its messages
        assert s.encoding == "jsonschema"
    schema = json.loads(next(s.data for s in c.schemas.values() if s.name == "flexmlfd.FeatureValues"))
    jsonschema.validate(json.loads(by[K.state("robot1", "private")][0].data), schema)
    md = c.metadata
    assert md["session"]["seed"] == str(cfg.fleet.seed) and "zenoh" in md["versions"] and "python" in md["versions"]
    assert json.loads(md["config"]["json"])["fleet"]["name"] == "beacon"


def test_a_cut_session_log_yields_every_complete_chunk(tmp_path, cfg):
    p = tmp_path / "s.mcap"
    w, sent = write_session(p, cfg, n_ticks=30, flush_every=10)  # three chunks of 30 messages each on disk
    w.add(K.clock(), ClockTick.encoding(), encode(ClockTick(tick=99, time=1.0, episode=0)), 2_000_000_000)
    # the writer is never closed (as when SIGKILLed): the unflushed last message is lost, nothing else
    c = read_mcap(p)
    assert c.truncated and c.chunks == 3
    assert [(m.topic, m.data) for m in c.messages] == sent
    with open(p, "r+b") as f:
        f.truncate(w.sizes[1] + 10)  # and cut at the start of the third chunk
    c = read_mcap(p)
    assert c.truncated and c.chunks == 2 and [(m.topic, m.data) for m in c.messages] == sent[:60]
    i = info(c)
    assert i["truncated"] and i["messages"] == 60 and i["bytes_read"] < i["bytes_total"]
    from fleet.logs.info import format_info

    assert "TRUNCATED" in format_info(i) and "recovered 60 messages" in format_info(i)


def test_a_recorder_whose_zenoh_teardown_hangs_still_closes_its_file(tmp_path, cfg):
    """Issue 16: a restarted recorder did not stop within 30 s of SIGTERM and its file was cut. The stop
    undeclares (bounded), writes what is queued, closes the file, then closes the session (bounded):
    an undeclare and a close that never return leave a whole file, and the recorder says so."""
    import queue
    import threading

    from fleet.logs.recorder import stop_recording

    p = tmp_path / "s.mcap"
    w, sent = write_session(p, cfg, n_ticks=10, flush_every=5)
    inbox = queue.SimpleQueue()  # what arrived before the stop and is not written yet
    late = ClockTick(tick=10, time=5.0, episode=0)
    inbox.put((K.clock(), late.encoding(), encode(late), 2_000_000_000))
    never = threading.Event()
    clean = stop_recording(w, inbox, len(sent), undeclare=never.wait, close=never.wait, timeout=0.05)
    assert clean is False  # main then exits without waiting for Zenoh
    c = read_mcap(p)
    assert not c.truncated and [(m.topic, m.data) for m in c.messages] == sent + [(K.clock(), encode(late))]
    assert c.metadata["recorder"]["received"] == str(len(sent) + 1)
    # a teardown that returns: clean; a backlog past the drain time is counted, not written
    w2, sent2 = write_session(tmp_path / "t.mcap", cfg, n_ticks=2)
    inbox.put((K.clock(), late.encoding(), encode(late), 2_000_000_000))
    assert stop_recording(w2, inbox, 6, undeclare=lambda: None, close=lambda: None, drain_s=0) is True
    c = read_mcap(tmp_path / "t.mcap")
    assert not c.truncated and len(c.messages) == len(sent2) and c.metadata["recorder"]["not_written_at_stop"] == "1"


def test_bad_files_are_named(tmp_path):
    txt = tmp_path / "x.mcap"
    txt.write_text("hello")
    with pytest.raises(LogError, match=r"x.mcap: not an MCAP file"):
        read_mcap(txt)
    with pytest.raises(LogError, match="no such file"):
        read_mcap(tmp_path / "missing.mcap")


def test_topic_selection_by_glob_and_key_expression(tmp_path, cfg):
    p = tmp_path / "s.mcap"
    w, _ = write_session(p, cfg)
    w.close()
    c = read_mcap(p)
    topics = sorted({m.topic for m in c.messages})
    assert len(select(c, ["flexmlfd/beacon/robot/*/state/**"])) == 60  # key expression
    assert len(select(c, ["*/private"])) == 30  # glob
    assert len(select(c, [K.clock()], start=0, end=0)) == 1
    assert len(select(c, [K.clock()], start=5, end=10, clock="publish")) == 11  # simulated 5..10 s
    with pytest.raises(LogError, match=r"--topics 'robot/\*\*'.*matches no channel"):
        topic_matcher(["robot/**"], topics, "s.mcap")
    with pytest.raises(LogError, match="--end"):
        select(c, None, start=5, end=1)


def test_replay_plan_remaps_keeps_order_and_scales_time(tmp_path, cfg):
    p = tmp_path / "s.mcap"
    w, _ = write_session(p, cfg, n_ticks=3)
    w.close()
    msgs = read_mcap(p).messages
    plan = remapped(msgs, target_fleet("flexmlfd/replay"))
    assert [k for k, _ in plan][0] == Keys("replay").clock()
    assert [m for _, m in plan] == msgs
    assert schedule(msgs, 0) == [0.0] * len(msgs)
    due = schedule(msgs, 2.0)
    assert due == sorted(due) and due[-1] == pytest.approx((msgs[-1].log_time - msgs[0].log_time) / 2e9)
    with pytest.raises(LogError, match="--remap 'a/b'"):
        target_fleet("a/b")
    with pytest.raises(LogError, match="--rate"):
        schedule(msgs, -1)
    assert fleet_of(K.pose("r1")) == "beacon" and K.rebase(K.pose("r1"), Keys("x")) == Keys("x").pose("r1")


def test_a_summary_needs_clock_and_events(tmp_path, cfg):
    from fleet.logs.reader import session_summary

    w, _ = write_session(tmp_path / "s.mcap", cfg)
    w.close()
    with pytest.raises(LogError, match="no clock ticks or no LCI events"):
        session_summary(read_mcap(tmp_path / "s.mcap"))


def test_publish_time_falls_back_to_receipt():
    from fleet.bus.messages import Undo

    assert publish_time_ns(Undo(), 0.5, 123) == 123


# ---------------------------------------------------------------- demonstration logs -> policies
def demo_logs(tmp_path, cfg, robots=("robot1", "robot2"), n=40, seed=0):
    """Logs as an LCI writes them, labelled by a simple rule, with one undone demonstration each."""
    rng = np.random.default_rng(seed)
    meta = {"flexmlfd": {"version": "t", "robot": "", "policy": ""}, "config": {"json": cfg.model_dump_json()}}
    lows = np.array([f.min for f in cfg.features])
    highs = np.array([f.max for f in cfg.features])
    paths = []
    for rid in robots:
        topics = {k: getattr(K, k)(rid) for k in ("demonstration", "correction", "undo")}
        log = DemoLog(tmp_path / f"{rid}.mcap", topics, {**meta, "flexmlfd": {"robot": rid, "policy": rid}})
        for s in range(1, n + 1):
            x = lows + rng.random(len(lows)) * (highs - lows)
            action = "Left" if x[1] > 0 else "Right"
            log.append(
                LogRecord(
                    seq=s,
                    kind="demonstration" if s % 5 else "correction",
                    robot=rid,
                    policy=rid,
                    tick=s,
                    time=s * 0.5,
                    episode=s // 10,
                    action=action,
                    state=StateSnapshot(vector=list(map(float, x))),
                ),
                s,
            )
        log.append(
            LogRecord(
                seq=n + 1,
                kind="demonstration",
                robot=rid,
                policy=rid,
                tick=n + 1,
                time=0.5 * n,
                episode=4,
                action="Stop",
                state=StateSnapshot(vector=list(map(float, lows))),
            ),
            n + 1,
        )
        log.append(
            LogRecord(seq=n + 2, kind="undo", robot=rid, policy=rid, tick=n + 2, time=0.5 * n, episode=4, undoes=n + 1),
            n + 2,
        )
        log.close()
        paths.append(tmp_path / f"{rid}.mcap")
    return paths


def test_info_of_a_demonstration_log(tmp_path, cfg):
    p = demo_logs(tmp_path, cfg, robots=("robot1",))[0]
    i = info(read_mcap(p))
    assert i["type"] == "demonstrations" and not i["truncated"] and i["robots"] == ["robot1"]
    assert i["per_robot"]["robot1"] == {"demonstrations": 33, "corrections": 8, "undos": 1}


def test_fit_individual_and_common_leave_undone_out(tmp_path, cfg):
    from fleet.inproc.offline import fit_from_logs, load, save

    demo_logs(tmp_path, cfg)
    ind = fit_from_logs([str(tmp_path)], "individual")
    assert sorted(ind.models) == ["robot1", "robot2"]
    assert ind.counts["robot1"] == {
        "points": 40,
        "demonstrations": 32,
        "corrections": 8,
        "undone": 1,
        "robots": ["robot1"],
    }
    com = fit_from_logs(
        [str(tmp_path / "robot1.mcap"), str(tmp_path / "robot2.mcap")],
        "common",
        "sklearn.neighbors.KNeighborsClassifier",
        {"n_neighbors": 3},
    )
    assert list(com.models) == ["common"] and com.counts["common"]["points"] == 80
    assert "Stop" not in set(com.models["common"].estimator.classes_)  # the undone demonstration is out
    early = fit_from_logs(
        [str(tmp_path)], "common", "sklearn.neighbors.KNeighborsClassifier", {"n_neighbors": 3}, first=10
    )
    assert early.counts["common"]["points"] == 20
    save(com, tmp_path / "p.joblib")
    back = load(tmp_path / "p.joblib")
    x = com.params.normalise([[0.0] * len(cfg.features)])
    assert back.models["common"].query(x) == com.models["common"].query(x)


def test_fit_refuses_what_is_not_a_demonstration_log(tmp_path, cfg):
    from fleet.inproc.offline import fit_from_logs, load

    w, _ = write_session(tmp_path / "s.mcap", cfg)
    w.close()
    with pytest.raises(LogError, match=r"s.mcap: is a session log, not an LCI demonstration log"):
        fit_from_logs([str(tmp_path / "s.mcap")], "common")
    (tmp_path / "n.mcap").write_bytes(b"nope")
    with pytest.raises(LogError, match="n.mcap: not an MCAP file"):
        fit_from_logs([str(tmp_path / "n.mcap")], "common")
    demo_logs(tmp_path / "d", cfg) if (tmp_path / "d").mkdir() is None else None
    with pytest.raises(LogError, match="--classifier 'sklearn.nope.X'"):
        fit_from_logs([str(tmp_path / "d")], "common", "sklearn.nope.X")
    with pytest.raises(LogError, match="not a policy file"):
        load(tmp_path / "n.mcap")


def test_evaluate_reports_consistent_figures(tmp_path, cfg):
    from fleet.config import load_config
    from fleet.inproc.offline import evaluate, fit_from_logs
    from tests.conftest import CONFIG

    demo_logs(tmp_path, cfg)
    b = fit_from_logs([str(tmp_path)], "individual")
    small = load_config(CONFIG, {"robots.count": 2, "clock.max_episode_s": 5.0})
    r = evaluate(small, b, episodes=2, seed=3)
    assert r["episodes"] == 2 and len(r["per_episode"]) == 2
    assert r["completed"] == sum(e["completed"] for e in r["per_episode"])
    assert r["states"] == 2 * sum(e["ticks"] for e in r["per_episode"])
    assert 0.0 <= r["agreement_best"] <= r["agreement"] <= 1.0
    assert r == evaluate(small, b, episodes=2, seed=3)  # deterministic for a seed
    with pytest.raises(LogError, match="robot 'robot3' has no individual policy"):
        evaluate(load_config(CONFIG, {"robots.count": 3, "clock.max_episode_s": 5.0}), b, 1, 3)


# ---------------------------------------------------------------- timing, metadata, replay pacing (issue 18)
def test_a_demonstration_log_has_wall_log_time_simulated_publish_time_and_metadata(tmp_path, cfg):
    import time

    from fleet.inproc.offline import fit_from_logs
    from fleet.logs.info import format_info
    from lci.log import log_metadata, read_log

    rid = "robot1"
    topics = {k: getattr(K, k)(rid) for k in ("demonstration", "correction", "undo")}
    log = DemoLog(tmp_path / "robot1.mcap", topics, log_metadata(cfg, rid, rid))
    before = time.time_ns()
    for s in range(1, 6):
        log.append(
            LogRecord(
                seq=s,
                kind="demonstration",
                robot=rid,
                policy=rid,
                tick=s,
                time=s * 0.5,
                episode=0,
                action="Left" if s % 2 else "Right",
                state=StateSnapshot(vector=[float(s)] * len(cfg.features)),
            ),
            time.time_ns(),
        )
    log.close()
    c = read_mcap(tmp_path / "robot1.mcap")
    assert all(m.log_time >= before for m in c.messages)  # a viewer shows today's date, not 1970
    assert [m.publish_time for m in c.messages] == [int(s * 0.5 * 1e9) for s in range(1, 6)]
    md = c.metadata
    assert md["flexmlfd"]["robot"] == rid and md["flexmlfd"]["seed"] == str(cfg.fleet.seed)
    assert len(md["config"]["sha256"]) == 64 and json.loads(md["config"]["json"])["fleet"]["name"] == "beacon"
    assert json.loads(md["features"]["order"]) == cfg.feature_names and "mcap" in md["versions"]
    assert set(json.loads(md["features"]["kinds"])) == set(cfg.feature_names)
    i = info(c)
    assert i["type"] == "demonstrations" and i["sim_duration_s"] == pytest.approx(2.0)
    assert "2.00 s simulated" in format_info(i)
    assert len(read_log(tmp_path / "robot1.mcap").records) == 5
    assert len(select(c, None, start=1.0, end=2.0, clock="sim")) == 3  # simulated 1.5, 2.0, 2.5 s
    assert fit_from_logs([str(tmp_path)], "individual").counts[rid]["points"] == 5


def test_replay_paces_by_wall_or_simulated_time(tmp_path, cfg):
    from fleet.logs.reader import LogMessage
    from fleet.logs.replay import unheard

    # receipt 0, 0.1, 0.2 s; simulated 0, 1, 2 s (a slow lockstep run replayed at its simulated pace)
    msgs = [LogMessage("k", "s", "e", 10**18 + i * 10**8, i * 10**9, i + 1, b"{}") for i in range(3)]
    assert schedule(msgs, 1.0) == pytest.approx([0.0, 0.1, 0.2])
    assert schedule(msgs, 1.0, "sim") == pytest.approx([0.0, 1.0, 2.0])
    assert schedule(msgs, 2.0, "sim") == pytest.approx([0.0, 0.5, 1.0])
    back = [msgs[0], LogMessage("k", "s", "e", 10**18 + 2, 5 * 10**8, 2, b"{}"), msgs[1]]
    assert schedule(back, 1.0, "sim") == pytest.approx([0.0, 0.5, 1.0])  # file order kept
    with pytest.raises(LogError, match="--clock 'tai'"):
        schedule(msgs, 1.0, "tai")
    assert unheard({"a": True}) is None
    assert "any of the 2 keys" in unheard({"a": False, "b": False})
    assert "1 of 2 keys, e.g. b" in unheard({"a": True, "b": False})


def test_replay_takes_ros2_bag_play_s_short_options():
    import argparse

    from fleet.cli import log as cli_log

    p = argparse.ArgumentParser()
    cli_log.register(p.add_subparsers(dest="cmd"))
    a = p.parse_args(["log", "replay", "x.mcap", "-r", "2", "-l", "--clock", "sim"])
    assert (a.rate, a.loop, a.clock) == (2.0, True, "sim")
    assert p.parse_args(["log", "replay", "x.mcap"]).clock == "wall"
    assert p.parse_args(["log", "cat", "x.mcap", "--clock", "sim"]).clock == "sim"
