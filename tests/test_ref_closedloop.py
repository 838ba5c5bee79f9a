"""The MDP-step closed loop against the spec's §2 equations.

``simulate_episodes`` must move x with the *previous* speed and v by the first-order
response to the clipped request (spec §2):

    x_{k+1} = clip(x_k + v_k·Δt, x_lo, x_hi)
    v_{k+1} = clip(σ1·v_k + σ2·clip(v_r,k, v_lo, v_hi), v_lo, v_hi).

The simulator reports only outcomes, so the states it visits are read from the controller:
a recording wrapper logs the (distance, speed) each call receives and passes the call on to
NA, RB or ASC. The reference trajectories are computed here, from the spec, with
σ1, σ2 and the limits recomputed by ``spec_reference`` (not read from the plant).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import spec_reference as ref

from assistme_study.control import ASC, NA, RB, PlantParams, PowerBoundary, simulate_episodes
from assistme_study.control.closedloop import closed_loop
from assistme_study.solver import WheelchairParams

PAPER = WheelchairParams()
G = ref.grid(PAPER)
S1, S2, DT = G.s1, G.s2, PAPER.dt
V_LO, V_HI = float(G.v[0]), float(G.v[-1])


def _plant(x_hi: float | None = None) -> PlantParams:
    p = PlantParams.from_solver(PAPER)
    if x_hi is None:
        return p
    return PlantParams(sigma1=p.sigma1, sigma2=p.sigma2, dt=p.dt, x_lo=0.0, x_hi=x_hi,
                       v_lo=p.v_lo, v_hi=p.v_hi, v_max=p.v_max)


def _controllers():
    v_top = PAPER.v_max
    return {
        "NA": NA(),
        "RB": RB(),
        # the authors' deployed closed form: v_max·(s/0.85)² (spec §7)
        "ASC": ASC(boundary=PowerBoundary(delta_s=0.85, exponent=2.0, v_top=v_top)),
    }


class Recorder:
    """Pass-through wrapper that logs what the controller is given at each step."""

    def __init__(self, inner):
        self.inner = inner
        self.name = getattr(inner, "name", "rec")
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def command_many(self, distance, v, v_d, omega_d=0.0):
        v_r, w_r = self.inner.command_many(distance, v, v_d, omega_d)
        self.calls.append(tuple(np.array(a, dtype=float, copy=True)
                                for a in np.broadcast_arrays(distance, v, v_d, v_r)))
        return v_r, w_r

    def command(self, obs):  # pragma: no cover - protocol completeness
        return self.inner.command(obs)


def _command(ctrl, s, v, w) -> np.ndarray:
    v_r, _ = ctrl.command_many(np.asarray(s, float), np.asarray(v, float),
                               np.asarray(w, float), 0.0)
    return np.asarray(v_r, dtype=float)


def reference_episodes(ctrl, demands, x_lo, x_hi, *, v_tol, stop_distance):
    """A tiny independent simulation of spec §2 with the simulator's event definitions:
    hit = first state at x_hi with v > v_tol; stopped = first state with |v| <= v_tol within
    ``stop_distance`` of the obstacle. Returns the visited states too."""
    d = np.asarray(demands, dtype=float)
    n, steps = d.shape
    x, v = np.full(n, x_lo), np.zeros(n)
    t_hit, t_stop = np.full(n, np.nan), np.full(n, np.nan)
    states = []
    for k in range(steps):
        states.append((x_hi - x, v.copy()))
        req = np.clip(_command(ctrl, x_hi - x, v, d[:, k]), V_LO, V_HI)
        x, v = np.clip(x + v * DT, x_lo, x_hi), np.clip(S1 * v + S2 * req, V_LO, V_HI)
        t = (k + 1) * DT
        hit = (x >= x_hi) & (v > v_tol) & np.isnan(t_hit)
        t_hit[hit] = t
        stop = (np.abs(v) <= v_tol) & (x_hi - x <= stop_distance) & np.isnan(t_stop)
        t_stop[stop] = t
    return t_hit, t_stop, states


def test_plant_from_solver_is_the_spec_plant():
    p = _plant()
    assert (p.sigma1, p.sigma2, p.dt) == (pytest.approx(S1, rel=1e-14),
                                          pytest.approx(S2, rel=1e-14), DT)
    assert p.x_lo == pytest.approx(G.x[0], abs=1e-12)
    assert p.x_hi == pytest.approx(G.x[-1], abs=1e-12)
    assert (p.v_lo, p.v_hi) == (pytest.approx(V_LO, abs=1e-12), pytest.approx(V_HI, abs=1e-12))


def test_na_trajectory_is_the_closed_form_geometric_response():
    # NA with a constant demand w from rest: v_k = w·σ2·(1 - σ1^k)/(1 - σ1) and
    # x_k = Δt·Σ_{i<k} v_i = Δt·w·σ2/(1 - σ1)·(k - (1 - σ1^k)/(1 - σ1)) (no clipping:
    # w·σ2/(1 - σ1) = 0.286 m/s < v_hi, and 8 steps stay far from the obstacle)
    w, steps = 0.30, 8
    plant = _plant()
    rec = Recorder(NA())
    simulate_episodes(rec, np.full((1, steps), w), plant)
    k = np.arange(steps)
    v_k = w * S2 * (1 - S1**k) / (1 - S1)
    x_k = DT * w * S2 / (1 - S1) * (k - (1 - S1**k) / (1 - S1))
    got_s = np.array([c[0][0] for c in rec.calls])
    got_v = np.array([c[1][0] for c in rec.calls])
    np.testing.assert_allclose(got_v, v_k, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(plant.x_hi - got_s, x_k, rtol=1e-12, atol=1e-12)
    # by hand: after one step x is still 0 (it moves with the previous speed, 0) and
    # v = σ2·w = 0.130668 m/s; after two, x = 0.5·0.130668 m
    assert got_s[1] == pytest.approx(plant.x_hi, abs=1e-15)
    assert got_v[1] == pytest.approx(0.435560 * 0.30, abs=1e-6)
    assert plant.x_hi - got_s[2] == pytest.approx(0.5 * 0.435560 * 0.30, abs=1e-6)


@pytest.mark.parametrize("name", ["NA", "RB", "ASC"])
def test_one_step_and_short_trajectory_follow_spec_equations(name):
    # a short circuit (0.40 m to the obstacle) so that RB and ASC limit from the start;
    # demands varied, including a backward one
    x_hi = 0.40
    ctrl = _controllers()[name]
    demands = np.array([[0.30, 0.30, 0.45, 0.15, -0.30, 0.30, 0.30, 0.45, 0.30, 0.30]])
    rec = Recorder(ctrl)
    simulate_episodes(rec, demands, _plant(x_hi))
    # one step by hand from rest at x = 0: the command c0 depends on (s, v) = (x_hi, 0);
    # then x1 = 0 + 0·Δt and v1 = σ2·clip(c0)
    c0 = float(_command(ctrl, [x_hi], [0.0], [0.30])[0])
    assert rec.calls[1][0][0] == pytest.approx(x_hi, abs=1e-15)
    assert rec.calls[1][1][0] == pytest.approx(S2 * min(max(c0, V_LO), V_HI), rel=1e-13)
    # the whole trajectory, step by step with spec_reference.step
    x, v = 0.0, 0.0
    gs = ref.RefGrid(S1, S2, DT, G.du, G.dv, G.dx, np.array([0.0, x_hi]), G.v, G.u)
    limited = 0
    for k, call in enumerate(rec.calls):
        s_got, v_got, vd_got, vr_got = (float(a[0]) for a in call)
        assert s_got == pytest.approx(x_hi - x, abs=1e-12), f"step {k}: distance"
        assert v_got == pytest.approx(v, abs=1e-13), f"step {k}: speed"
        assert vd_got == demands[0, k]
        c = float(_command(ctrl, [x_hi - x], [v], [demands[0, k]])[0])
        assert vr_got == pytest.approx(c, abs=1e-15)
        limited += c < demands[0, k] - 1e-12
        x, v = ref.step(gs, x, v, c)
    if name != "NA":
        assert limited > 0  # the limiter acted: the trajectory differs from NA's


@pytest.mark.parametrize("name", ["NA", "RB", "ASC"])
@pytest.mark.parametrize("driver", ["expert", "blind"])
def test_hit_and_stop_against_tiny_independent_simulation(name, driver):
    from assistme_study.solver import DRIVERS

    d = DRIVERS[driver]
    rng = np.random.default_rng(11)
    demands = rng.choice(d.values, size=(150, 100), p=d.probabilities)
    ctrl = _controllers()[name]
    plant = _plant()
    hit, t_hit, stopped, t_stop = simulate_episodes(ctrl, demands, plant, v_tol=0.02,
                                                    stop_distance=0.3)
    r_hit, r_stop, _ = reference_episodes(ctrl, demands, plant.x_lo, plant.x_hi,
                                          v_tol=0.02, stop_distance=0.3)
    np.testing.assert_array_equal(hit, ~np.isnan(r_hit))
    np.testing.assert_array_equal(stopped, ~np.isnan(r_stop))
    np.testing.assert_allclose(t_hit, r_hit, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t_stop, r_stop, rtol=0, atol=1e-12)


def test_outcomes_are_informative():
    # the comparisons above are not trivially all-hit or all-stop: NA with the expert (who
    # never demands 0) always hits; the blind driver sometimes stops
    from assistme_study.solver import DRIVERS

    plant = _plant()
    rng = np.random.default_rng(11)
    exp = rng.choice(DRIVERS["expert"].values, size=(150, 100),
                     p=DRIVERS["expert"].probabilities)
    assert simulate_episodes(NA(), exp, plant)[0].all()
    blind = DRIVERS["blind"]
    dem = np.random.default_rng(11).choice(blind.values, size=(150, 100), p=blind.probabilities)
    hit, _, stopped, _ = simulate_episodes(NA(), dem, plant)
    assert 0 < hit.mean() < 1 and stopped.any()


def test_closed_loop_rates_against_tiny_independent_simulation():
    # closed_loop draws each driver's demands with default_rng([seed, driver index])
    from assistme_study.solver import DRIVERS

    plant = _plant()
    ctrls = _controllers()
    res = closed_loop(ctrls, ["expert", "blind"], plant=plant, n_episodes=120,
                      horizon_s=30.0, seed=4)
    n_steps = int(round(30.0 / DT))
    for r in res:
        i = ["expert", "blind"].index(r.driver)
        d = DRIVERS[r.driver]
        demands = np.random.default_rng([4, i]).choice(d.values, size=(120, n_steps),
                                                       p=d.probabilities)
        t_hit, t_stop, _ = reference_episodes(ctrls[r.controller], demands, plant.x_lo,
                                              plant.x_hi, v_tol=0.02, stop_distance=0.3)
        s = r.summary()
        assert s["hit_rate"] == pytest.approx(np.mean(~np.isnan(t_hit)), abs=0)
        assert s["stop_rate"] == pytest.approx(np.mean(~np.isnan(t_stop)), abs=0)
        tts = t_stop[~np.isnan(t_stop)]
        if tts.size:
            assert s["mean_time_to_stop_s"] == pytest.approx(tts.mean(), rel=1e-12)
        else:
            assert math.isnan(s["mean_time_to_stop_s"])
