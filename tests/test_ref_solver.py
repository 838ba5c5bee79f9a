"""The solver against an independent implementation of the spec (``spec_reference``).

Policies, not only J: the returned policy (and the CSV's ``u`` column) must be the spec's
greedy control with its tie rule (relative 1e-12, then the smallest |u|, then the lowest u)
on the map's own J, and J must be the fixed point of the spec's Bellman equation. β ≠ 10 and
user-defined drivers are checked against a value iteration written from the spec. Every test
runs on the NumPy reference backend and, when it is installed, on the compiled kernels, so a
machine without a C compiler still checks the reference path (issue 11 §7).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pandas as pd
import pytest
import spec_reference as ref
from clirun import run_cli

from assistme_study.solver import (
    PAPER_DRIVERS,
    DriverModel,
    WheelchairParams,
    _fast,
    solve,
    solve_all,
)

BACKENDS = [
    "numpy",
    pytest.param("c", marks=pytest.mark.skipif(not _fast.available(), reason=_fast.status())),
]

# spec §4: the driver models, transcribed (values of v_d in m/s, probabilities)
SPEC_DRIVERS = {
    "expert": ([0.15, 0.30], [0.5, 0.5]),
    "blind": ([-0.30, -0.15, 0.0, 0.15, 0.30, 0.45], [1 / 6] * 6),
    "naughty": ([0.15, 0.30], [0.2, 0.8]),
}
# spec §6: mean J over the 4,315 non-terminal states and J(0, 0), seconds (three decimals)
SPEC_TABLE = {
    ("expert", False): (6.291, 9.250), ("blind", False): (8.570, 12.484),
    ("naughty", False): (9.083, 12.125), ("expert", True): (18.558, 21.489),
    ("blind", True): (26.852, 30.639), ("naughty", True): (50.033, 52.807),
}

PAPER = WheelchairParams()
GRID = ref.grid(PAPER)
#: A small grid to check by hand: the obstacle 0.1 m away (bumpers at 0 and 0.1 m) gives
#: 6 positions x 0..5·Δx and speeds -5..+5·Δv bounded by (x_hi - x_lo)/Δt (spec §3).
SMALL = WheelchairParams(range_max=0.1, bumper_margin=0.0)
#: A user-defined driver (spec §4: "any values with probabilities summing to 1").
CUSTOM_SPEC = ([0.0, 0.15, 0.30], [0.3, 0.3, 0.4])
CUSTOM = DriverModel("cautious", *CUSTOM_SPEC)


@cache
def reference(driver: str, penalty: bool, beta: float = 10.0) -> ref.RefMap:
    """The spec's value iteration on the paper grid (cached: both backends compare to it)."""
    values, probs = SPEC_DRIVERS[driver] if driver in SPEC_DRIVERS else CUSTOM_SPEC
    return ref.value_iteration(GRID, values, probs, penalty=penalty, beta=beta)


@pytest.fixture(scope="module", params=BACKENDS)
def maps(request):
    return solve_all(backend=request.param)


def test_reference_grid_is_the_spec_grid():
    # spec §1, §3: sigma1 ~ 0.543546, sigma2 ~ 0.435560, 166 x 26 states, 6 controls
    assert GRID.s1 == pytest.approx(0.543546, abs=5e-7)
    assert GRID.s2 == pytest.approx(0.435560, abs=5e-7)
    assert GRID.shape == (26, 166)
    np.testing.assert_allclose(GRID.u, [-0.30, -0.15, 0.0, 0.15, 0.30, 0.45], atol=1e-15)
    assert GRID.v[GRID.j_zero] == 0.0


