"""Tests of assistme_study.solver: the spec's numbers, the algorithms, the interfaces."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from assistme_study.errors import ConvergenceWarning, ParameterError, SolverError
from assistme_study.solver import (
    DRIVERS,
    CostMap,
    DriverModel,
    TerminalSet,
    WheelchairParams,
    build_model,
    make_grid,
    reachability,
    solve,
    solve_all,
)
from assistme_study.solver.iterate import greedy


@pytest.fixture(scope="module")
def maps():
    """The paper's six maps (policy iteration)."""
    return solve_all()


# spec model.md §6: mean J over the 4,315 non-terminal states and J(0, 0), seconds
# (two independent implementations, PI and VI agreeing to 1e-12, plus Monte Carlo)
SPEC_TABLE = [
    ("expert", False, 6.291, 9.250),
    ("blind", False, 8.570, 12.484),
    ("naughty", False, 9.083, 12.125),
    ("expert", True, 18.558, 21.489),
    ("blind", True, 26.852, 30.639),
    ("naughty", True, 50.033, 52.807),
]

# Beyond the table's three decimals, J and the policies of the six maps are compared with
# an independent value iteration written from the spec in tests/test_ref_solver.py
# (tests/spec_reference.py), not with values of this implementation.


# -- model and grid ---------------------------------------------------------------------
def test_sigmas_derived_from_parameters():
    p = WheelchairParams()
    assert p.sigma1 == pytest.approx(0.543546, abs=5e-7)  # spec §1
    assert p.sigma2 == pytest.approx(0.435560, abs=5e-7)  # spec §1


def test_sigmas_depend_on_dt_and_kp():
    base, other = WheelchairParams(), WheelchairParams(dt=0.25, k_p=0.3)
    assert other.sigma1 != base.sigma1
    assert other.sigma2 != base.sigma2


def test_paper_grid_sizes():
    g = make_grid()
    assert (g.n_x, g.n_v, g.n_u, g.n_states) == (166, 26, 6, 4316)
    np.testing.assert_allclose(g.u, [-0.30, -0.15, 0.0, 0.15, 0.30, 0.45], atol=1e-15)
    assert g.dv == pytest.approx(0.0355121, abs=1e-7)
    assert g.x_hi == pytest.approx(2.92974, abs=1e-5)
    assert g.v_lo == pytest.approx(-0.355121, abs=1e-6)
    assert g.v_hi == pytest.approx(0.532681, abs=1e-6)
    assert g.v[g.j_zero] == 0.0


def test_refined_grid_divides_steps():
    g1, g8 = make_grid(), make_grid(refine=8)
    assert g8.du == pytest.approx(g1.du / 8)
    assert g8.dx == pytest.approx(g1.dx / 8)
    assert g8.n_u == 48
    assert 265_000 < g8.n_states < 267_000  # issue 3 §4: about 266,000 states


@pytest.mark.parametrize("refine", [0, -1, 1.5, "2", True])
def test_bad_refine_raises(refine):
    with pytest.raises(ParameterError, match="refine"):
        make_grid(refine=refine)


def test_deterministic_sanity_time():
    # paper, "Cost per stage with penalty": 5.24 s for d_max = 2.83 m at v_max = 0.54 m/s;
    # the parameters round to the paper's d_max and v_max, and unrounded give 5.29 s
    p = WheelchairParams()
    assert (round(p.range_max, 2), round(p.v_max, 2)) == (2.84, 0.54)
    assert p.range_max == pytest.approx(2.83, abs=0.01)  # spec §1: paper d_max = 2.83 m
    assert (p.range_max / p.v_max) == pytest.approx(5.29, abs=0.01)


# -- the spec's numbers -----------------------------------------------------------------
@pytest.mark.parametrize(("driver", "penalty", "mean_j", "j00"), SPEC_TABLE)
def test_spec_table(maps, driver, penalty, mean_j, j00):
    m = maps[(driver, penalty)]
    assert int(m.solved_mask.sum()) == 4315
    assert abs(m.mean_J - mean_j) < 5e-4
    assert abs(m.J00 - j00) < 5e-4


def test_no_unreachable_state_at_paper_setting(maps):
    assert all(m.excluded_states == 0 for m in maps.values())


