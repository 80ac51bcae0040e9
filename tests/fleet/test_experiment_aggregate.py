"""The experiments' pure parts on hand-made data whose answers are known."""

import json

import pytest

from fleet.config import SHIPPED
from fleet.experiments import aggregate as A
from fleet.experiments import runner


def test_linear_fit_exact_line():
    f = A.linear_fit([1, 3, 5, 7], [3, 7, 11, 15])  # y = 2x + 1
    assert f["slope"] == pytest.approx(2.0) and f["intercept"] == pytest.approx(1.0)
    assert f["r2"] == pytest.approx(1.0) and f["n"] == 4


def test_linear_fit_r2_by_hand():
    # x = 0, 1, 2; y = 0, 2, 1: slope 0.5, intercept 0.5; residuals -0.5, 1, -0.5 -> SS_res 1.5; SS_tot 2
    f = A.linear_fit([0, 1, 2], [0, 2, 1])
    assert f["slope"] == pytest.approx(0.5) and f["intercept"] == pytest.approx(0.5)
    assert f["r2"] == pytest.approx(1 - 1.5 / 2)


def test_linear_fit_degenerate_cases():
    assert A.linear_fit([1, 2, 3], [5, 5, 5])["r2"] is None  # nothing to explain
    assert A.linear_fit([4, 4], [1, 2])["slope"] is None  # one x only
    assert A.linear_fit([], [])["n"] == 0


def test_mean_spread():
    m = A.mean_spread([1, 2, 3])
    assert (m["mean"], m["std"], m["min"], m["max"], m["n"]) == (2.0, 1.0, 1.0, 3.0, 3)
    assert A.mean_spread([4.0])["std"] == 0.0
    assert A.mean_spread([])["mean"] is None
    assert A.mean_spread([2, None, 4])["mean"] == 3.0


