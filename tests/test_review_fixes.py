"""Bad input found by an adversarial review: each is one ParameterError/DataError naming the
parameter (the CLI prints it as one line, exit 2), never a MemoryError or a traceback."""

import pytest

import assistme_study as am
from assistme_study.control import ControlTiming
from assistme_study.errors import DataError, ParameterError


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"rate_hz": 1e9}, r"rate_hz must be in \(0, 1000\] Hz"),
    ({"latency_s": 1e9}, r"latency_s must be in \[0, 10\] s"),
])
def test_timing_beyond_any_chair_is_refused(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        ControlTiming(**kwargs)
    with pytest.raises(ParameterError, match=match):
        am.simulate_study(1, circuit="corridor", **kwargs)


def test_round_trips_without_bound_is_refused(tmp_path):
    from importlib.resources import files

    text = (files("assistme_study.sim") / "data" / "corridor.toml").read_text()
    bad = tmp_path / "big.toml"
    bad.write_text(text.replace("round_trips = 2", "round_trips = 100000000"))
    with pytest.raises(DataError, match=r"big\.toml:\d+: key 'round_trips': expected at most"):
        am.load_circuit(str(bad))


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"scheduler": "notaurl"}, "scheduler must be an address"),
    ({"scheduler": ""}, "scheduler must be an address"),
    ({"scheduler": "tcp://127.0.0.1:1", "timeout": float("nan")}, "timeout must be"),
    ({"scheduler": "tcp://127.0.0.1:1", "timeout": -1}, "timeout must be"),
    ({"seed": 1.5}, "seed must be a non-negative integer"),
    ({"seed": True}, "seed must be a non-negative integer"),
])
def test_power_options_are_validated(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        am.power("data/paper_trials_long.csv", participants=[4], studies=10, **kwargs)


def test_power_text_with_a_target_reached_only_by_its_point_estimate():
    from assistme_study.planning import format_text

    # collisions / exact at n = 12: power >= 0.8 but the interval's lower end is not
    res = am.power("data/paper_trials_long.csv", participants=[4, 8, 12], studies=200,
                   metrics="collisions", tests="exact", seed=1)
    text = format_text(res)
    assert "Smallest n reaching the target power" in text
    row = res.min_n[(res.min_n.target == 0.8)].iloc[0]
    assert f"80%: {row['text']}" in text                     # exact, <= n, not reached ...
    if row["bound"] == "exact":
        assert f"80%: {int(row['n'])}" in text


def test_report_of_one_condition_names_the_file(tmp_path):
    f = tmp_path / "one.csv"
    f.write_text("participant,condition,time_s,collisions\n1,NA,110,0\n2,NA,120,1\n")
    with pytest.raises(DataError, match=r"one\.csv: only one condition \(NA\)"):
        am.build_report([str(f)], str(tmp_path / "r"))
    assert not (tmp_path / "r").exists()


def test_alpha_inf_names_the_reason():
    with pytest.raises(ParameterError, match="alpha must be a finite number >= 0, got inf"):
        am.analyse(am.load_trials("data/paper_trials_long.csv"), alpha=float("inf"))


def test_sensitivity_with_an_empty_item_is_an_error():
    from assistme_study.cli import _floats

    with pytest.raises(ParameterError, match="--sensitivity must be comma-separated numbers"):
        _floats("5,,", "--sensitivity")
    assert _floats("0,5,10", "--sensitivity") == [0.0, 5.0, 10.0]


def test_power_from_the_simulated_pool():
    res = am.power(pool="experienced", pool_size=3, participants=[4], studies=40,
                   max_studies=40, method="monte-carlo", metrics="time", tests="chi2",
                   seed=2, pool_uncertainty="none")
    row = res.rows.iloc[0]
    assert row["studies"] == 40 and 0 <= row["power"] <= 1
    assert row["ci_low"] <= row["power"] <= row["ci_high"]


@pytest.mark.parametrize(("call", "match"), [
    (lambda: am.plot_scores(None), "plot_scores: result must be an analysis result"),
    (lambda: am.plot_cost_map(None), "plot_cost_map: costmap must be a CostMap"),
    (lambda: am.plot_policy("x"), "plot_policy: costmap must be a CostMap"),
    (lambda: am.plot_convergence(None), "maps must be a CostMap or a collection"),
    (lambda: am.simulate_study(1, pool=None), "pool must be a pool name"),
    (lambda: am.simulate_study(1, circuit=5), "circuit must be a circuit name"),
])
def test_wrong_types_are_parameter_errors(call, match):
    with pytest.raises(ParameterError, match=match):
        call()