def test_evaluation_residual_below_1e12(maps):
    assert all(m.residual < 1e-12 for m in maps.values())


def test_penalty_maps_exceed_twice_deterministic_time(maps):
    # paper: with penalty the values are at least about twice 5.24 s (mean over states)
    assert all(maps[(d, True)].mean_J > 2 * 5.24 * 0.9 for d in ("expert", "blind", "naughty"))


@pytest.mark.parametrize("driver", ["expert", "blind", "naughty"])
def test_penalty_surges_in_unsafe_areas(maps, driver):
    # paper: J surges near (x_hi, v > 0) and (x_lo, v < 0); elsewhere the penalty adds
    # a nearly uniform offset. One penalised stage costs (beta - 1)·dt = 4.5 s extra.
    pen, nopen = maps[(driver, True)], maps[(driver, False)]
    excess = pen.J - nopen.J - np.median((pen.J - nopen.J)[pen.solved_mask])
    one_stage = (pen.beta - 1) * pen.params.dt
    front = excess[pen.v > 0, -1]
    back = excess[pen.v < 0, 0]
    interior = excess[:, 10:-10]
    assert front.mean() > 0.8 * one_stage
    assert back.mean() > 0.8 * one_stage
    assert np.abs(interior).mean() < 0.25 * one_stage


def test_driver_ordering_is_not_the_papers(maps):
    # spec §6: expert fastest, naughty child slowest with the published definitions
    means = {d: maps[(d, False)].mean_J for d in ("expert", "blind", "naughty")}
    assert sorted(means, key=means.get) == ["expert", "blind", "naughty"]


# -- algorithms -------------------------------------------------------------------------
@pytest.mark.parametrize(("driver", "penalty"), [("expert", True), ("blind", False),
                                                 ("naughty", True)])