def summ(robots, seed, train, demos, policy="common", learned=True, k=None, selection="fifo"):
    per = {f"robot{i + 1}": demos // robots for i in range(robots)}
    return {
        "robots": robots,
        "seed": seed,
        "policy": policy,
        "learned": learned,
        "episodes": 10,
        "episodes_completed": 9,
        "training_time_s": train,
        "demonstrations_total": demos,
        "demonstrations_per_robot": per,
        "corrections_total": 2,
        "longest_request_period_s": 4.0 * robots,
        "mean_wait_s": 2.0 + robots,
        "waiting_fraction": {r: 0.25 for r in per},
        "time_with_k_requests_s": k or {"0": 60.0, "1": 30.0, "2": 10.0},
        "teacher_time_s": 120.0,
        "variant": {"policy": policy, "features": "nr", "selection": selection, "stagger": 0.0, "teacher": "oracle"},
    }


def test_aggregate_groups_by_variant_and_robots_with_mean_spread_and_fit():
    runs = [
        summ(1, 1, 100, 30),
        summ(1, 2, 140, 30),
        summ(3, 1, 300, 90),
        summ(3, 2, 340, 90),
        summ(3, 1, 999, 9, selection="random"),
    ]
    agg = A.aggregate(runs)
    assert set(agg) == {"common-nr-fifo", "common-nr-random"}
    rows = agg["common-nr-fifo"]["by_robots"]
    assert rows["1"]["training_time_s"]["mean"] == 120 and rows["3"]["training_time_s"]["mean"] == 320
    assert rows["3"]["training_time_s"]["std"] == pytest.approx(28.2842712)
    assert rows["3"]["demonstrations_per_robot"]["mean"] == 30
    assert rows["1"]["time_with_several_requests_s"]["mean"] == 10.0
    assert rows["1"]["time_with_k_requests_share"] == {"0": 0.6, "1": 0.3, "2": 0.1}
    assert rows["1"]["return_on_human_effort"]["mean"] == pytest.approx(9 / 2)  # 9 episodes in 2 teacher-minutes
    f = agg["common-nr-fifo"]["training_time_fit"]
    assert f["slope"] == pytest.approx(100.0) and f["intercept"] == pytest.approx(20.0) and f["n"] == 4
    ys, pred = [100, 140, 300, 340], [120, 120, 320, 320]
    my = sum(ys) / 4
    r2 = 1 - sum((y - p) ** 2 for y, p in zip(ys, pred)) / sum((y - my) ** 2 for y in ys)
    assert f["r2"] == pytest.approx(r2)


def test_teacher_time_falls_back_to_counts_times_response_time():
    s = summ(1, 1, 10, 30)
    del s["teacher_time_s"]
    assert A.teacher_time_s(s) == 30 * 2.0 + 2 * 2.0


def test_mean_series_on_a_grid():
    a = [[10, 0.0], [20, 1.0], [30, 1.0]]
    b = [[10, 0.5], [20, 0.5]]
    assert A.mean_series([a, b], 10) == [[10, 0.25], [20, 0.75], [30, 1.0]]


def test_papers_numbers_and_compare():
    assert A.paper_value("individual", 7, "training_time_s") == 95 * 60
    assert A.paper_value("common", 3, "training_time_s") is None
    agg = A.aggregate([summ(7, 1, 1000, 700, "individual"), summ(7, 1, 400, 210, "common")])
    c = A.compare(agg, "individual-nr-fifo", "common-nr-fifo", 7, ["demonstrations_total"])
    assert c["demonstrations_total"]["ratio"] == pytest.approx(0.3)


def test_resume_skips_finished_runs_and_restarts_unfinished_ones(tmp_path):
    specs = runner.plan([1, 3], 2, ["common"], ["fifo"], [0.0], ["nr"])
    assert [s.name for s in specs] == [
        "common-nr-fifo-n01-seed1",
        "common-nr-fifo-n01-seed2",
        "common-nr-fifo-n03-seed1",
        "common-nr-fifo-n03-seed2",
    ]
    runs = tmp_path / "runs"
    done = runs / specs[0].name
    done.mkdir(parents=True)
    (done / "summary.json").write_text(json.dumps(summ(1, 1, 100, 30)))
    half = runs / specs[2].name
    (half / "logs").mkdir(parents=True)
    (half / "logs" / "robot1.mcap").write_bytes(b"partial")
    fin, todo = runner.split(specs, runs)
    assert fin == [specs[0]] and todo == [specs[1], specs[2], specs[3]]
    with pytest.raises(ValueError):
        runner.prepare(specs[0], runs)  # a finished run is never run again
    d = runner.prepare(specs[2], runs)
    assert not (d / "logs").exists() and runner.RunSpec.from_json((d / "spec.json").read_text()) == specs[2]
    loaded = runner.load(specs, runs)
    assert [s["run"] for s in loaded] == [specs[0].name] and loaded[0]["variant"]["policy"] == "common"


def test_run_overrides_and_capacity_bool_features():
    papers = str(SHIPPED / "beacon_homing_papers.toml")  # b_nr counts
    s = runner.RunSpec(
        robots=5,
        seed=2,
        policy="common",
        selection="settle_most",
        stagger=30.0,
        features="capacity-bool",
        config=papers,
    )
    o = s.overrides()
    assert o["robots.count"] == 5 and o["policy.mode"] == "common" and o["robots.stagger_s"] == 30.0
    names = [f["name"] for f in o["features"]]
    assert "B1_full" in names and not any(n.endswith("_nr") for n in names)
    assert s.name == "common-capacity-bool-settle_most-stagger30-n05-seed2"
    big = runner.RunSpec(robots=12, seed=1, config=papers, features="nr").overrides()  # b_nr widened to N-1
    assert {f["max"] for f in big["features"] if f["name"].endswith("_nr")} == {11.0}
    assert "features" not in runner.RunSpec(robots=7, seed=1, config=papers, features="nr").overrides()  # fits 7
    # the shipped config has 'beacon full'; nr puts the counts in its place, in the same order
    assert runner.config_features(str(runner.DEFAULT_CONFIG)) == "capacity-bool"
    assert runner.config_features(papers) == "nr"
    assert "features" not in runner.RunSpec(robots=7, seed=1, features="capacity-bool").overrides()
    nr = [f["name"] for f in runner.RunSpec(robots=7, seed=1, features="nr").overrides()["features"]]
    assert nr[-3:] == ["B1_nr", "B2_nr", "B3_nr"] and not any(n.endswith("_full") for n in nr)


def test_the_named_seed_sets_are_defined_once_and_parsed_as_the_protocol_says():
    from fleet.experiments import seeds as S

    assert S.TUNE == tuple(range(1, 11)) and S.HELDOUT == tuple(range(101, 111))
    assert S.parse("tune") == list(S.TUNE) and S.parse("heldout") == list(S.HELDOUT)
    assert S.parse("both:2") == [1, 2, 101, 102] and S.parse("heldout:3") == [101, 102, 103]
    assert S.parse("1,101") == [1, 101] and S.parse("3") == [1, 2, 3] and S.parse("2", first=5) == [5, 6]
    assert S.parse("5", bare_is_count=False) == [5]  # teacher_burden.py: a bare number is that seed
    for bad in ("tune:x", "tune:0", "1,1", "many", "0"):
        with pytest.raises(ValueError):
            S.parse(bad)
    assert [S.set_of(s) for s in (1, 10, 11, 101, 110)] == ["tune", "tune", "other", "heldout", "heldout"]
    assert S.split([101, 1, 50, 2]) == {"tune": [1, 2], "heldout": [101], "other": [50]}


def test_tuning_and_held_out_seeds_are_reported_side_by_side_and_never_pooled():
    from fleet.experiments import report as R

    specs = runner.plan([3], [1, 2, 101], ["common"], ["fifo"], [0.0], ["nr"])
    assert [s.variant["seeds"] for s in specs] == ["tune", "tune", "heldout"]
    runs = []
    for spec, demos in zip(specs, (30, 50, 90)):
        s = summ(3, spec.seed, 300, demos)
        s["variant"] = spec.variant
        s["evaluation"] = {"success_rate": 1.0 if spec.seed < 100 else 0.9, "agreement": 0.99}
        runs.append(s)
    agg = A.aggregate(runs)
    assert set(agg) == {"common-nr-fifo@tune", "common-nr-fifo@heldout"}  # two groups, no mean over both
    assert agg["common-nr-fifo@tune"]["by_robots"]["3"]["demonstrations_total"]["mean"] == 40
    assert agg["common-nr-fifo@heldout"]["by_robots"]["3"]["demonstrations_total"]["mean"] == 90
    table = R.seed_sets_table(agg)
    assert table[2].startswith("| common-nr-fifo | 3 | tune | 1,2 | 2/2 | 40 ± 14 |")
    assert table[3].startswith("| common-nr-fifo | 3 | heldout | 101 | 1/1 | 90 |") and "90 % / 90 %" in table[3]
    assert len(table) == 4
