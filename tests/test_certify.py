"""The certified ASC (issue 19): admissible boundary, the law that keeps it, the worst-case
certificate, margins, price, converged maps and a continuous A, worst-case drivers, the
paper variant's regression, the exported header."""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import assistme_study as am
from assistme_study.control import (
    ASC,
    NA,
    RB,
    ControlTiming,
    MapPair,
    PowerBoundary,
    RangeSensor,
    SpeedSensor,
    asc_boundary,
    certify,
    certify_boundary,
    chair_plant,
    chair_profile,
    continuous_x_A,
    converged_maps,
    evaluate_on_chair,
    price_of,
    simulate_chair_many,
)
from assistme_study.control.certificate import worst_case_contact
from assistme_study.errors import ParameterError

V_TOP = 0.536448  # spec §1: 1.2 mph


@pytest.fixture(scope="module")
def paper_maps():
    return MapPair.from_solver("naughty")


@pytest.fixture(scope="module")
def cb():
    """The certified boundary of the braking envelope alone, default timing and sensors."""
    return certify_boundary()


@pytest.fixture(scope="module")
def toolkit(paper_maps):
    return asc_boundary(converged_maps("naughty"))


# ---------------------------------------------------------------- the issue's regression


def test_paper_variant_reproduces_the_issue_table(paper_maps):
    # the issue's table (its snippet, the paper variant): contact > 0.05, > 0.10, worst impact
    b = asc_boundary(paper_maps, variant="paper")
    drivers = [am.DriverModel(f"const {v}", [v], [1.0]) for v in (0.30, 0.40, 0.45, V_TOP)]
    df = evaluate_on_chair({"ASC": ASC(b)}, drivers=drivers, n_episodes=200, seed=0)
    issue = [(0.0, 0.0, 0.018), (0.82, 0.0, 0.062), (1.00, 0.0, 0.088), (1.00, 1.00, 0.134)]
    for (_, r), (h05, h10, imp) in zip(df.iterrows(), issue, strict=True):
        # rates to the issue's two decimals, impact speeds to its three
        assert r["hit_rate_0.05"] == pytest.approx(h05, abs=0.005)
        assert r["hit_rate_0.1"] == pytest.approx(h10, abs=0.005)
        assert r["impact_max_mps"] == pytest.approx(imp, abs=0.0005)


def test_paper_variant_x_A_is_a_staircase_in_tau_and_moves_with_the_grid(paper_maps):
    # the issue: x_A = 2.167 m at tau = 7.00 and 1.966 m at tau = 7.05 (r = 1); at tau = 7,
    # x_A = 2.17 / 0.88 / 0.28 / 0.21 m at r = 1 / 2 / 4 / 8 while x_F = 2.50 / 2.43 / 2.46 /
    # 2.51 m
    assert asc_boundary(paper_maps, variant="paper").x_A == pytest.approx(2.167, abs=5e-4)
    assert asc_boundary(paper_maps, variant="paper", threshold=7.05).x_A == pytest.approx(
        1.966, abs=5e-4)
    for r, x_a, x_f in ((2, 0.88, 2.43), (4, 0.28, 2.46), (8, 0.21, 2.51)):
        maps = converged_maps("naughty", refine=r)
        b = asc_boundary(maps, variant="paper")
        assert (b.x_A, b.x_F) == (pytest.approx(x_a, abs=0.005), pytest.approx(x_f, abs=0.005))


def test_continuous_x_A_has_no_steps_and_falls_with_tau(paper_maps):
    taus = np.linspace(6.1, 11.0, 491)  # steps of 0.01 s over the range that places A
    x = np.array([continuous_x_A(paper_maps, t) for t in taus])
    assert np.all(np.isfinite(x))
    assert np.all(np.diff(x) <= 1e-12)
    # the row rule jumps 0.2 m between tau = 7.00 and 7.05; the continuous one moves by at most
    # the steepest slope of the piecewise-linear curve times the step
    from assistme_study.control.converged import top_row_curve

    kx, kj = top_row_curve(paper_maps)
    steepest = np.max(np.diff(kx) / -np.diff(kj))  # m per s of tau
    assert np.max(np.abs(np.diff(x))) <= steepest * 0.01 + 1e-9
    assert np.max(np.abs(np.diff(x))) < 0.2


