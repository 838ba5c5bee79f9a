"""Tests of assistme_study.control: safety areas, ASC boundary, controllers, 2-D, closed loop."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assistme_study.control import (
    ASC,
    ASC2D,
    NA,
    RB,
    LimiterParams,
    Observation,
    PlantParams,
    PowerBoundary,
    RangeHold,
    SensorLayout,
    TableBoundary,
    asc_boundary,
    closed_loop,
    closed_loop_frame,
    distance_to_go,
    fit_power_boundary,
    hold_last_valid,
    load_controller,
    parabola_arc_length,
    safety_areas,
    save_controller,
    valid_ranges,
    write_controller,
)
from assistme_study.control.regions import (
    OBSTACLE,
    REAR,
    TERMINAL,
    MapPair,
    _toy_pair,
)
from assistme_study.errors import DataError, ParameterError

V_TOP = 0.536448  # spec §1: 1.2 mph


@pytest.fixture(scope="module")
def toy():
    return _toy_pair()


@pytest.fixture(scope="module")
def naughty_maps():
    try:
        return MapPair.from_solver("naughty")
    except ImportError as exc:  # the solver sub-package is written in parallel
        pytest.skip(f"solver not available yet: {exc}")


@pytest.fixture(scope="module")
def plant():
    return PlantParams.from_solver()


# ---------------------------------------------------------------- safety areas


def test_safety_areas_finds_both_areas_on_toy(toy):
    sa = safety_areas(toy)
    vv, xx = np.meshgrid(toy.v, toy.x, indexing="ij")
    surge = (vv > 0) & (xx > toy.x[-1] - 1.5 * vv)  # how _toy_pair builds its surge
    assert np.array_equal(sa.label == OBSTACLE, surge)
    assert sa.label[0, 0] == REAR
    assert sa.label[toy.i_v0, -1] == TERMINAL
    assert sa.counts()["feasible"] + sa.counts()["obstacle"] + sa.counts()["rear"] + 1 == (
        sa.label.size
    )


def test_safety_areas_default_delta_is_half_a_penalised_step(toy):
    assert safety_areas(toy).delta == pytest.approx(0.5 * 9 * 0.5)


@pytest.mark.parametrize("delta", [0.0, -1.0, math.nan, math.inf])
def test_safety_areas_rejects_bad_delta(toy, delta):
    with pytest.raises(ParameterError, match="delta"):
        safety_areas(toy, delta=delta)


def test_map_pair_rejects_wrong_shape(toy):
    with pytest.raises(ParameterError, match="shape"):
        MapPair(toy.x, toy.v, toy.J_nopen[:, :-1], toy.J_pen, 10.0, toy.plant)


def test_map_pair_needs_zero_speed(toy):
    with pytest.raises(ParameterError, match="contain 0"):
        MapPair(toy.x, toy.v + 0.01, toy.J_nopen, toy.J_pen, 10.0, toy.plant)


def test_naughty_areas_agree_with_an_independent_classification(naughty_maps):
    # independent computation from the two maps (the criterion written out here, not the
    # module's code): plateau = median of D = J_pen - J_nopen over finite non-terminal states
    m = naughty_maps
    d = m.J_pen - m.J_nopen
    ok = np.isfinite(d)
    ok[m.i_v0, -1] = False
    plateau = np.median(d[ok])
    unsafe = ok & (d - plateau > 0.5 * (m.beta - 1) * m.plant.dt)
    front = m.x[None, :] >= 0.5 * (m.x[0] + m.x[-1])
    sa = safety_areas(m)
    assert sa.plateau == pytest.approx(plateau, rel=1e-12)
    assert sa.counts()["obstacle"] == int(np.sum(unsafe & front))
    assert sa.counts()["rear"] == int(np.sum(unsafe & ~front))
    top = np.flatnonzero(unsafe[-1] & front[0])
    edge = dict(sa.obstacle_edge())
    assert edge[max(edge)] == pytest.approx(m.x[top.min()])
    # properties: every obstacle state pushes forward, every rear state backward
    vv = np.broadcast_to(m.v[:, None], d.shape)
    assert np.all(vv[sa.label == OBSTACLE] > 0)
    assert np.all(vv[sa.label == REAR] < 0)
    # regression value (this criterion at the paper's setting, recorded on 2026-12-16);
    # paired with the independent computation above
    assert sa.counts()["obstacle"] == 174


def test_naughty_surge_gap_makes_delta_irrelevant(naughty_maps):
    a = safety_areas(naughty_maps, delta=1.6).label
    b = safety_areas(naughty_maps, delta=3.4).label
    assert np.array_equal(a, b)


# ---------------------------------------------------------------- boundary


def _check_monotone_to_zero(b):
    s = np.linspace(0, b.delta_s * 1.2, 500)
    vb = b.speed(s)
    assert vb[0] == 0.0
    assert np.all(np.diff(vb) >= -1e-12)
    assert vb[-1] == pytest.approx(b.v_top)


def test_asc_boundary_monotone_on_toy(toy):
    _check_monotone_to_zero(asc_boundary(toy, variant="paper", threshold=2.0))


def test_asc_boundary_stays_in_feasibility_region(toy):
    b = asc_boundary(toy, variant="paper", threshold=2.0)
    assert np.all(b.speed_at_x(toy.x) <= b.edge_v + 1e-12)


def test_asc_boundary_larger_threshold_starts_earlier(toy):
    early = asc_boundary(toy, variant="paper", threshold=3.0)
    assert early.x_A <= asc_boundary(toy, variant="paper", threshold=1.5).x_A


def test_asc_boundary_threshold_below_map_falls_back_to_edge(toy):
    b = asc_boundary(toy, variant="paper", threshold=0.01)
    assert b.x_A == b.x_F
    assert any("misses" in n for n in b.notes)


@pytest.mark.parametrize("tau", [0, -2, math.nan, "seven"])
def test_asc_boundary_rejects_bad_threshold(toy, tau):
    with pytest.raises(ParameterError, match="threshold"):
        asc_boundary(toy, variant="paper", threshold=tau)


def test_naughty_boundary_monotone_and_ends_at_terminal(naughty_maps):
    b = asc_boundary(naughty_maps, variant="paper", threshold=7.0)
    _check_monotone_to_zero(b)
    assert b.x_C == pytest.approx(naughty_maps.x[-1])
    # independent: A is where the top speed row of J_nopen (feasible states) falls to tau
    m = naughty_maps
    row = np.where(b.areas.label[-1] == 0, m.J_nopen[-1], np.nan)
    k = int(np.flatnonzero(np.isfinite(row) & (row > 7.0)).max())
    j = k + 1
    x_A = m.x[k] + (row[k] - 7.0) / (row[k] - row[j]) * (m.x[j] - m.x[k])
    assert b.x_A == pytest.approx(x_A, rel=1e-12)
    assert row[j] <= 7.0 < row[k]


def test_naughty_level_set_alone_stops_short_of_terminal(naughty_maps):
    b = asc_boundary(naughty_maps, variant="paper", threshold=6.5)
    lowest = b.level_x[0]  # crossing on the slowest positive speed row
    assert lowest < b.x_C - 0.2  # a brake wall ~0.23 m before the obstacle


def test_fit_recovers_a_power_law():
    target = PowerBoundary(delta_s=0.7, exponent=1.6, v_top=V_TOP).table(300)
    fit = fit_power_boundary(target)
    assert fit.delta_s == pytest.approx(0.7, rel=1e-3)
    assert fit.exponent == pytest.approx(1.6, rel=1e-3)
    assert fit.rmse < 1e-4


@pytest.mark.parametrize(
    ("s", "v", "match"),
    [
        ([0.1, 0.5], [0.0, V_TOP], "start at 0"),
        ([0.0, 0.5], [0.1, V_TOP], "start at 0"),
        ([0.0, 0.3, 0.5], [0.0, 0.4, 0.3], "never decrease"),
        ([0.0, 0.5], [0.0, 0.3], "v_top"),
    ],
)
def test_table_boundary_validation(s, v, match):
    with pytest.raises(ParameterError, match=match):
        TableBoundary(s=s, v=v, v_top=V_TOP)


# ---------------------------------------------------------------- control law

AUTHORS = PowerBoundary(delta_s=0.85, exponent=2.0, v_top=V_TOP)


def test_na_passes_through():
    assert NA().command(Observation(0.01, 0.5, 0.3, 0.7)) == (0.3, 0.7)


def test_asc_reduces_to_boundary_and_scales_turn():
    ctrl = ASC(AUTHORS)
    vb = float(AUTHORS(0.3))
    v_r, w_r = ctrl.command(Observation(distance=0.3, v=0.4, v_d=0.3, omega_d=0.6))
    assert v_r == pytest.approx(vb)
    assert w_r == pytest.approx(0.6 * vb / 0.3)


def test_asc_passes_when_speed_below_boundary():
    assert ASC(AUTHORS).command(Observation(0.3, 0.01, 0.3, 0.6)) == (0.3, 0.6)


def test_asc_demand_gate_reduces_even_at_rest():
    v_r, _ = ASC(AUTHORS, LimiterParams(gate="demand")).command(Observation(0.3, 0.0, 0.3))
    assert v_r == pytest.approx(float(AUTHORS(0.3)))


def test_asc_never_reduces_backward_demand():
    assert ASC(AUTHORS).command(Observation(0.05, 0.4, -0.2, 0.5)) == (-0.2, 0.5)


def test_asc_passes_outside_assist_region():
    assert ASC(AUTHORS).command(Observation(1.5, 0.5, 0.5, 0.1)) == (0.5, 0.1)


def test_rb_is_linear():
    v_r, _ = RB().command(Observation(0.425, 0.5, 0.5))
    assert v_r == pytest.approx(V_TOP / 2)


def test_exact_law_jumps_at_the_boundary():
    # documented: the paper's switching law is discontinuous in v (blend > 0 removes it)
    vb = float(AUTHORS(0.3))
    exact = LimiterParams(blend=0.0)
    lo = ASC(AUTHORS, exact).command(Observation(0.3, vb - 1e-9, 0.3))[0]
    hi = ASC(AUTHORS, exact).command(Observation(0.3, vb + 1e-9, 0.3))[0]
    assert lo - hi == pytest.approx(0.3 - vb)


def test_creep_fallback_caps_without_distance():
    v_r, w_r = ASC(AUTHORS).command(Observation(math.nan, 0.0, 0.3, 0.3))
    assert (v_r, w_r) == pytest.approx((0.15, 0.15))


def test_passthrough_fallback_like_authors_node():
    ctrl = ASC(AUTHORS, LimiterParams(fallback="passthrough"))
    assert ctrl.command(Observation(math.nan, 0.5, 0.3, 0.3)) == (0.3, 0.3)


@pytest.mark.parametrize(
    ("kw", "match"),
    [({"fallback": "stop"}, "fallback"), ({"blend": -1.0}, "blend"), ({"gate": "x"}, "gate")],
)
def test_limiter_params_validation(kw, match):
    with pytest.raises(ParameterError, match=match):
        LimiterParams(**kw)


_dist = st.one_of(st.floats(-0.1, 3.0), st.just(math.nan))
_speed = st.floats(-0.36, 0.54)
_turn = st.floats(-1.5, 1.5)
_params = st.builds(
    LimiterParams,
    fallback=st.sampled_from(["creep", "passthrough"]),
    blend=st.sampled_from([0.0, 0.05]),
    gate=st.sampled_from(["state", "demand"]),
)



@settings(max_examples=300, deadline=None)
@given(_dist, _speed, _speed, _turn, _params)
def test_property_never_reverses_or_amplifies(s, v, vd, wd, params):
    v_r, w_r = ASC(AUTHORS, params).command(Observation(s, v, vd, wd))
    assert v_r * vd >= 0
    assert w_r * wd >= 0
    assert abs(v_r) <= abs(vd)
    assert abs(w_r) <= abs(wd)


@settings(max_examples=300, deadline=None)
@given(_dist, _speed, st.floats(0.01, 0.54), st.floats(0.05, 1.5), _params)
def test_property_turn_scaled_by_same_ratio(s, v, vd, wd, params):
    v_r, w_r = ASC(AUTHORS, params).command(Observation(s, v, vd, wd))
    if v_r != vd:
        assert w_r / wd == pytest.approx(v_r / vd, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.2), _speed, _speed, st.floats(-1e-6, 1e-6), st.floats(-1e-6, 1e-6))
def test_property_blended_command_continuous_in_s_and_v(s, v, vd, ds, dv):
    ctrl = ASC(AUTHORS, LimiterParams(blend=0.05))
    a = ctrl.command(Observation(s, v, vd))[0]
    b = ctrl.command(Observation(max(s + ds, 0.0), v + dv, vd))[0]
    # Lipschitz: slope of v_bnd <= 2 v_top/delta_s ~ 1.3 /s; ramp (v_d - v_bnd)/blend <= 22
    assert abs(a - b) <= 40 * (abs(ds) + abs(dv)) + 1e-12


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(_dist, _speed, _speed, _turn), min_size=1, max_size=20), _params)
def test_property_vectorised_equals_scalar(samples, params):
    ctrl = ASC(AUTHORS, params)
    s, v, vd, wd = (np.array(c) for c in zip(*samples, strict=True))
    vr, wr = ctrl.command_many(s, v, vd, wd)
    for i, (a, b, c, d) in enumerate(samples):
        assert (vr[i], wr[i]) == pytest.approx(ctrl.command(Observation(a, b, c, d)), abs=1e-15)


# ---------------------------------------------------------------- sensors


def test_valid_range_limits_are_inclusive():
    assert valid_ranges([0.0399, 0.040, 2.838, 2.8381]).tolist() == [False, True, True, False]


def test_hold_last_valid_per_sensor():
    r = np.array([[1.0, 9.0], [0.01, 2.0], [np.nan, 0.5]])
    assert np.array_equal(hold_last_valid(r), [[1.0, np.nan], [1.0, 2.0], [1.0, 0.5]], True)


def test_range_hold_matches_vectorised():
    rng = np.random.default_rng(1)
    r = rng.uniform(-0.5, 3.5, size=(50, 3))
    h = RangeHold(3)
    rows = np.array([h.update(row) for row in r])
    assert np.array_equal(rows, hold_last_valid(r), equal_nan=True)


# ---------------------------------------------------------------- 2-D


def test_arc_length_straight_ahead_is_distance():
    assert float(parabola_arc_length(1.3, 0.0)) == pytest.approx(1.3)


def test_arc_length_matches_quadrature():
    from scipy.integrate import quad

    a = 0.4 / 1.1**2
    ref = quad(lambda x: math.sqrt(1 + (2 * a * x) ** 2), 0, 1.1)[0]
    assert float(parabola_arc_length(1.1, -0.4)) == pytest.approx(ref, rel=1e-10)


def test_points_behind_are_ignored():
    assert math.isnan(float(parabola_arc_length(-0.2, 0.5)))


def test_distance_to_go_takes_nearest_obstacle_ahead():
    lay = SensorLayout(beam_point="axis")
    s = distance_to_go(np.array([[2.0, 1.0, 3.5]]), lay)  # right, centre, invalid left
    assert float(s[0]) == pytest.approx(1.0)


def test_conservative_beam_point_is_closest_to_heading():
    assert np.allclose(np.rad2deg(SensorLayout().point_angles()), [-22.5, 0.0, 22.5])


def test_asc2d_falls_back_without_any_valid_reading():
    ctrl = ASC2D(ASC(AUTHORS))
    assert ctrl.command([5.0, 5.0, 0.0], v=0.4, v_d=0.4, omega_d=0.4) == pytest.approx(
        (0.15, 0.15)
    )


# ---------------------------------------------------------------- save / export


def test_save_load_round_trip(tmp_path):
    ctrl = ASC(AUTHORS.table(11), LimiterParams(blend=0.02, gate="demand"))
    back = load_controller(save_controller(ctrl, tmp_path / "c.json"))
    obs = Observation(0.33, 0.4, 0.45, 0.2)
    assert back.command(obs) == ctrl.command(obs)
    assert back.params == ctrl.params


def test_load_rejects_foreign_json(tmp_path):
    p = tmp_path / "x.json"
    p.write_text(json.dumps({"hello": 1}))
    with pytest.raises(DataError, match="not an assistme_study controller"):
        load_controller(p)


def test_write_controller_files(tmp_path, toy):
    out = write_controller(tmp_path / "ctl", maps=toy, threshold=6.0, variant="paper")
    header = out["header"].read_text()
    assert "static const float ASC_BOUNDARY_S[" in header
    assert "#define ASC_FIT_N" in header
    rows = out["csv"].read_text().splitlines()
    assert rows[0] == "s_m,x_m,v_bnd_mps"
    assert len(rows) == out["summary"]["n_table"] + 1
    assert sorted(p.name for p in (tmp_path / "ctl").iterdir()) == [
        ".assistme-study-outputs.json",  # the all-or-nothing folder's manifest
        "asc_boundary.h",
        "boundary.csv",
        "controller.json",
    ]


def test_c_header_float_literals_are_valid_c(tmp_path, toy):
    import re
    import shutil

    out = write_controller(tmp_path / "ctl", maps=toy, threshold=6.0, variant="paper")
    header = out["header"].read_text()
    # every float literal has a point or an exponent: "0f" is not C
    assert not re.search(r"(?<![\w.])\d+f\b", header)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on this machine")
    src = tmp_path / "t.c"
    src.write_text('#include "asc_boundary.h"\n'
                   "int main(void) { return (int)(ASC_BOUNDARY_V[0] + ASC_FIT_N); }\n")
    r = subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-pedantic", "-c", str(src),
                        "-I", str(tmp_path / "ctl"), "-o", str(tmp_path / "t.o")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# ---------------------------------------------------------------- closed loop


def test_closed_loop_na_always_hits_with_forward_driver(plant):
    (res,) = closed_loop([NA()], ["naughty"], plant=plant, n_episodes=50, seed=3)
    assert res.hit_rate == 1.0
    assert res.stopped.sum() == 0


def test_closed_loop_authors_limiter_cuts_hits_for_every_driver(plant):
    ctrls = {"NA": NA(), "ASC": ASC(AUTHORS, LimiterParams(gate="demand"))}
    df = closed_loop_frame(closed_loop(ctrls, plant=plant, n_episodes=400, seed=0))
    rates = df.pivot(index="driver", columns="controller", values="hit_rate")
    assert np.all(rates["ASC"] < rates["NA"])


def test_closed_loop_map_asc_cuts_hits_for_every_driver(naughty_maps):
    # feasibility edge + threshold + the sampled-loop stopping cap (linear foot)
    ctrls = {"NA": NA(), "ASC": ASC(asc_boundary(naughty_maps, variant="paper", foot="linear"))}
    df = closed_loop_frame(
        closed_loop(ctrls, plant=naughty_maps.plant, n_episodes=400, seed=0)
    )
    rates = df.pivot(index="driver", columns="controller", values="hit_rate")
    assert np.all(rates["ASC"] < rates["NA"])
    assert rates.loc["expert", "ASC"] == 0.0
    assert rates.loc["naughty", "ASC"] == 0.0


def test_closed_loop_without_stopping_cap_does_not_cut_forward_drivers_hits(naughty_maps):
    # measured fact, kept as a test: the paper's construction alone (feasibility edge and
    # threshold) is steeper than kappa_c next to C, so the 0.5 s loop overshoots into the wall
    ctrls = {"NA": NA(), "ASC": ASC(asc_boundary(naughty_maps, variant="paper", stop_cap=False))}
    df = closed_loop_frame(closed_loop(ctrls, ["expert", "naughty"],
                                       plant=naughty_maps.plant, n_episodes=200, seed=0))
    rates = df.pivot(index="driver", columns="controller", values="hit_rate")
    assert (rates["ASC"] == 1.0).all()
    assert (rates["NA"] == 1.0).all()


def test_stopping_cap_slope_is_the_critical_damping_of_the_sampled_loop(naughty_maps):
    p = naughty_maps.plant
    b = asc_boundary(naughty_maps, variant="paper", foot="linear")
    kappa = (1 - p.sigma1) ** 2 / (4 * p.sigma2 * p.dt)
    assert b.cap_slope == pytest.approx(kappa)
    assert b.cap_slope == pytest.approx(0.2392, abs=1e-4)
    s = np.linspace(0, 3, 301)
    assert np.all(b.speed(s) <= kappa * s + 1e-12)
    assert np.all(b.speed(s) <= b.edge_table.speed(s) + 1e-12)
    assert np.all(np.diff(b.speed(s)) >= -1e-12)  # monotone in s: decreasing towards C


def test_closed_loop_rejects_bad_episode_count(plant):
    with pytest.raises(ParameterError, match="n_episodes"):
        closed_loop([NA()], plant=plant, n_episodes=0)


# ---------------------------------------------------------------- plots and packaging


def test_plots_write_small_pngs(tmp_path, toy, small_figures):
    from assistme_study.control import plots

    b = asc_boundary(toy, variant="paper", threshold=2.0)
    paths = [
        plots.plot_safety_areas(b.areas, tmp_path / "a.png"),
        plots.plot_threshold_plane(b, tmp_path / "b.png"),
        plots.plot_boundary_fits(b, fit_power_boundary(b), tmp_path / "c.png"),
        plots.plot_joystick_scaling(tmp_path / "d.png"),
    ]
    for p in paths:
        assert p.read_bytes()[:4] == b"\x89PNG"
        assert p.stat().st_size < 200_000
    assert sorted(q.name for q in tmp_path.iterdir()) == sorted(
        f"{n}.{e}" for n in "abcd" for e in ("png", "svg"))  # PNG + SVG, no temp file left



def test_import_does_not_import_matplotlib():
    code = "import sys, assistme_study.control; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize(("gate", "fallback", "blend", "tol"), [
    ("state", "creep", 0.0, 0.0), ("state", "passthrough", 0.05, 0.011),
    ("demand", "creep", 0.05, 0.0), ("demand", "passthrough", 0.0, 0.011)])
def test_fast_limiter_equals_the_general_law(toy, gate, fallback, blend, tol):
    # the chair loops' fast path (only the samples the law can change, cheap broadcasting)
    # against the law written for any boundary with limit(s): NaN distances, scalars,
    # broadcasting rows against columns, negative and zero demands
    from assistme_study.control.controllers import _limit_fast, _limit_general

    params = LimiterParams(gate=gate, fallback=fallback, blend=blend, speed_tol=tol)
    rng = np.random.default_rng(7)
    for b in (asc_boundary(toy, variant="paper", threshold=2.0),
              PowerBoundary(delta_s=0.85, exponent=2.0, v_top=0.536)):
        for _ in range(30):
            n = int(rng.integers(1, 40))
            s = rng.uniform(-0.2, 3.0, n)
            s[rng.random(n) < 0.2] = np.nan
            v, vd, wd = rng.uniform(-0.3, 0.7, n), rng.uniform(-0.5, 0.8, n), rng.uniform(-1, 1, n)
            vd[rng.random(n) < 0.1] = 0.0
            for args in ((s, v, vd, wd), (s, v, vd, 0.0), (float(s[0]), float(v[0]), vd, 0.3),
                         (s[None, :], v[:, None], vd[None, :], 0.0)):
                fast, general = _limit_fast(*args, b, params), _limit_general(*args, b, params)
                for a, g in zip(fast, general, strict=True):
                    assert a.shape == g.shape
                    np.testing.assert_allclose(a, g, rtol=1e-15, atol=1e-15)