def test_small_grid_by_hand():
    g = ref.grid(SMALL)
    dv = g.s1 * 0.15 * g.s2  # spec §3
    assert g.x.size == int(0.1 // (dv * 0.5)) + 1 == 6
    assert g.v.size == 11  # |v| <= 5·Δx / Δt = 5·Δv
    # one hand-computed successor: from (0, 0) a request of 0.30 m/s is clipped by the
    # power module to v_hi = 5·Δv (spec §2, inner clip); the speed becomes σ2·5·Δv =
    # 2.18·Δv, snapped to 2·Δv, and x stays at 0 (it moves with the previous speed)
    x1, v1 = ref.step(g, 0.0, 0.0, 0.30)
    assert x1 == 0.0
    assert v1 == pytest.approx(0.435560 * 5 * dv, rel=1e-6)
    assert round(v1 / g.dv) == 2


def _assert_policy_is_spec_greedy(m, values, probs, du=None):
    """The map's policy equals the spec's greedy step on the map's own J; J is its fixed
    point (Bellman residual) to 1e-9 s."""
    g = ref.grid(m.params, du=du)
    assert m.J.shape == g.shape and np.allclose(m.x, g.x) and np.allclose(m.v, g.v)
    expected = ref.greedy_policy(g, values, probs, m.penalty, m.beta, m.J)
    wrong = np.argwhere(m.policy != expected)
    assert wrong.size == 0, (
        f"{len(wrong)} of {m.policy.size} controls differ from the spec's greedy step, e.g. "
        f"(v, x) = {[(m.v[j], m.x[i]) for j, i in wrong[:3]]}: "
        f"{[m.policy[j, i] for j, i in wrong[:3]]} vs {[expected[j, i] for j, i in wrong[:3]]}")
    succ = ref.successors(g, values)
    Q = ref.q_values(g, succ, probs, ref.stage_cost(g, m.penalty, m.beta), m.J)
    bellman = Q.min(axis=0).reshape(g.shape)
    term = ref.terminal_mask(g)
    np.testing.assert_allclose(bellman[~term], m.J[~term], rtol=1e-11, atol=1e-9)


@pytest.mark.parametrize("key", list(SPEC_TABLE))
def test_paper_map_policy_is_the_spec_greedy_step(maps, key):
    driver, penalty = key
    m = maps[key]
    assert m.excluded_states == 0
    _assert_policy_is_spec_greedy(m, *SPEC_DRIVERS[driver])


def test_ties_are_common_so_the_tie_rule_matters(maps):
    # why the policy test above has teeth: on the expert map without penalty most states
    # have several controls within 1e-12 of the minimum, and the reversed rule (largest
    # |u|, then the highest u) would change thousands of controls with J unchanged
    m = maps[("expert", False)]
    Q = ref.q_values(GRID, ref.successors(GRID, SPEC_DRIVERS["expert"][0]),
                     SPEC_DRIVERS["expert"][1], ref.stage_cost(GRID, False, 10.0), m.J)
    qmin = Q.min(axis=0)
    tie = Q <= qmin + ref.TIE_RTOL * np.abs(qmin)
    last = np.full(Q.shape[1], -1)
    for a in ref.preference(GRID.u):  # the last preferred control among the ties
        last = np.where(tie[a], a, last)
    reversed_rule = GRID.u[last].reshape(GRID.shape)
    reversed_rule[ref.terminal_mask(GRID)] = 0.0
    assert (tie.sum(axis=0) > 1).sum() > 1000
    assert (reversed_rule != m.policy).sum() > 1000


@pytest.mark.parametrize("backend", BACKENDS)
def test_refined_map_is_the_spec_fixed_point(backend):
    # refinement 2 (Δu = 0.075 m/s), the blind driver's support refined with the grid: the
    # uniform distribution over the 12 refined controls; the terminal state the single cell
    m = solve("blind", penalty=False, refine=2, refine_support=True, backend=backend)
    g = ref.grid(PAPER, du=PAPER.du / 2)
    assert m.J.shape == g.shape == (51, 331)
    _assert_policy_is_spec_greedy(m, list(g.u), [1 / g.u.size] * g.u.size, du=g.du)


@pytest.mark.parametrize("key", list(SPEC_TABLE))
def test_paper_map_J_equals_reference_value_iteration(maps, key):
    # replaces the former "full-precision values of this implementation": an independent
    # value iteration written from the spec, and the spec's table to its three decimals
    driver, penalty = key
    r = reference(driver, penalty)
    m = maps[key]
    np.testing.assert_allclose(m.J, r.J, rtol=1e-10, atol=1e-9)
    np.testing.assert_array_equal(m.policy, r.policy)
    mean_j, j00 = SPEC_TABLE[key]
    solved = ~ref.terminal_mask(GRID)
    assert abs(r.J[solved].mean() - mean_j) < 5e-4
    assert abs(r.J[GRID.j_zero, 0] - j00) < 5e-4


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("driver", "penalty"), [("expert", True), ("blind", False),
                                                 ("naughty", True)])
def test_small_grid_against_reference(backend, driver, penalty):
    g = ref.grid(SMALL)
    r = ref.value_iteration(g, *SPEC_DRIVERS[driver], penalty=penalty)
    m = solve(driver, penalty=penalty, params=SMALL, backend=backend)
    assert m.J.shape == (11, 6)
    np.testing.assert_allclose(m.J, r.J, rtol=1e-10, atol=1e-10)
    np.testing.assert_array_equal(m.policy, r.policy)