def test_default_threshold_rule_puts_A_at_the_braking_depth():
    maps = converged_maps("naughty")
    b = asc_boundary(maps)
    brake = certify_boundary(speed_sensor=None, range_sensor=None)
    assert b.x_C - b.x_A == pytest.approx(brake.delta_s, abs=2e-3)
    assert b.threshold_range[0] <= b.threshold <= b.threshold_range[1]


# ---------------------------------------------------------------- the certified boundary


@pytest.mark.parametrize("refine", [1, 4])
def test_certified_table_is_admissible_on_its_grid_and_a_finer_one(cb, refine):
    assert cb.admissibility_violation(refine) <= 0


def _one_step_excess(cb, s, v, q, s_m, v_m, v_d, known=False):
    """v' - B(s') of the predicted state one period after the command takes effect (written
    here from the plant's equations, independently of the law's own derivation); ``known``:
    the law is given the pending command ``q`` (the commands it sent), else it is called
    without it."""
    p = cb  # same constants as the chair loop (chair_plant at the control period)
    sP = np.maximum(0.0, s - v * p.dt) if p.latency_steps else s
    vP = np.clip(p.sigma1 * v + p.sigma2 * np.clip(q, p.v_lo, p.v_hi), p.v_lo, p.v_hi) \
        if p.latency_steps else v
    under = vP <= cb.speed(sP)
    pend = np.broadcast_to(np.asarray(q, dtype=float), np.broadcast_shapes(
        np.shape(s_m), np.shape(v_m)))[..., None] if known else None
    u, _ = ASC(cb).command_many(s_m, v_m, v_d, 0.0, pending=pend)
    s2 = np.maximum(0.0, sP - vP * p.dt)
    v2 = np.clip(p.sigma1 * vP + p.sigma2 * np.clip(u, p.v_lo, p.v_hi), p.v_lo, p.v_hi)
    return np.where(under, v2 - cb.speed(s2), -np.inf)


@pytest.mark.parametrize("known", [True, False], ids=["pending-known", "pending-top-speed"])
@pytest.mark.parametrize("finer", [1, 4])
@pytest.mark.parametrize("latency", [0.0, 0.1])
def test_exhaustive_one_step_admissibility(finer, latency, known):
    # every state on or under B on a grid (and a 4x finer one), every pending command, every
    # demand, every measurement the sensor bounds allow (their corners; the law is monotone in
    # each), including a reading held L periods at up to B and the blind zone's stale readings
    cb = certify_boundary(timing=ControlTiming(latency_s=latency))
    b = cb.bounds
    s = np.arange(0.0, cb.delta_s + 0.05, 0.004 / finer)[:, None]
    v = np.arange(cb.v_lo, cb.v_hi + 1e-9, 0.01 / finer)[None, :]
    qs = np.linspace(cb.v_lo, cb.v_hi, 7) if cb.latency_steps else [0.0]
    # the chair is on or under B, so in one period it comes at most B(x) dt closer from x: a
    # reading at most L periods old was taken at most g^L(s) away, g(y) the largest x with
    # x - B(x) dt <= y; one older than L periods was taken at most L + 1 periods before the
    # chair was in the blind zone (below r_min + e_r), i.e. from at most g^(L+1)(r_min + e_r)
    L = b.loss_run

    def back(y, periods):
        for _ in range(periods):
            x = np.array(y, dtype=float)
            for _ in range(60):  # contracts by B' dt < 0.2
                x = y + cb.speed(x) * cb.dt
            y = x
        return y

    fresh = [s - b.range_error, back(s, L) + b.range_error]
    stale_top = float(back(np.array(b.r_min + b.range_error), L + 1)) + b.range_error
    in_blind = s < b.r_min + b.range_error
    worst = -np.inf
    for q in qs:
        for s_m in [*fresh, np.where(in_blind, stale_top, fresh[1]),
                    np.where(in_blind, b.r_min, fresh[0])]:
            s_m = np.clip(s_m, b.r_min, b.r_max)
            for v_m in (v - b.speed_error, v + b.speed_error):
                for v_d in (V_TOP, -0.2):  # the law is monotone in the demand
                    worst = max(worst, float(np.max(_one_step_excess(cb, s, v, q, s_m, v_m,
                                                                     v_d, known))))
    assert worst <= 1e-12