def test_value_iteration_matches_policy_iteration(maps, driver, penalty):
    vi = solve(driver, penalty=penalty, method="value")
    pi = maps[(driver, penalty)]
    np.testing.assert_allclose(vi.J, pi.J, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(vi.policy, pi.policy)


def test_policy_iteration_trace(maps):
    m = maps[("naughty", True)]
    assert m.iterations == len(m.trace)
    assert m.trace[-1]["changed"] == 0
    means = [t["mean_J"] for t in m.trace]
    assert all(a >= b - 1e-9 for a, b in zip(means, means[1:], strict=False))  # monotone


def test_pi_iteration_limit_warns():
    with pytest.warns(ConvergenceWarning, match="max_iter"):
        m = solve("expert", penalty=True, max_iter=2)
    assert not m.converged


def test_vi_iteration_limit_warns():
    with pytest.warns(ConvergenceWarning, match="max_iter"):
        solve("expert", penalty=False, method="value", max_iter=5)


def _rollouts(m: CostMap, starts, n, rng):
    """Simulate the map's policy with the model's dynamics; return times to termination."""
    grid = make_grid(m.params, m.refine)
    model = build_model(grid, m.driver, penalty=m.penalty, beta=m.beta, terminal=m.terminal)
    pol_idx = np.rint((m.policy - grid.u[0]) / grid.du).astype(int)
    j = np.repeat(starts[:, 0], n)
    i = np.repeat(starts[:, 1], n)
    cost = np.zeros(j.size)
    alive = ~model.terminal_mask[j, i]
    for _ in range(5000):
        if not alive.any():
            break
        ja, ia = j[alive], i[alive]
        cost[alive] += model.cost[ja, ia]
        k = rng.choice(m.driver.values.size, size=ja.size, p=m.driver.probabilities)
        c = model.c_index[pol_idx[ja, ia], k]
        j[alive], i[alive] = model.V_next[ja, c], model.X[ja, ia]
        alive[alive] = ~model.terminal_mask[j[alive], i[alive]]
    assert not alive.any()
    return cost.reshape(len(starts), n)


@pytest.mark.parametrize(("driver", "penalty"), [("blind", False), ("naughty", True)])
def test_monte_carlo_rollouts_agree_with_J(maps, driver, penalty):
    m = maps[(driver, penalty)]
    rng = np.random.default_rng(20240603)
    cand = np.argwhere(m.solved_mask)
    starts = cand[rng.choice(len(cand), size=12, replace=False)]
    costs = _rollouts(m, starts, 2000, rng)
    se = costs.std(axis=1, ddof=1) / math.sqrt(costs.shape[1])
    target = m.J[starts[:, 0], starts[:, 1]]
    assert np.all(np.abs(costs.mean(axis=1) - target) <= 3 * se + 1e-12)


def test_tie_rule_prefers_smallest_abs_u_then_lowest():
    u = np.array([-0.30, -0.15, 0.0, 0.15, 0.30, 0.45])
    pref = np.lexsort((u, np.abs(u)))
    Q = np.array([[1.0], [2.0], [3.0], [2.0 * (1 + 5e-13)], [1.0 * (1 + 5e-13)], [1.0]])
    assert u[greedy(Q, pref)[0]] == -0.30  # 0.30, -0.30 tie: same |u|, lowest u
    Q2 = np.array([[5.0], [2.0], [3.0], [2.0 * (1 - 5e-13)], [9.0], [9.0]])
    assert u[greedy(Q2, pref)[0]] == -0.15  # ±0.15 tie within 1e-12 (0.15 is lower): lowest u
    Q3 = np.array([[5.0], [2.0], [2.0], [2.0], [9.0], [9.0]])
    assert u[greedy(Q3, pref)[0]] == 0.0  # smallest |u|


def test_tie_beyond_tolerance_is_not_a_tie():
    u = np.array([0.0, 0.15])
    pref = np.lexsort((u, np.abs(u)))
    Q = np.array([[1.0 + 1e-10], [1.0]])
    assert u[greedy(Q, pref)[0]] == 0.15


# -- unreachable states and improper problems -------------------------------------------
def test_custom_driver_with_unreachable_states_gives_nan_and_count():
    # a driver who always reverses at full demand: states without forward momentum near
    # the obstacle can never stop there
    m = solve(DriverModel("reverser", [-0.45], [1.0]), penalty=False)
    assert 0 < m.excluded_states < m.J.size - 1
    assert int(np.isnan(m.J).sum()) == m.excluded_states
    assert np.all(np.isnan(m.policy[np.isnan(m.J)]))
    assert np.isfinite(m.mean_J)


def test_driver_that_never_stops_raises_solver_error():
    # v_d = 0.45 cannot be cancelled (u >= -0.30): the chair never comes to rest
    with pytest.raises(SolverError, match="proper policy"):
        solve(DriverModel("runaway", [0.45], [1.0]), penalty=False)


def test_reachability_gives_proper_initial_policy():
    model = build_model(make_grid(), DRIVERS["blind"], penalty=True)
    reach = reachability(model)
    assert reach.active.sum() == 4315
    assert reach.layers > 0
    assert np.all(reach.safe[reach.policy[reach.active], reach.active])


# -- drivers ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("values", "probs", "match"),
    [
        ([0.1, np.nan], [0.5, 0.5], "values"),
        ([0.1, np.inf], [0.5, 0.5], "values"),
        ([0.1, 0.2], [0.7, 0.7], "probabilities"),
        ([0.1, 0.2], [1.5, -0.5], "probabilities"),
        ([0.1, 0.2], [0.5, np.nan], "probabilities"),
        ([0.1, 0.2], [1.0], "probabilities"),
        ([], [], "values"),
    ],
)
def test_invalid_driver_distribution_raises(values, probs, match):
    with pytest.raises(ParameterError, match=match):
        DriverModel("bad", values, probs)


def test_unknown_driver_name_raises():
    with pytest.raises(ParameterError, match="driver"):
        solve("teenager")


def test_custom_driver_as_tuple_solves(maps):
    # the expert's distribution given as (values, probabilities) is the same model
    m = solve(([0.15, 0.30], [0.5, 0.5]), penalty=False)
    assert m.driver.name == "custom"
    np.testing.assert_array_equal(m.J, maps[("expert", False)].J)
    np.testing.assert_array_equal(m.policy, maps[("expert", False)].policy)


def test_blind_support_refinement_spans_refined_controls():
    g = make_grid(refine=2)
    d = DRIVERS["blind"].refined(g)
    np.testing.assert_allclose(d.values, g.u)
    assert d.probabilities == pytest.approx(np.full(g.n_u, 1 / g.n_u))


