"""Tests of the chair-like closed loop, the boundary feet, the speed tolerance, the default
rule, the sweeps and the ``controller`` command (issue 12)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from clirun import run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from assistme_study.control import (
    ASC,
    NA,
    RB,
    ControlTiming,
    LimiterParams,
    MapPair,
    PlantParams,
    PowerBoundary,
    RangeSensor,
    SpeedSensor,
    asc_boundary,
    chair_plant,
    choose_default,
    evaluate_on_chair,
    quantise,
    simulate_chair,
    simulate_episodes,
    write_controller,
)
from assistme_study.control.regions import _toy_pair
from assistme_study.errors import ParameterError
from assistme_study.solver.params import WheelchairParams

V_TOP = 0.536448  # spec §1: 1.2 mph


@pytest.fixture(scope="module")
def naughty_maps():
    return MapPair.from_solver("naughty")


@pytest.fixture(scope="module")
def plant():
    return PlantParams.from_solver()


def _demands(n, k, seed=0, values=(0.15, 0.30), p=(0.2, 0.8)):
    return np.random.default_rng(seed).choice(values, size=(n, k), p=p)


# ---------------------------------------------------------------- the loop


def test_chair_loop_at_model_step_is_the_mdp_loop(plant):
    # hold 1, no latency, true state: the same states as the spec-equation loop
    d = _demands(60, 120, values=(-0.3, 0.0, 0.15, 0.3, 0.45), p=(0.1, 0.2, 0.3, 0.2, 0.2))
    ctrl = ASC(PowerBoundary(0.85, 2.0, V_TOP))
    hit, _, stopped, t_stop = simulate_episodes(ctrl, d, plant, v_tol=0.02)
    ep = simulate_chair(ctrl, d, plant, stop_tol=0.02)
    assert np.array_equal(ep.impact_speed > 0.02, hit)
    assert np.array_equal(np.isfinite(ep.time_to_stop), stopped)
    np.testing.assert_array_equal(ep.time_to_stop[stopped], t_stop[stopped])


def test_latency_delays_the_trajectory_by_whole_periods(plant):
    # constant demand, no limiter: L periods of latency = the same run started L periods late
    d = np.full((1, 40), 0.3)
    a = simulate_chair(NA(), d, plant, latency_steps=0)
    b = simulate_chair(NA(), d, plant, latency_steps=2)
    assert b.time_to_contact[0] == pytest.approx(a.time_to_contact[0] + 2 * plant.dt)


def test_held_demand_repeats_each_draw(plant):
    d = np.array([[0.3, 0.0, 0.3]])
    a = simulate_chair(NA(), np.repeat(d, 4, axis=1), plant)
    b = simulate_chair(NA(), d, plant, hold_steps=4)
    assert a.time_to_contact[0] == b.time_to_contact[0] or (
        np.isnan(a.time_to_contact[0]) and np.isnan(b.time_to_contact[0]))
    np.testing.assert_array_equal(a.impact_speed, b.impact_speed)
    np.testing.assert_array_equal(a.reduced_distance, b.reduced_distance)


def test_chair_plant_rederives_sigmas_for_the_control_period():
    p = chair_plant(timing=ControlTiming(rate_hz=10.0))
    ref = WheelchairParams(dt=0.1)  # the solver's own derivation at dt = 0.1 s
    assert (p.sigma1, p.sigma2, p.dt) == (ref.sigma1, ref.sigma2, 0.1)
    base = PlantParams.from_solver()
    assert (p.x_lo, p.x_hi, p.v_lo, p.v_hi) == (base.x_lo, base.x_hi, base.v_lo, base.v_hi)


def test_hit_rates_fall_with_the_threshold_and_na_always_hits():
    df = evaluate_on_chair({"NA": NA(), "RB": RB()}, ["expert", "blind"], n_episodes=40,
                           horizon_s=30.0)
    for _, r in df.iterrows():
        assert r["hit_rate_0.02"] >= r["hit_rate_0.05"] >= r["hit_rate_0.1"]
        assert r["impact_median_mps"] <= r["impact_p90_mps"] <= r["impact_max_mps"]
    na = df[(df.controller == "NA") & (df.driver == "expert")].iloc[0]
    assert na["hit_rate_0.1"] == 1.0  # a forward-only driver without assistance
    assert na["mean_reduced_distance_m"] == 0.0
    assert na["mean_reduced_share"] == 0.0


def test_evaluation_is_seeded_and_common_random_numbers():
    kw = {"n_episodes": 30, "horizon_s": 20.0, "seed": 4}
    a = evaluate_on_chair({"RB": RB()}, ["naughty"], **kw)
    b = evaluate_on_chair({"RB": RB(), "NA": NA()}, ["naughty"], **kw)
    pd.testing.assert_frame_equal(a, b[b.controller == "RB"].reset_index(drop=True))


def test_creep_fallback_acts_while_the_obstacle_is_out_of_range(plant):
    # the track starts 2.93 m from the obstacle, beyond the sensors' 2.838 m
    p = chair_plant()
    ep = simulate_chair(RB(), np.full((5, 4), 0.3), p, hold_steps=5,
                        range_sensor=RangeSensor.ideal(), rng=np.random.default_rng(0))
    assert np.all(ep.first_reduction > RangeSensor().r_max)
    assert np.all(ep.reduced_distance > 0)


@pytest.mark.parametrize(("kw", "match"), [
    ({"n_episodes": 0}, "n_episodes"),
    ({"timing": ControlTiming(rate_hz=3.0)}, "divide"),
    ({"horizon_s": 0.1}, "horizon_s"),
])
def test_evaluation_rejects_impossible_settings(kw, match):
    with pytest.raises(ParameterError, match=match):
        evaluate_on_chair({"NA": NA()}, ["expert"], **{"n_episodes": 5, **kw})


# ---------------------------------------------------------------- speed tolerance (exact law)


@settings(max_examples=200, deadline=None)
@given(s=st.floats(0.0, 0.8), v=st.floats(0.0, 0.5), res=st.sampled_from([0.001, 0.0025, 0.01]))
def test_property_quantised_speed_with_half_step_tolerance_never_hides_a_speed_above(s, v, res):
    b = PowerBoundary(0.85, 2.0, V_TOP)
    vb = float(b.speed(s))
    ctrl = ASC(b, LimiterParams(blend=0.0, speed_tol=res / 2))
    v_meas = float(quantise(v, res))
    v_r, _ = ctrl.command_many(s, v_meas, 0.45, 0.0)
    if v > vb and 0.45 > vb:
        assert float(v_r) == pytest.approx(vb)


def test_quantised_speed_without_tolerance_hides_the_resting_chair():
    # the artefact: at rest 2 cm from the wall, the true speed 0.4 mm/s is above the
    # boundary (~0.3 mm/s) but the 1 mm/s reading rounds it to 0 and the full demand passes
    b = PowerBoundary(0.85, 2.0, V_TOP)
    s = 0.02
    v_true = 1.3 * float(b.speed(s))
    v_meas = float(quantise(v_true, 0.001))
    plain = ASC(b, LimiterParams(blend=0.0)).command_many(s, v_meas, 0.3, 0.0)[0]
    tol = ASC(b, LimiterParams(blend=0.0, speed_tol=0.0005)).command_many(s, v_meas, 0.3, 0.0)[0]
    assert float(plain) == 0.3
    assert float(tol) == pytest.approx(float(b.speed(s)))


def test_exact_law_loop_with_quantised_speed_needs_the_tolerance(naughty_maps):
    # closed loop at the model step, speed rounded to 1 mm/s: without a tolerance the chair
    # that rests a few cm short of the wall gets the full demand and hits
    b = asc_boundary(naughty_maps, variant="paper", foot="linear")
    ctrls = {"plain": ASC(b, LimiterParams(blend=0.0)),
             "tol": ASC(b, LimiterParams(blend=0.0, speed_tol=0.0005))}
    df = evaluate_on_chair(ctrls, ["naughty"], timing=ControlTiming(2.0, 0.0),
                           speed_sensor=SpeedSensor(noise_sd=0.0, resolution=0.001),
                           range_sensor=None, n_episodes=60, horizon_s=40.0)
    r = df.set_index("controller")["hit_rate_0.02"]
    assert r["plain"] > 0.5
    assert r["tol"] == 0.0


def test_speed_sensor_tolerance_is_half_a_step_plus_two_sd():
    s = SpeedSensor(noise_sd=0.004, resolution=0.003)
    assert s.tolerance == pytest.approx(0.0015 + 0.008)


def test_speed_tol_round_trips_through_json(tmp_path):
    from assistme_study.control import load_controller, save_controller

    c = ASC(PowerBoundary(0.85, 2.0, V_TOP), LimiterParams(blend=0.0, speed_tol=0.011))
    assert load_controller(save_controller(c, tmp_path / "c.json")).params.speed_tol == 0.011


# ---------------------------------------------------------------- boundary feet and tau


def test_quadratic_foot_is_placed_by_tau_and_stays_under_the_map_edge(naughty_maps):
    lo, hi = asc_boundary(naughty_maps, variant="paper").threshold_range
    taus = np.linspace(lo, hi, 4)
    bs = [asc_boundary(naughty_maps, variant="paper", threshold=t, foot="quadratic") for t in taus]
    depths = [b.delta_s for b in bs]
    assert all(np.diff(depths) > 0)  # a larger tau starts assistance earlier
    s = np.linspace(0.0, 3.0, 600)
    for b in bs:
        vb = b.speed(s)
        assert np.all(vb <= b.edge_table.speed(s) + 1e-12)  # never enters a safety area
        # a chord of the convex quadratic on the 200-segment table lies above it by at most
        # h^2/8 * f'' = v_top / (4 * 200^2)
        chord = V_TOP / (4 * 200**2)
        assert np.all(vb <= V_TOP * (np.minimum(s, b.delta_s) / b.delta_s) ** 2 + chord)
        assert np.all(np.diff(vb) >= -1e-12)
        assert b.x_A == pytest.approx(b.x_C - b.delta_s)


def test_linear_foot_is_the_minimum_of_edge_and_critical_line(naughty_maps):
    b = asc_boundary(naughty_maps, variant="paper", foot="linear")
    p = naughty_maps.plant
    kappa = (1 - p.sigma1) ** 2 / (4 * p.sigma2 * p.dt)
    s = np.linspace(0.0, b.delta_s, 400)
    np.testing.assert_allclose(b.speed(s), np.minimum(b.edge_table.speed(s), kappa * s),
                               atol=1e-9)


def test_braking_foot_is_the_zero_command_stopping_line(naughty_maps):
    p = naughty_maps.plant
    b = asc_boundary(naughty_maps, variant="paper", foot="braking")
    # independent: distance of the sampled loop under a zero command from speed v
    v0 = 0.2
    dist = sum(v0 * p.sigma1**k * p.dt for k in range(400))
    assert b.cap_slope == pytest.approx(v0 / dist, rel=1e-9)


def test_threshold_range_is_where_tau_places_a(naughty_maps):
    lo, hi = asc_boundary(naughty_maps, variant="paper").threshold_range
    inside = asc_boundary(naughty_maps, variant="paper", threshold=0.5 * (lo + hi))
    assert inside.x_A == inside.x_A_level < inside.x_F
    below = asc_boundary(naughty_maps, variant="paper", threshold=lo - 0.5)
    assert below.x_A == below.x_F and below.notes
    above = asc_boundary(naughty_maps, variant="paper", threshold=hi + 0.5)
    assert above.x_A == naughty_maps.x[0]


def test_unknown_foot_is_an_error(naughty_maps):
    with pytest.raises(ParameterError, match="foot"):
        asc_boundary(naughty_maps, variant="paper", foot="cubic")


# ---------------------------------------------------------------- the default rule


def test_choose_default_takes_safety_first_then_cost():
    summary = pd.DataFrame([
        {"controller": "fast but unsafe", "safety": 0.5, "safety_se": 0.02,
         "usability_cost_m": 0.1},
        {"controller": "safe, costly", "safety": 0.0, "safety_se": 0.0,
         "usability_cost_m": 0.9},
        {"controller": "safe, cheap", "safety": 0.01, "safety_se": 0.01,
         "usability_cost_m": 0.5},
    ])
    pick = choose_default(summary)
    assert pick["winner"] == "safe, cheap"  # within 2 SE of the best, and cheaper
    assert "fast but unsafe" not in pick["as_safe"]
    assert choose_default(summary, ["fast but unsafe"])["winner"] == "fast but unsafe"


# ---------------------------------------------------------------- solver sweep (drivers' order)


def test_demand_mix_sweep_matches_the_named_drivers():
    from assistme_study.solver import solve
    from assistme_study.solver.sweeps import demand_mix_sweep

    df = demand_mix_sweep((0.5, 0.8, 1.0)).set_index("p_high")
    # the expert is uniform on {0.15, 0.30} and the naughty child 0.2 / 0.8 (spec §4)
    assert df.loc[0.5, "mean_J_s"] == pytest.approx(solve("expert", penalty=False).mean_J)
    assert df.loc[0.8, "mean_J_s"] == pytest.approx(solve("naughty", penalty=False).mean_J)
    assert not df.loc[1.0, "proper"]  # a deterministic 0.30 m/s driver never stops
    assert df.loc[0.5, "mean_J_s"] < df.loc[0.8, "mean_J_s"]


def test_snap_mechanism_fixed_point():
    from assistme_study.solver.sweeps import snap_mechanism

    m = snap_mechanism()
    p = WheelchairParams()
    assert m["dv_is_fixed_point_at_zero_request"] == (p.sigma1 > 0.5)
    assert m["smallest_request"][0.3] == pytest.approx(0.0)
    assert m["next_index_from_dv"][0.3] == 1


# ---------------------------------------------------------------- controller command


def _cli(*args, cwd=None):
    return run_cli(*args, cwd=cwd)


def test_controller_outputs_are_byte_identical_for_the_same_inputs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        r = _cli("controller", "--driver", "naughty", "--evaluate", "8", "--out", str(d))
        assert r.returncode == 0, r.stderr
    files = sorted(p.name for p in a.iterdir())
    assert files == sorted(p.name for p in b.iterdir())
    assert {"boundary.csv", "asc_boundary.h", "controller.json", "evaluation.csv"} <= set(files)
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.parametrize(("args", "match"), [
    (["--variant", "paper", "--threshold", "3"], r"threshold must be in \[6.0\d*, 11.0\d*\] s"),
    (["--threshold", "1"], r"threshold must be in \[2.5\d*, 7.4\d*\] s"),
    (["--threshold", "20"], r"threshold must be in \["),
    (["--beta", "1"], "beta must be"),
    (["--refine", "0"], "refine"),
    (["--evaluate", "-1"], "--evaluate"),
])
def test_controller_bad_parameters_are_one_line_errors_and_write_nothing(tmp_path, args, match):
    import re

    out = tmp_path / "ctl"
    out.mkdir()
    (out / "keep.txt").write_text("mine\n")
    r = _cli("controller", *args, "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert re.search(match, lines[0]), lines[0]
    assert "--delta" not in lines[0] and "Traceback" not in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_controller_prints_the_boundary_notes(tmp_path):
    r = _cli("controller", "--foot", "linear", "--out", str(tmp_path / "c"))
    assert r.returncode == 0, r.stderr
    assert "note: linear cap" in r.stderr


def test_write_controller_is_all_or_nothing(tmp_path, monkeypatch):
    from assistme_study.control import export

    toy = _toy_pair()
    out = tmp_path / "ctl"
    write_controller(out, maps=toy, threshold=6.0)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(export, "save_controller", boom)
    with pytest.raises(OSError, match="No space left"):
        write_controller(out, maps=toy, threshold=7.0)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_sigma_rederivation_is_not_an_exact_discretisation():
    # recorded fact for the report's doubts: sigma1(0.1)^5 != sigma1(0.5), i.e. the 0.5 s
    # model is not the 10 Hz loop sampled every 5 periods
    a, b = WheelchairParams(), WheelchairParams(dt=0.1)
    assert not math.isclose(b.sigma1**5, a.sigma1, rel_tol=1e-3)


@settings(max_examples=300, deadline=None)
@given(s=st.floats(-0.1, 1.2))
def test_property_scalar_boundary_speed_equals_the_array_path(s):
    b = asc_boundary(_toy_pair(), variant="paper", threshold=6.0)
    for bnd in (b, b.table, PowerBoundary(0.85, 2.0, V_TOP)):
        assert bnd.speed_scalar(s) == pytest.approx(float(bnd.speed(s)), rel=1e-12, abs=1e-15)


def test_grid_convergence_rows_are_the_boundaries_of_refined_maps(naughty_maps):
    from assistme_study.control import grid_convergence

    df = grid_convergence("naughty", (1, 2)).set_index("refine")
    b1 = asc_boundary(naughty_maps, variant="paper")
    b2 = asc_boundary(MapPair.from_solver("naughty", refine=2), variant="paper")
    assert (df.loc[1, "x_F_m"], df.loc[1, "x_A_m"]) == (b1.x_F, b1.x_A)
    assert (df.loc[2, "x_F_m"], df.loc[2, "x_A_m"]) == (b2.x_F, b2.x_A)
    assert df.loc[2, "n_x"] == 2 * df.loc[1, "n_x"] - 1  # dx halves on the same track


def test_controller_refine_builds_from_refined_maps(tmp_path):
    r = _cli("controller", "--refine", "2", "--threshold", "6", "--out", str(tmp_path / "c"))
    assert r.returncode == 0, r.stderr
    b2 = asc_boundary(MapPair.from_solver("naughty", refine=2), threshold=6.0)
    assert f"x_A = {b2.x_A:.4g}" in r.stdout and "refine = 2" in r.stdout


def test_many_controllers_at_once_equal_separate_runs():
    from assistme_study.control import simulate_chair_many

    p = chair_plant()
    d = _demands(25, 30, seed=2)
    ctrls = [RB(), ASC(PowerBoundary(0.85, 2.0, V_TOP), LimiterParams(blend=0.0))]
    kw = {"hold_steps": 5, "latency_steps": 1, "speed_sensor": SpeedSensor(),
          "range_sensor": RangeSensor()}
    together = simulate_chair_many(ctrls, d, p, rng=np.random.default_rng(7), **kw)
    for c, ep in zip(ctrls, together, strict=True):
        alone = simulate_chair(c, d, p, rng=np.random.default_rng(7), **kw)
        for field in ("impact_speed", "time_to_stop", "reduced_distance", "reduced_share"):
            np.testing.assert_array_equal(getattr(ep, field), getattr(alone, field))


def test_certified_law_in_a_loop_without_latency_has_no_pending_commands():
    # a loop at the model step (no latency) hands the law an empty column of pending
    # commands: the law must treat it as none in flight (it crashed reshaping (n, 0)), i.e.
    # give exactly what it gives without pending commands
    from assistme_study.control.certified import certify_boundary

    asc = ASC(certify_boundary())
    s = np.linspace(0.05, 2.0, 40)
    v = np.linspace(0.0, 0.5, 40)
    vd = np.full(40, 0.536)
    empty = asc.command_many(s, v, vd, 0.0, pending=np.zeros((40, 0)))[0]
    none = asc.command_many(s, v, vd, 0.0)[0]
    np.testing.assert_array_equal(empty, none)
    assert (none < vd).any()  # the law does limit somewhere on this grid
    df = evaluate_on_chair({"ASC": ASC(asc_boundary(MapPair.from_solver("naughty")))},
                           ("naughty",), mdp_step=True, n_episodes=20, seed=0)
    assert len(df) == 1 and np.isfinite(df["impact_max_mps"]).all()