def test_pending_law_predicts_with_the_commands_it_sent(cb):
    # the law with the pending command q, written out from the plant's equations: the
    # predicted bounds one period ahead, then the largest command that keeps them under B
    rng = np.random.default_rng(7)
    n = 5000
    s_m = rng.uniform(0.0, 1.5, n)
    v_m = rng.uniform(cb.v_lo, cb.v_hi, n)
    v_d = rng.uniform(0.01, V_TOP, n)
    q = rng.uniform(-0.5, 0.7, n)
    got, _ = ASC(cb).command_many(s_m, v_m, v_d, 0.0, pending=q[:, None])
    s_hat = cb.distance_bound(s_m)  # checked by the one-step admissibility test
    v_hat = v_m + cb.bounds.speed_error
    s_p = np.maximum(s_hat - v_hat * cb.dt, 0.0)
    v_p = np.clip(cb.sigma1 * v_hat + cb.sigma2 * np.clip(q, cb.v_lo, cb.v_hi), cb.v_lo,
                  cb.v_hi)
    u = (cb.speed(np.maximum(s_p - v_p * cb.dt, 0.0)) - cb.sigma1 * v_p) / cb.sigma2
    np.testing.assert_allclose(got, np.minimum(v_d, np.maximum(u, 0.0)), rtol=0, atol=1e-12)
    # without them (None, or unknown NaN) every pending command is taken at the top speed;
    # a known command never gives less
    top, _ = ASC(cb).command_many(s_m, v_m, v_d, 0.0)
    nan, _ = ASC(cb).command_many(s_m, v_m, v_d, 0.0, pending=np.full((n, 1), np.nan))
    at_top, _ = ASC(cb).command_many(s_m, v_m, v_d, 0.0, pending=np.full((n, 1), cb.v_hi))
    np.testing.assert_array_equal(top, nan)
    np.testing.assert_array_equal(top, at_top)
    assert np.all(got >= top - 1e-15)
    assert ASC(cb).pending_steps == 1 and RB().pending_steps == 0


def test_pending_law_drives_off_from_rest_at_a_short_reading(cb):
    # the round-1 deadlock in 1-D: at rest, a 0.19 m reading (above the stale threshold);
    # taking the pending command at top speed caps the command at 0 however long the chair
    # waits, the command it really sent (0: it was stopped) lets it drive on
    assert cb.s_stale < 0.19
    top, _ = ASC(cb).command_many(0.19, 0.0, 0.4, 0.0)
    known, _ = ASC(cb).command_many(0.19, 0.0, 0.4, 0.0, pending=[0.0])
    assert float(top) == 0.0 and float(known) > 0.05


def test_certificate_of_the_pending_law_is_safe_and_says_which_law(cb):
    known = certify(ASC(cb), margins=False, price=False)
    unknown = certify(ASC(cb), margins=False, price=False, pending="unknown")
    assert known.safe and unknown.safe
    assert "pending" in known.law and "top speed" in unknown.law
    assert known.to_dict()["law"] == known.law
    # the pending law comes closer (it knows the chair is not pushed at top speed)
    with_pending, without = price_of(ASC(cb)), price_of(_Stateless(ASC(cb)))
    assert with_pending["rest_gap_m"] < without["rest_gap_m"] - 0.03
    assert with_pending["extra_time_s"] < without["extra_time_s"]


class _Stateless:
    """A controller that hides the pending commands from the law inside."""

    def __init__(self, inner):
        self.inner, self.name, self.boundary = inner, inner.name, inner.boundary

    def command_many(self, distance, v, v_d, omega_d=0.0):
        return self.inner.command_many(distance, v, v_d, omega_d)


def test_pending_law_at_a_longer_latency_is_bounded_soundly(cb):
    # built for 1 period, run 2 periods late: the certificate bounds the law's pending input
    # by the least command; the chair loop with the worst-case drivers stays within it
    late = ControlTiming(latency_s=0.2)
    c = certify(ASC(cb), timing=late, margins=False, price=False)
    assert any("periods late" in n or "period(s) late" in n for n in c.notes)
    df = evaluate_on_chair({"c": ASC(cb)}, drivers=("full-stick", "re-press"), timing=late,
                           n_episodes=2, horizon_s=15.0, seed=3,
                           speed_sensor=SpeedSensor(truncate=True),
                           range_sensor=RangeSensor(truncate=True, max_loss_run=3))
    assert df["impact_max_mps"].max() <= c.worst_contact + 1e-12


