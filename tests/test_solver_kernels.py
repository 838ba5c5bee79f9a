"""The compiled solver kernels against the NumPy reference implementation.

The kernels (``assistme_study/solver/_kernels.c``) are an optional accelerator; every
test here runs both backends on the same model and requires the same reachability sets,
initial policy, policies, iteration counts and traces, and values to rounding. Where the
kernels are not built these tests skip; the NumPy backend is then still checked against the
independent spec implementation (tests/test_ref_solver.py runs every reference test on both
backends, skipping only "c" when it is unavailable).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from assistme_study.errors import ParameterError, SolverError
from assistme_study.solver import (
    DRIVERS,
    DriverModel,
    TerminalSet,
    _fast,
    backend_status,
    build_model,
    evaluate_policy,
    make_grid,
    reachability,
    solve,
    solve_all,
)
from assistme_study.solver import iterate as it

needs_kernels = pytest.mark.skipif(not _fast.available(), reason=_fast.status())


def test_kernels_are_built_where_a_compiler_exists(monkeypatch):
    # `make install` compiles them when cc is present: a missing or stale build must not
    # pass silently (the solver would quietly fall back to the slower NumPy path)
    monkeypatch.delenv("ASSISTME_SOLVER_BACKEND", raising=False)
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler: the NumPy backend is expected")
    assert _fast.available(), backend_status()
    assert backend_status().startswith("compiled kernels")


def _assert_same_map(a, b, atol=1e-10):
    np.testing.assert_allclose(a.J, b.J, rtol=0, atol=atol)
    np.testing.assert_array_equal(a.policy, b.policy)
    assert a.iterations == b.iterations
    assert [t["changed"] for t in a.trace] == [t["changed"] for t in b.trace]
    np.testing.assert_allclose([t["mean_J"] for t in a.trace],
                               [t["mean_J"] for t in b.trace], rtol=1e-12)
    assert a.excluded_states == b.excluded_states
    assert a.residual < 1e-12 and b.residual < 1e-12


@needs_kernels
def test_six_paper_maps_identical_across_backends():
    c = solve_all(backend="c")
    ref = solve_all(backend="numpy")
    for key in ref:
        assert c[key].backend == "c" and ref[key].backend == "numpy"
        _assert_same_map(c[key], ref[key])


@needs_kernels
@pytest.mark.parametrize(
    ("driver", "penalty", "refine", "kwargs"),
    [
        ("expert", True, 2, {}),
        ("blind", False, 2, {}),
        ("naughty", True, 2, {"terminal": "physical"}),
        ("blind", True, 2, {"refine_support": True}),
    ],
)
def test_refined_maps_identical_across_backends(driver, penalty, refine, kwargs):
    c = solve(driver, penalty=penalty, refine=refine, backend="c", **kwargs)
    ref = solve(driver, penalty=penalty, refine=refine, backend="numpy", **kwargs)
    _assert_same_map(c, ref)


@needs_kernels
@pytest.mark.parametrize("driver", ["expert", "blind", "naughty"])
def test_reachability_identical_across_backends(driver):
    model = build_model(make_grid(refine=2), DRIVERS[driver], penalty=True)
    a = reachability(model, backend="c")
    b = reachability(model, backend="numpy")
    for field in ("active", "excluded", "safe", "policy", "layer"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert a.layers == b.layers


@needs_kernels
def test_excluded_states_identical_across_backends():
    # a driver who always reverses: S shrinks, not every control is safe (the kernels'
    # general path, not the all-safe shortcut)
    drv = DriverModel("reverser", [-0.45], [1.0])
    model = build_model(make_grid(), drv, penalty=False)
    a = reachability(model, backend="c")
    b = reachability(model, backend="numpy")
    assert a.excluded.any() and not a.safe.all()
    for field in ("active", "excluded", "safe", "policy", "layer"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    _assert_same_map(solve(drv, penalty=False, backend="c"),
                     solve(drv, penalty=False, backend="numpy"))


@needs_kernels
def test_value_iteration_identical_across_backends():
    c = solve("naughty", penalty=True, method="value", backend="c")
    ref = solve("naughty", penalty=True, method="value", backend="numpy")
    np.testing.assert_allclose(c.J, ref.J, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(c.policy, ref.policy)
    # its stop rule reads sup-norm changes near 1e-12, where the two Bellman operators'
    # rounding differs: the count may move by a few of its ~360 iterations
    assert abs(c.iterations - ref.iterations) <= 5


def _first_down_policy(model, reach):
    """The BFS policy that takes the first control (in preference order) that can lower
    the layer: proper, and for the blind driver one giant cyclic component."""
    layer = reach.layer.ravel()
    succ_layer = layer[model.post_index]
    ks = np.flatnonzero(model.driver.probabilities > 0)
    down = np.zeros((model.grid.n_u, model.n_states), dtype=bool)
    for k in ks:
        down |= succ_layer[model.c_index[:, k]] < layer
    down &= reach.safe.reshape(model.grid.n_u, -1)
    pref = model.preference
    pol = pref[np.argmax(down[pref], axis=0)]
    return np.where(reach.active.ravel(), pol, pref[0]).reshape(model.shape)


@needs_kernels
def test_large_cyclic_component_is_solved_exactly():
    # 3,229 of the 4,315 states form one strongly connected component: the kernel's
    # Gauss-Seidel branch, checked against a sparse LU
    model = build_model(make_grid(), DRIVERS["blind"], penalty=True)
    reach = reachability(model)
    pol = _first_down_policy(model, reach)
    kern = _fast.Kernels(model)
    kern.bind(reach.active, reach.safe)
    x = np.zeros(model.n_states)
    status, res, total, stats = kern.evaluate(pol.ravel().astype(np.int32), x, 1e-12, 10**9)
    assert status == 0 and res < 1e-12
    assert stats[1] > 3000 and stats[2] > 0  # one large component, Gauss-Seidel sweeps
    J_lu, res_lu = evaluate_policy(model, pol, reach.active, method="lu")
    assert res_lu < 1e-12
    np.testing.assert_allclose(x.reshape(model.shape)[reach.active], J_lu[reach.active],
                               rtol=0, atol=1e-10)
    assert total == pytest.approx(J_lu[reach.active].sum(), rel=1e-13)


@needs_kernels
def test_gauss_seidel_budget_falls_back_to_numpy(monkeypatch):
    # with no work budget the kernel hands the large component back: the NumPy path
    # evaluates it, the kernel carries on; the map is unchanged
    model = build_model(make_grid(), DRIVERS["blind"], penalty=True)
    reach = reachability(model)
    pol = _first_down_policy(model, reach)
    reach = it.Reachability(reach.active, reach.excluded, reach.safe, pol, reach.layers,
                            reach.layer)
    ref = it.policy_iteration(model, reach=reach, backend="numpy")
    monkeypatch.setattr(it, "_GS_WORK_PER_STATE", 0)
    calls = []
    real = it._evaluate

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(it, "_evaluate", spy)
    c = it.policy_iteration(model, reach=reach, backend="c")
    assert calls  # the fallback ran
    np.testing.assert_allclose(c.J, ref.J, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(c.policy, ref.policy)
    assert [t["changed"] for t in c.trace] == [t["changed"] for t in ref.trace]
    assert [t["iteration"] for t in c.trace] == list(range(1, c.iterations + 1))


@needs_kernels
def test_kernel_reports_improper_policies():
    # one demand 0.15 and control -0.15: at rest the chair stays where it is forever
    drv = DriverModel("creeper", [0.15], [1.0])
    model = build_model(make_grid(), drv, penalty=False)
    reach = reachability(model)
    kern = _fast.Kernels(model)
    kern.bind(reach.active, reach.safe)
    a_stop = int(np.flatnonzero(np.isclose(model.grid.u, -0.15))[0])
    pol = reach.policy.copy()
    j0 = int(np.flatnonzero(model.grid.v == 0)[0])
    pol[j0, 10] = a_stop  # (x_10, 0) -> itself with probability 1
    status, *_ = kern.evaluate(pol.ravel().astype(np.int32), np.zeros(model.n_states),
                               1e-12, 10**9)
    assert status == 2
    # the public path turns it into a SolverError, like the NumPy path
    with pytest.raises(SolverError, match="improper"):
        it._pi_compiled(model, it.Reachability(reach.active, reach.excluded, reach.safe,
                                               pol, reach.layers, reach.layer), 5, "auto")
    with pytest.raises(SolverError, match="improper"):
        evaluate_policy(model, pol, reach.active)


@needs_kernels
def test_kernel_reports_a_policy_leaving_the_solvable_set():
    drv = DriverModel("reverser", [-0.45], [1.0])
    model = build_model(make_grid(), drv, penalty=False)
    reach = reachability(model)
    unsafe = np.argwhere(~reach.safe & reach.active[None])
    a, j, i = unsafe[0]
    pol = reach.policy.copy()
    pol[j, i] = a
    kern = _fast.Kernels(model)
    kern.bind(reach.active, reach.safe)
    status, *_ = kern.evaluate(pol.ravel().astype(np.int32), np.zeros(model.n_states),
                               1e-12, 10**9)
    assert status == 1


def test_numpy_backend_from_the_environment(monkeypatch):
    monkeypatch.setenv("ASSISTME_SOLVER_BACKEND", "numpy")
    m = solve("expert", penalty=False)
    assert m.backend == "numpy"
    assert "NumPy" in backend_status()
    import spec_reference as ref  # the spec's value iteration, not a value of this code

    g = ref.grid(m.params)
    r = ref.value_iteration(g, [0.15, 0.30], [0.5, 0.5], penalty=False)  # spec §4 expert
    np.testing.assert_allclose(m.J, r.J, rtol=1e-10, atol=1e-9)
    np.testing.assert_array_equal(m.policy, r.policy)


def test_backend_parameter_is_validated(monkeypatch):
    with pytest.raises(ParameterError, match="backend"):
        solve("expert", backend="fortran")
    monkeypatch.setattr(_fast, "_load", lambda: (None, "not built"))
    with pytest.raises(ParameterError, match="compiled kernels"):
        solve("expert", backend="c")
    m = solve("expert", penalty=False)  # auto: falls back to NumPy
    assert m.backend == "numpy"


@needs_kernels
def test_saved_map_records_its_backend(tmp_path):
    from assistme_study.solver import CostMap

    m = solve("blind", penalty=False, terminal=TerminalSet("physical"))
    back = CostMap.load(m.save(tmp_path / "m.npz"))
    assert back.backend == m.backend == "c"


def _two_cycle_model():
    """Four states: from (0, 0) and (0, 1) control 0 keeps the row and swaps the column
    (a closed two-state class), control 1 heads for the terminal state (1, 1)."""
    import types

    from assistme_study.solver.model import MDPModel

    grid = types.SimpleNamespace(n_x=2, n_v=2, n_u=2, shape=(2, 2), n_states=4)
    X = np.array([[1, 0], [1, 1]])
    V_next = np.array([[0, 1], [1, 1]])  # requested speed 0: same row, 1: row 1
    c_index = np.array([[0], [1]])
    mix = np.eye(2)
    term = np.array([[False, False], [False, True]])
    cost = np.where(term, 0.0, 1.0)
    return MDPModel(grid, DriverModel("one", [0.0], [1.0]), False, 0.0, None, X,
                    np.array([0.0, 1.0]), c_index, V_next, mix, term, cost, np.array([0, 1]))


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_closed_class_is_reported_as_singular(backend):
    # found by a reviewer's fuzzing: the NumPy path used to return huge finite values
    # for a closed class inside a non-trivial strong component
    if backend == "c" and not _fast.available():
        pytest.skip(_fast.status())
    model = _two_cycle_model()
    reach = reachability(model, backend=backend)
    assert reach.active.sum() == 3  # every state can reach the terminal state
    pol = np.array([[0, 0], [0, 0]])  # (0,0) <-> (0,1) forever
    if backend == "numpy":
        with pytest.raises(SolverError, match="never reaches"):
            evaluate_policy(model, pol, reach.active)
    else:
        kern = _fast.Kernels(model)
        kern.bind(reach.active, reach.safe)
        status, res, _, _ = kern.evaluate(pol.ravel().astype(np.int32), np.zeros(4), 1e-12,
                                          10**6)
        assert status == 2 and np.isnan(res)
    # policy iteration from the proper BFS policy solves it: J = 2 steps, 1 step, 1 step
    res = it.policy_iteration(model, reach=reach, backend=backend)
    np.testing.assert_allclose(res.J, [[1.0, 2.0], [1.0, 0.0]])


@needs_kernels
def test_kernel_wrappers_check_their_arrays():
    model = build_model(make_grid(), DRIVERS["expert"], penalty=True)
    reach = reachability(model)
    kern = _fast.Kernels(model)
    kern.bind(reach.active, reach.safe)
    pol = reach.policy.ravel().astype(np.int32)
    x = np.zeros(model.n_states)
    with pytest.raises(ValueError, match="int32"):
        kern.evaluate(pol.astype(np.int64), x, 1e-12, 10**6)
    with pytest.raises(ValueError, match="float64"):
        kern.evaluate(pol, x.astype(np.float32), 1e-12, 10**6)
    with pytest.raises(ValueError, match="entries"):
        kern.evaluate(pol, x[:-1].copy(), 1e-12, 10**6)
    bad = pol.copy()
    bad[np.flatnonzero(reach.active.ravel())[0]] = model.grid.n_u
    with pytest.raises(ValueError, match="control indices"):
        kern.evaluate(bad, x, 1e-12, 10**6)
    with pytest.raises(ValueError, match="control indices"):
        kern.policy_iteration(bad, x, 1e-12, 1e-12, 10**6, 5)
    with pytest.raises(ValueError, match="qmin"):
        kern.improve(x, pol, np.zeros(3), 1e-12)