# -- beta and user-defined drivers ------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("driver", "beta"), [("expert", 0.5), ("naughty", 3.0),
                                              ("blind", 25.0), ("cautious", 3.0)])
def test_beta_and_custom_driver_against_reference(backend, driver, beta):
    dist = CUSTOM if driver == "cautious" else driver
    spec_dist = CUSTOM_SPEC if driver == "cautious" else SPEC_DRIVERS[driver]
    m = solve(dist, penalty=True, beta=beta, backend=backend)
    r = reference(driver, True, beta)
    assert m.beta == beta and m.excluded_states == 0
    np.testing.assert_allclose(m.J, r.J, rtol=1e-10, atol=1e-9)
    np.testing.assert_array_equal(m.policy, r.policy)
    _assert_policy_is_spec_greedy(m, *spec_dist)


@pytest.mark.parametrize("backend", BACKENDS)
def test_custom_driver_without_penalty_against_reference(backend):
    m = solve(CUSTOM, penalty=False, backend=backend)
    r = reference("cautious", False)
    np.testing.assert_allclose(m.J, r.J, rtol=1e-10, atol=1e-9)
    np.testing.assert_array_equal(m.policy, r.policy)


def test_beta_changes_the_map_where_the_spec_says():
    # property behind the numbers: only the unsafe stage cost depends on beta, so the map
    # with beta = 1 equals the map without penalty, and J grows with beta
    m1 = solve("expert", penalty=True, beta=1.0)
    m0 = solve("expert", penalty=False)
    np.testing.assert_allclose(m1.J, m0.J, rtol=1e-12, atol=1e-12)
    m3, m25 = solve("expert", penalty=True, beta=3.0), solve("expert", penalty=True, beta=25.0)
    assert np.all(m25.J >= m3.J - 1e-9) and m25.mean_J > m3.mean_J + 1.0


# -- through the command line -----------------------------------------------------------
def _cli(*args, cwd):
    return run_cli(*args, cwd=cwd)


def test_cli_solve_beta_csv_against_reference(tmp_path):
    # `solve --beta 3` writes both maps of the driver; each CSV's J and u columns must be
    # the spec's (the u column the greedy step with the tie rule)
    out = tmp_path / "maps"
    r = _cli("solve", "--driver", "naughty", "--beta", "3", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for penalty, name in [(True, "naughty_penalty_r1"), (False, "naughty_nopenalty_r1")]:
        df = pd.read_csv(out / f"{name}.csv")
        expected = reference("naughty", penalty, 3.0 if penalty else 10.0)
        # the CSV is v-major: row j·n_x + i is (x_i, v_j)
        np.testing.assert_allclose(df["x"].to_numpy().reshape(GRID.shape)[0], GRID.x,
                                   atol=1e-12)
        np.testing.assert_allclose(df["v"].to_numpy().reshape(GRID.shape)[:, 0], GRID.v,
                                   atol=1e-12)
        np.testing.assert_allclose(df["J"].to_numpy(), expected.J.ravel(), rtol=1e-10,
                                   atol=1e-9)
        np.testing.assert_array_equal(df["u"].to_numpy(), expected.policy.ravel())
        J = df["J"].to_numpy().reshape(GRID.shape)
        greedy = ref.greedy_policy(GRID, *SPEC_DRIVERS["naughty"], penalty, 3.0, J)
        np.testing.assert_array_equal(df["u"].to_numpy(), greedy.ravel())
    summary = pd.read_csv(out / "summary.csv")
    assert summary["beta"].tolist() == [3.0, 3.0]


def test_cli_controller_accepts_beta(tmp_path):
    # light check (the controller command is being reworked): beta reaches the command,
    # which succeeds and writes its files
    out = tmp_path / "ctl"
    r = _cli("controller", "--driver", "naughty", "--beta", "3", "--out", str(out),
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert out.is_dir() and any(out.iterdir())


@pytest.mark.parametrize("driver", PAPER_DRIVERS)
def test_spec_driver_transcription_matches_package(driver):
    # guards the transcription above (spec §4) against a typo on either side
    from assistme_study.solver import DRIVERS

    values, probs = SPEC_DRIVERS[driver]
    np.testing.assert_allclose(DRIVERS[driver].values, values, atol=1e-15)
    np.testing.assert_allclose(DRIVERS[driver].probabilities, probs, atol=1e-15)