def test_certified_law_never_reverses_or_exceeds_the_demand(cb):
    rng = np.random.default_rng(3)
    s = rng.uniform(-0.1, 3.0, 20_000)
    s[::50] = np.nan
    v, vd, wd = rng.uniform(-0.4, 0.6, (3, 20_000))
    vr, wr = ASC(cb).command_many(s, v, vd, wd)
    fwd = vd > 0
    assert np.all(vr[~fwd] == vd[~fwd]) and np.all(wr[~fwd] == wd[~fwd])
    assert np.all((vr[fwd] >= 0) & (vr[fwd] <= vd[fwd]))
    ratio = np.where(fwd, vr / np.where(fwd, vd, 1.0), 1.0)
    np.testing.assert_allclose(wr, wd * ratio, rtol=1e-12, atol=0)


def test_certified_boundary_round_trips_through_json(tmp_path, cb):
    path = am.control.save_controller(ASC(cb), tmp_path / "c.json")
    back = am.control.load_controller(path)
    s = np.linspace(0, 1, 101)
    v = np.linspace(-0.2, 0.5, 101)
    np.testing.assert_array_equal(back.command_many(s, v, 0.5)[0],
                                  ASC(cb).command_many(s, v, 0.5)[0])


@pytest.mark.parametrize(("kw", "match"), [
    ({"contact_limit": 0.0}, "contact_limit"),
    ({"contact_limit": 0.02, "b0": 0.05}, "b0"),
    ({"knot": 0.0}, "knot"),
    ({"upper": 3.0}, "upper"),
    ({"profile": "fast"}, "profile"),
])
def test_certify_boundary_rejects_impossible_parameters(kw, match):
    with pytest.raises(ParameterError, match=match):
        certify_boundary(**kw)


# ---------------------------------------------------------------- the certificate


def test_certificate_of_no_assistance_is_the_top_speed():
    # without assistance the chair can meet the obstacle at its top speed v_hi (the paper
    # grid's speed limit, floor(v_max / dv) dv)
    c = certify(NA(), margins=False, price=False)
    assert not c.safe
    assert c.worst_contact == pytest.approx(chair_plant().v_hi, abs=1e-12)


def test_certified_controller_is_certified(cb):
    c = certify(ASC(cb), margins=False)
    assert c.safe and c.worst_contact <= c.contact_limit
    d = json.loads(json.dumps(c.to_dict(), allow_nan=False))
    assert d["safe"] is True and d["demands"]["v_max_mps"] == pytest.approx(V_TOP)
    assert "every sequence of joystick demands" in d["demands"]["covers"]
    assert d["price"]["extra_time_s"] > 0


def test_margins_of_an_uncertified_controller_name_the_certified_values():
    c = certify(NA(), price=False)
    assert not c.safe and all(v is None for v in c.margins.values())
    e_v = SpeedSensor().error_bound  # 0.5 resolution + 4 sd
    text = str(c)
    assert (f"margins: none (the bound exceeds the limit already at the certified latency "
            f"0.1 s, speed error {e_v:.4g} m/s and 3 lost readings in a row)") in text
    assert "certified s latency" not in text and "unsafe" not in text
    assert "law analysed: " in text and "law certified" not in text


def test_write_controller_summary_takes_the_verdict_from_the_certificate(tmp_path,
                                                                         paper_maps):
    out = am.write_controller(tmp_path / "p", maps=paper_maps, variant="paper", certify=True)
    s = out["summary"]
    assert "certified" not in s and s["boundary"] == "map-derived (not certified)"
    assert s["within_limit"] is False and s["within_limit"] == out["certified"].safe
    assert s["worst_contact_mps"] == out["certified"].worst_contact > 0.02


def test_one_full_stick_run_is_a_lower_bound_of_the_certificate(paper_maps):
    # certify skips the finer grids for a controller one run shows unsafe; that run must be
    # one the certificate covers (never above the bound), and for NA it reaches the top speed
    from assistme_study.control.certificate import _full_stick_contact

    plant = chair_plant()
    bounds = certify_boundary().bounds
    for ctrl, at_least in ((NA(), 0.5), (RB(), 0.02),
                           (ASC(asc_boundary(paper_maps, variant="paper")), 0.02)):
        c = certify(ctrl, margins=False, price=False)
        run = _full_stick_contact(ctrl, plant, 1, bounds, V_TOP, "unknown")
        assert at_least < run <= c.worst_contact + 1e-12