def test_refinement_at_r1_leaves_named_drivers_unchanged():
    g = make_grid()
    for d in DRIVERS.values():
        r = d.refined(g)
        np.testing.assert_allclose(r.values, d.values, atol=1e-12)
        np.testing.assert_allclose(r.probabilities, d.probabilities, atol=1e-12)


# -- terminal set -----------------------------------------------------------------------
def test_physical_terminal_equals_cell_on_paper_grid():
    g = make_grid()
    np.testing.assert_array_equal(TerminalSet("physical").mask(g), TerminalSet("cell").mask(g))


def test_physical_terminal_keeps_its_size_when_refined():
    g = make_grid(refine=2)
    mask = TerminalSet("physical").mask(g)
    assert mask.sum() == 6  # |v| <= dv1/2 = dv2 (3 speeds) × x_hi - x <= dx1/2 (2 positions)


# -- results and I/O --------------------------------------------------------------------
def test_save_load_round_trip(maps, tmp_path):
    m = maps[("blind", True)]
    path = m.save(tmp_path / "blind.npz")
    back = CostMap.load(path)
    np.testing.assert_array_equal(back.J, m.J)
    np.testing.assert_array_equal(back.policy, m.policy)
    assert back.driver.name == "blind"
    assert back.params == m.params
    assert back.trace == m.trace
    assert back.mean_J == m.mean_J


def test_to_csv_and_frame(maps, tmp_path):
    import pandas as pd

    m = maps[("expert", False)]
    m.to_csv(tmp_path / "e.csv")
    df = pd.read_csv(tmp_path / "e.csv")
    assert list(df.columns) == ["x", "v", "J", "u", "terminal"]
    assert len(df) == 4316
    np.testing.assert_allclose(df["J"].to_numpy(), m.J.ravel(), rtol=0, atol=0)


def test_J_at_exact_on_grid_nodes(maps):
    m = maps[("naughty", True)]
    X, V = np.meshgrid(m.x, m.v)
    np.testing.assert_array_equal(m.J_at(X, V), m.J)


def test_J_at_interpolates_and_clips(maps):
    m = maps[("expert", True)]
    xm = 0.5 * (m.x[3] + m.x[4])
    assert m.J_at(xm, m.v[5]) == pytest.approx(0.5 * (m.J[5, 3] + m.J[5, 4]))
    assert m.J_at(-1.0, 10.0) == m.J[-1, 0]


def test_write_maps_summary(tmp_path):
    msgs = []
    df = pytest.importorskip("pandas") and None
    from assistme_study.solver import write_maps

    df = write_maps(tmp_path, drivers=["expert"], penalties=[False], progress=msgs.append)
    assert (tmp_path / "expert_nopenalty_r1.npz").exists()
    assert (tmp_path / "expert_nopenalty_r1.csv").exists()
    assert (tmp_path / "summary.csv").exists()
    assert df.loc[0, "mean_J"] == pytest.approx(6.291, abs=5e-4)
    assert len(msgs) == 2


def test_import_does_not_load_matplotlib():
    import subprocess
    import sys

    code = "import sys, assistme_study.solver; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# -- pymdptoolbox -----------------------------------------------------------------------
def test_pymdptoolbox_value_iteration_agrees(maps, capsys):
    mdp = pytest.importorskip("mdptoolbox.mdp")
    import mdptoolbox.util

    m = maps[("expert", True)]
    model = build_model(make_grid(), DRIVERS["expert"], penalty=True)
    P = model.control_matrices()
    R = -np.repeat(model.cost.ravel()[:, None], len(P), axis=1)  # reward = -cost
    # pymdptoolbox 4.0b3 under numpy 2 may emit Deprecation/Runtime warnings from its own
    # code; the comparison is about its numbers, so they are silenced locally.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check, mdptoolbox.util.check = mdptoolbox.util.check, lambda *a, **k: None
        try:  # what skip_check=True does in newer pymdptoolbox
            vi = mdp.ValueIteration(P, R, 1.0, epsilon=1e-12, max_iter=100_000)
        finally:
            mdptoolbox.util.check = check
        vi.run()
    capsys.readouterr()  # discount 1 prints a warning line to stdout
    J = -np.asarray(vi.V).reshape(m.shape)
    np.testing.assert_allclose(J, m.J, rtol=0, atol=1e-8)