def test_paper_variant_is_not_certified(paper_maps):
    c = certify(ASC(asc_boundary(paper_maps, variant="paper")), margins=False, price=False)
    assert not c.safe and c.worst_contact > 0.134  # at least what full stick reaches


def test_price_is_the_extra_time_against_no_assistance(cb):
    p = price_of(ASC(cb))
    # no assistance, written out: rest at 3 m, full stick, one period of latency
    plant = chair_plant()
    s, v, pending, t = 3.0, 0.0, 0.0, 0
    while s > 0.3:
        s, v, pending = s - v * plant.dt, plant.sigma1 * v + plant.sigma2 * min(
            pending, plant.v_hi), V_TOP
        t += 1
    assert p["na_time_s"] == pytest.approx(t * plant.dt)
    assert p["extra_time_s"] == pytest.approx(p["time_s"] - p["na_time_s"])
    assert p["extra_time_s"] > 0 and 0.3 > p["rest_gap_m"] > cb.bounds.r_min


def test_certify_refuses_a_controller_that_is_not_a_monotone_limiter():
    class Pushy:
        name = "pushy"

        def command_many(self, distance, v, v_d, omega_d=0.0):
            v = np.asarray(v, dtype=float)
            return np.minimum(np.asarray(v_d, dtype=float), 0.2 + v), np.asarray(omega_d)

    with pytest.raises(ParameterError, match="monotone limiter"):
        certify(Pushy(), margins=False, price=False)


# ---------------------------------------------------------------- certificate vs simulation


def _sim_max_impact(ctrl, profile, timing, speed_sensor, range_sensor, seed, n_random=40,
                    pending=True):
    """Largest contact speed the chair loop reaches with worst-case and random demands."""
    prof = chair_profile(profile)
    plant = chair_plant(prof.params, timing)
    n = int(round(25.0 * timing.rate_hz))
    rng = np.random.default_rng(seed)
    v_max = prof.v_max
    dem = [np.full(n, v_max)]
    for t0 in range(0, n // 2, max(1, n // 40)):
        for off in (1, 3, 8):
            d = np.full(n, v_max)
            d[t0:t0 + off] = 0.0
            dem.append(d)
    for _ in range(n_random):  # random piecewise-constant demands, changing at any period
        k = rng.integers(2, 30)
        cuts = np.sort(rng.choice(np.arange(1, n), size=k, replace=False))
        levels = rng.uniform(-0.3, v_max, size=k + 1)
        levels[rng.random(k + 1) < 0.5] = v_max
        dem.append(np.repeat(levels, np.diff(np.r_[0, cuts, n])))
    eps = simulate_chair_many([ctrl], np.array(dem), plant, hold_steps=1,
                              latency_steps=timing.latency_steps, speed_sensor=speed_sensor,
                              range_sensor=range_sensor, rng=rng, pending=pending)
    return float(eps[0].impact_speed.max())


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(v_max=st.sampled_from([0.4, V_TOP, 0.715]), rate=st.sampled_from([5.0, 10.0, 20.0]),
       lat=st.integers(0, 2), noise=st.floats(0.0, 0.01), loss=st.integers(0, 3),
       seed=st.integers(0, 2**16),
       which=st.sampled_from(["certified", "certified, pending unknown", "RB"]))
def test_property_simulation_never_exceeds_the_certificate(v_max, rate, lat, noise, loss, seed,
                                                           which):
    # the certified law with the pending commands it sent (as the node runs it: the chair
    # loop hands them over, the certificate's default), or called without them
    prof = chair_profile(am.WheelchairParams(v_max=v_max))
    timing = ControlTiming(rate_hz=rate, latency_s=lat / rate)
    ss = SpeedSensor(noise_sd=noise / 2, truncate=True)
    rs = RangeSensor(noise_sd=noise, dropout=0.2 if loss else 0.0, invalid=0.05 if loss else 0.0,
                     truncate=True, max_loss_run=loss)
    known = which == "certified"
    if which.startswith("certified"):
        ctrl = ASC(certify_boundary(profile=prof, timing=timing, speed_sensor=ss,
                                    range_sensor=rs))
    else:
        ctrl = RB(v_top=v_max)
    c = certify(ctrl, profile=prof, timing=timing, speed_sensor=ss, range_sensor=rs,
                margins=False, price=False, pending="known" if known else "unknown")
    sim = _sim_max_impact(ctrl, prof, timing, ss, rs, seed, pending=known)
    assert sim <= c.worst_contact + 1e-12
    if which.startswith("certified"):
        assert c.safe


def test_worst_case_drivers_agree_with_the_certificate(toolkit, paper_maps):
    # both profiles; sensors that keep to the bounds certified (4 sd, at most 3 losses in a row)
    ss = SpeedSensor(truncate=True)
    rs = RangeSensor(truncate=True, max_loss_run=3)
    cases = [("paper", ASC(toolkit)), ("paper", ASC(asc_boundary(paper_maps, variant="paper"))),
             ("deployed", ASC(certify_boundary(PowerBoundary(0.85, 2.0, 0.715),
                                               profile="deployed")))]
    for prof, ctrl in cases:
        df = evaluate_on_chair({"c": ctrl}, drivers=("sweep", "full-stick", "re-press"),
                               profile=prof, n_episodes=2, horizon_s=15.0, speed_sensor=ss,
                               range_sensor=rs, seed=1)
        c = certify(ctrl, profile=prof, margins=False, price=False)
        assert df["impact_max_mps"].max() <= c.worst_contact + 1e-12
        if c.safe:
            assert (df["hit_rate_0.02"] == 0).all()


def test_constant_demand_sweep_on_the_chair_loop_has_no_contact_above_the_limit(toolkit):
    # the chair as it runs by default (Gaussian sensor noise, independent losses)
    df = evaluate_on_chair({"ASC": ASC(toolkit)}, drivers=("sweep", "full-stick"),
                           n_episodes=20, horizon_s=40.0, seed=2)
    levels = [float(d.split()[1]) for d in df["driver"] if d.startswith("constant")]
    assert levels[:3] == [0.05, 0.1, 0.15] and levels[-1] == pytest.approx(V_TOP, abs=1e-3)
    assert (df["impact_max_mps"] <= 0.02).all()
    assert (df.loc[df["driver"] != "constant 0.05 m/s", "stop_rate"] == 1.0).all()


def _adversarial_worst_contact(ctrl, profile, timing, n_steps=300):
    """Largest contact speed of the 1-D chair loop (written out here, independent of
    simulate_chair) at full stick, released at every period for 1..13 periods and re-pressed,
    and at constant demands in 0.05 m/s steps, with sensors at their certified bounds pushed
    the unsafe way: the speed read ``e_v`` low, the range ``e_r`` long and held for ``L``
    periods in every phase of the losses (invalid below r_min and above r_max)."""
    prof = chair_profile(profile)
    plant = chair_plant(prof.params, timing)
    cb = getattr(ctrl.boundary, "certified_boundary", None) or ctrl.boundary
    b = cb.bounds
    e_v, e_r, L = b.speed_error, b.range_error, b.loss_run
    v_max, lat = prof.v_max, timing.latency_steps
    rows = [np.full(n_steps, v_max)]
    for t0 in range(n_steps - 20):
        for off in (1, 2, 3, 5, 8, 13):
            d = np.full(n_steps, v_max)
            d[t0:t0 + off] = 0.0
            rows.append(d)
    rows += [np.full(n_steps, c) for c in np.arange(0.05, v_max, 0.05)]
    dem = np.array(rows)
    n = dem.shape[0]
    worst = 0.0
    for phase in range(L + 1):
        x, v = np.full(n, plant.x_lo), np.zeros(n)
        held = np.full(n, np.nan)
        queue = [np.zeros(n) for _ in range(lat)]
        for k in range(n_steps):
            r = plant.x_hi - x + e_r
            fresh = ((k + phase) % (L + 1) == 0) & (r >= b.r_min) & (r <= b.r_max)
            held = np.where(fresh, r, held)
            q = np.stack(queue, axis=-1) if lat else np.zeros((n, 0))
            u = np.asarray(ctrl.command_many(held, v - e_v, dem[:, k], 0.0, pending=q)[0])
            if lat:
                queue.append(u.copy())
                u = queue.pop(0)
            x = np.clip(x + v * plant.dt, plant.x_lo, plant.x_hi)
            v = np.clip(plant.sigma1 * v + plant.sigma2 * np.clip(u, plant.v_lo, plant.v_hi),
                        plant.v_lo, plant.v_hi)
            at = x >= plant.x_hi
            if at.any():
                worst = max(worst, float(v[at].max()))
    return worst


@pytest.fixture(scope="module")
def default_ascs():
    """The toolkit's default ASC (converged maps, certified boundary) for each profile."""
    return {p: ASC(asc_boundary(converged_maps("naughty", params=chair_profile(p).params),
                                profile=p)) for p in ("paper", "deployed")}


@pytest.mark.parametrize("profile", ["paper", "deployed"])
def test_default_toolkit_asc_is_certified_on_both_profiles(default_ascs, profile):
    # the regression: on the deployed profile the certificate of the pending law gave
    # 0.0635 m/s on its base grid and was not retried on a finer one (only bounds within 3x
    # the limit were); the law keeps the boundary (the theorem), so the bound must be within
    # the limit the boundary was built for
    c = certify(default_ascs[profile], profile=profile, margins=False, price=False)
    assert c.profile["name"] == profile and "pending" in c.law
    assert c.safe and c.worst_contact <= c.contact_limit == 0.02


def test_sampled_worst_case_on_the_deployed_profile_agrees_with_the_certificate(default_ascs):
    ctrl = default_ascs["deployed"]
    timing = ControlTiming()
    c = certify(ctrl, profile="deployed", timing=timing, margins=False, price=False)
    sampled = _adversarial_worst_contact(ctrl, "deployed", timing)
    # the adversary does touch the obstacle (no faster than B(0) = limit / 2 ...)
    assert 0 < sampled <= ctrl.boundary.certified_boundary.b0 + 1e-12
    # ... and never faster than the certified bound, which is not far above what it reaches
    assert sampled <= c.worst_contact + 1e-12 <= c.contact_limit + 1e-12
    assert c.worst_contact - sampled <= 0.5 * c.contact_limit


# ---------------------------------------------------------------- converged maps, cache


def test_converged_maps_are_cached_by_parameters(tmp_path, monkeypatch):
    monkeypatch.setenv("ASSISTME_STUDY_CACHE", str(tmp_path))
    a = converged_maps("expert", refine=2)
    files = list((tmp_path / "maps").glob("*.npz"))
    assert len(files) == 1

    def no_solver(*args, **kwargs):
        raise AssertionError("solved again instead of reading the cache")

    monkeypatch.setattr(MapPair, "from_solver", no_solver)
    b = converged_maps("expert", refine=2)
    np.testing.assert_array_equal(a.J_pen, b.J_pen)
    assert (a.driver, a.plant) == (b.driver, b.plant)
    monkeypatch.undo()
    monkeypatch.setenv("ASSISTME_STUDY_CACHE", str(tmp_path))
    converged_maps("expert", refine=2, beta=5.0)  # another parameter, another file
    assert len(list((tmp_path / "maps").glob("*.npz"))) == 2
    files[0].write_bytes(b"not an npz")           # a broken file is solved again
    c = converged_maps("expert", refine=2)
    np.testing.assert_array_equal(a.J_pen, c.J_pen)


def test_cache_folder_follows_the_environment(tmp_path, monkeypatch):
    from assistme_study.control.converged import cache_dir

    monkeypatch.delenv("ASSISTME_STUDY_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "assistme_study"
    monkeypatch.setenv("ASSISTME_STUDY_CACHE", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"


# ---------------------------------------------------------------- export


def test_controller_certify_writes_certificate_margins_and_a_header_with_the_law(tmp_path):
    from clirun import run_cli

    r = run_cli("controller", "--certify", "--out", str(tmp_path / "ctl"))
    assert r.returncode == 0, r.stderr
    assert "worst-case contact speed" in r.stdout and "margins" in r.stdout
    # the summary line says what the boundary's construction is and takes the verdict from
    # the certificate (it said "certified = True" beside a bound above the limit)
    assert "boundary = certified construction" in r.stdout and "certified = " not in r.stdout
    assert "within_limit = True" in r.stdout and "within the limit 0.02 m/s" in r.stdout
    cert = json.loads((tmp_path / "ctl" / "certificate.json").read_text())
    assert cert["safe"] is True and cert["profile"]["name"] == "paper"
    m = cert["margins"]
    assert m["speed_error_mps"] >= cert["sensor_bounds"]["speed_error_mps"]
    assert m["loss_run"] >= cert["sensor_bounds"]["loss_run"] and m["latency_s"] >= 0.1
    # the margins are what they say: safe at the value, not at "lost at" (independent reruns)
    ctrl = am.control.load_controller(tmp_path / "ctl" / "controller.json")
    bounds = ctrl.boundary.bounds
    plant = chair_plant()
    kw = {"v_max": V_TOP, "v_min": -0.357632}
    limit = cert["contact_limit_mps"]
    assert "pending" in cert["law"]  # the law certified: with the commands it sent
    for e, ok in ((m["speed_error_mps"], True), (m["speed_error_mps_lost_at"], False)):
        w = worst_case_contact(ctrl, plant, latency_steps=1, **kw, pending="known",
                               bounds=replace(bounds, speed_error=e)).worst_contact
        assert (w <= limit) is ok
    header = (tmp_path / "ctl" / "asc_boundary.h").read_text()
    assert "profile paper" in header and "Margins" in header and "ASC_command" in header
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on this machine")
    # the C law gives the Python law's commands, with the pending command and without (NULL)
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 1.2, 400)
    v = rng.uniform(-0.3, 0.55, 400)
    vd = rng.uniform(-0.2, 0.6, 400)
    q = rng.uniform(-0.4, 0.6, 400)
    src = tmp_path / "t.c"
    data = ",".join(f"{float(a)!r},{float(b)!r},{float(c)!r},{float(e)!r}"
                    for a, b, c, e in zip(s, v, vd, q, strict=True))
    src.write_text('#include <stdio.h>\n#include "asc_boundary.h"\n'
                   f"static const double D[] = {{{data}}};\n"
                   "int main(void) { int i; for (i = 0; i < 400; ++i) "
                   'printf("%.17g %.17g\\n", ASC_command(D[4*i], 1, D[4*i+1], D[4*i+2], '
                   "&D[4*i+3]), ASC_command(D[4*i], 1, D[4*i+1], D[4*i+2], 0)); "
                   "return 0; }\n")
    exe = tmp_path / "t"
    r = subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-pedantic", str(src), "-I",
                        str(tmp_path / "ctl"), "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = np.array([float(x) for x in subprocess.run([str(exe)], capture_output=True,
                                                     text=True).stdout.split()]).reshape(-1, 2)
    np.testing.assert_allclose(got[:, 0], ctrl.command_many(s, v, vd, pending=q[:, None])[0],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[:, 1], ctrl.command_many(s, v, vd)[0], rtol=0, atol=1e-12)