# -- refinement study, plots, ordering table --------------------------------------------
def test_refinement_study_cell_grows_physical_settles():
    # issue 3: blind driver, support refined: 8.6 -> 12.1 s at r = 1, 2 with the cell.
    # 12.07 is a regression value kept on purpose (issue 3's measurement); the refined map
    # itself is checked against the spec's Bellman equation and tie rule in
    # test_ref_solver.py::test_refined_map_is_the_spec_fixed_point
    from assistme_study.solver import refinement_study

    df = refinement_study("blind", refines=(1, 2)).set_index(["terminal", "refine"])
    assert df.loc[("cell", 1), "mean_J"] == pytest.approx(8.570, abs=5e-4)
    assert df.loc[("cell", 2), "mean_J"] == pytest.approx(12.07, abs=0.01)
    assert df.loc[("physical", 1), "mean_J"] == df.loc[("cell", 1), "mean_J"]
    assert df.loc[("physical", 2), "mean_J"] < df.loc[("cell", 2), "mean_J"]


def test_driver_ordering_table_states_both_orderings(maps):
    from assistme_study.solver import driver_ordering_table

    df = driver_ordering_table(maps)
    row = df[(df["driver"] == "expert") & ~df["penalty"]].iloc[0]
    assert row["model_ordering"] == "expert < blind < naughty"
    assert row["paper_ordering"] == "naughty < expert < blind"
    assert not row["agrees"]


@pytest.mark.parametrize("name", ["plot_cost_maps", "plot_cost_heatmaps", "plot_policies",
                                  "write_convergence"])
def test_plots_write_png(maps, tmp_path, name, small_figures):
    pytest.importorskip("matplotlib")
    from assistme_study.solver import plots

    path = getattr(plots, name)(maps, tmp_path / f"{name}.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{name}.png", f"{name}.svg"]


# -- topological (strong-component) policy evaluation -----------------------------------
@pytest.mark.parametrize(("driver", "penalty"), [("expert", True), ("blind", True),
                                                 ("naughty", True)])
def test_topological_evaluation_matches_lu(driver, penalty):
    from assistme_study.solver import evaluate_policy, policy_iteration

    model = build_model(make_grid(), DRIVERS[driver], penalty=penalty)
    reach = reachability(model)
    opt = policy_iteration(model, reach=reach).policy
    for pol in (reach.policy, np.where(reach.active, opt, reach.policy)):
        J, res = evaluate_policy(model, pol, reach.active)
        J_lu, res_lu = evaluate_policy(model, pol, reach.active, method="lu")
        assert res < 1e-12 and res_lu < 1e-12
        np.testing.assert_allclose(J, J_lu, rtol=0, atol=1e-10)


def test_topological_evaluation_of_cyclic_policy_is_exact():
    # the optimal expert policy with penalty has non-trivial strong components
    from scipy.sparse.csgraph import connected_components

    from assistme_study.solver import evaluate_policy, policy_iteration

    model = build_model(make_grid(), DRIVERS["expert"], penalty=True)
    reach = reachability(model)
    pol = policy_iteration(model, reach=reach).policy
    P = model.policy_matrix(np.where(reach.active, pol, 0))
    n_comp, _ = connected_components(P, directed=True, connection="strong")
    assert n_comp < model.n_states  # there is a cycle to handle
    J, res = evaluate_policy(model, pol, reach.active)
    Jz = np.nan_to_num(J).ravel()
    resid = (model.cost.ravel() + P @ Jz - Jz)[reach.active.ravel()]
    assert res < 1e-12
    assert np.abs(resid).max() < 1e-12


def test_solve_all_equals_solving_each_map_alone():
    # solve_all shares the grid and each driver's reachability between penalty settings
    both = solve_all(drivers=("blind",))
    for pen in (False, True):
        alone = solve("blind", penalty=pen)
        np.testing.assert_array_equal(both[("blind", pen)].J, alone.J)
        np.testing.assert_array_equal(both[("blind", pen)].policy, alone.policy)
        assert both[("blind", pen)].trace == alone.trace