def test_price_line_says_where_the_full_stick_run_ends(paper_maps):
    """The paper variant's full-stick run ends against the obstacle (gap 0): the price line
    says so instead of 'at rest 0 m from it'; a controller that stops short says at rest
    where."""
    from assistme_study.control.certificate import price_of

    paper = am.ASC(asc_boundary(paper_maps, variant="paper"))
    p = price_of(paper)
    assert p["rest_gap_m"] == 0.0
    line = next(x for x in am.certify(paper).lines() if x.startswith("price"))
    assert line.endswith("at full stick it reaches the obstacle") and "at rest" not in line
    cert = am.certify(am.ASC(asc_boundary(am.converged_maps("naughty"))))
    gap = cert.price["rest_gap_m"]
    assert gap > 0.05
    line = next(x for x in cert.lines() if x.startswith("price"))
    assert line.endswith(f"at rest {gap:.3g} m from it")


def test_maps_of_another_chair_than_the_profile_are_refused_naming_both(paper_maps):
    """Paper-grid maps (0.536 m/s) with the deployed profile (0.715 m/s) failed deep in the
    recursion ('too steep for the hold bound'); the refusal names both top speeds."""
    from assistme_study.control.certified import chair_profile

    dep = chair_profile("deployed")
    assert dep.v_max == pytest.approx(0.715, abs=1e-9)           # the issue: 0.715 m/s
    with pytest.raises(ParameterError, match=r"top speed of 0\.536.* m/s, the profile's is "
                                             r"0\.715.* m/s"):
        asc_boundary(paper_maps, profile="deployed")
    assert asc_boundary(paper_maps, profile="paper").certified_boundary is not None
