"""Monte Carlo power: rejection counts equal a study-by-study recomputation with the
single-study functions, sizes under H0 match exact enumeration, Wilson intervals match
statsmodels, results do not depend on the engine, the cache resumes a sweep."""

import itertools
import json

import numpy as np
import pandas as pd
import pytest

import assistme_study as am
from assistme_study import power as pw
from assistme_study.errors import DataError, ParameterError
from assistme_study.stats import durbin_conover, exact_friedman_pvalue, friedman

PAPER = "data/paper_trials_long.csv"


def frame_from_blocks(blocks, conds=("NA", "RB", "ASC")):
    rows = []
    for i, b in enumerate(blocks):
        for j, c in enumerate(conds):
            rows.append({"participant": f"p{i}", "condition": c, "time_s": float(b[j, 0]),
                         "collisions": float(b[j, 1])})
    return am.trials_from_frame(pd.DataFrame(rows))


def synthetic(b=30, seed=0):
    rng = np.random.default_rng(seed)
    t = 100 + rng.normal(size=(b, 3)) * 10 + np.array([0, 8, 4])
    c = rng.poisson(1.0, size=(b, 3))
    return np.stack([t, c], axis=-1)


def test_wilson_matches_statsmodels():
    from statsmodels.stats.proportion import proportion_confint

    for x, n in [(0, 20), (3, 20), (20, 20), (1337, 2000), (1, 7)]:
        lo, hi = pw.wilson_interval(x, n)
        ref = proportion_confint(x, n, alpha=0.05, method="wilson")
        assert float(lo) == pytest.approx(ref[0], abs=1e-12)
        assert float(hi) == pytest.approx(ref[1], abs=1e-12)


def long_of(x, conds):
    b, k = x.shape
    return pd.DataFrame({"participant": np.repeat(np.arange(b), k),
                         "condition": pd.Categorical(np.tile(conds, b), categories=conds),
                         "y": x.ravel()})


def documented_indices(rng, B, m, n, uncertainty):
    """The module's documented draws of the blocks of m studies of n."""
    if uncertainty == "none":
        return rng.integers(0, B, size=(m, n))
    w = rng.dirichlet(np.ones(B), size=m)
    u = rng.random((m, n))
    cw = np.cumsum(w, axis=1)
    return np.array([[min(int(np.sum(cw[s] <= u[s, i])), B - 1) for i in range(n)]
                     for s in range(m)])


@pytest.mark.parametrize(("null", "uncertainty"), [(False, "none"), (True, "none"),
                                                   (False, "bayesian-bootstrap")])
def test_counts_equal_study_by_study_recomputation(null, uncertainty):
    # the documented streams: SeedSequence(seed, spawn_key=(n, chunk, null)), then
    # integers(0, B, (m, n)) for the blocks (or Dirichlet weights and uniforms) and, under
    # H0, argsort(random((m, n, k)))
    blocks = synthetic(12)
    trials = frame_from_blocks(blocks)
    n, studies, chunk, seed, level = 5, 10, 6, 7, 0.1
    res = pw.power(trials, participants=[n], studies=studies, chunk_size=chunk, seed=seed,
                   level=level, null=null, p_adjust="holm", alpha=5, method="monte-carlo",
                   max_studies=studies, source_uncertainty=uncertainty)
    conds = ["NA", "RB", "ASC"]
    expect = {}
    for c in range(2):
        m = min(chunk, studies - c * chunk)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(n, c, int(null))))
        idx = documented_indices(rng, len(blocks), m, n, uncertainty)
        order = np.argsort(rng.random((m, n, 3)), axis=-1) if null else None
        for s in range(m):
            x = blocks[idx[s]]
            if null:
                x = np.stack([x[i, order[s, i]] for i in range(n)])
            for metric, v in (("score", x[..., 0] + 5 * x[..., 1]), ("time", x[..., 0]),
                              ("collisions", x[..., 1])):
                f = friedman(long_of(v, conds), dv="y", exact=False)
                ex = exact_friedman_pvalue(v)[0]
                ph = durbin_conover(long_of(v, conds), dv="y", p_adjust="holm").table
                hits = {("chi2", ""): f.pvalue, ("exact", ""): ex,
                        ("iman-davenport", ""): f.f_pvalue}
                for a, bb, p in zip(ph["a"], ph["b"], ph["p_adj"], strict=True):
                    hits[("conover", f"{a}-{bb}")] = p
                for key, p in hits.items():
                    expect[(metric, *key)] = expect.get((metric, *key), 0) + (p <= level)
    got = {(r.metric, r.test, r.pair): r.rejections for r in res.rows.itertuples()}
    assert got == expect


def test_chi2_size_at_n4_matches_exact_enumeration():
    # P(chi2_F >= 5.991) under H0 for b = 4, k = 3 without ties, by enumerating (3!)^4
    perms = list(itertools.permutations([1, 2, 3]))
    hits = 0
    for arr in itertools.product(perms, repeat=4):
        R = np.sum(arr, axis=0)
        chi2 = 12 / (4 * 3 * 4) * (R**2).sum() - 3 * 4 * 4
        hits += chi2 >= 5.991464547107979
    size = hits / 6**4                                       # 0.0694, not 0.05
    trials = frame_from_blocks(synthetic(40, seed=3))
    res = pw.power(trials, participants=[4], studies=4000, null=True, metrics="time",
                   tests="chi2,exact", seed=2, method="monte-carlo")
    row = res.rows.set_index("test").loc["chi2"]
    assert row.ci_low <= size <= row.ci_high
    assert size > 0.06                                     # the approximation is liberal
    ex = res.rows.set_index("test").loc["exact"]
    assert ex.ci_low <= 0.05                               # exact test keeps its level


def test_power_monotone_effect_and_min_n_is_decided():
    blocks = synthetic(60, seed=1)
    blocks[:, 1, 0] += 15                                   # RB much slower: a real effect
    res = pw.power(frame_from_blocks(blocks), participants=[4, 8, 16], studies=300,
                   max_studies=4800, metrics="time", tests="chi2", seed=1, method="monte-carlo")
    p = res.rows["power"].to_numpy()
    assert (res.rows["method"] == "monte-carlo").all()
    assert p[0] < p[-1] and p[-1] > 0.95
    for r in res.min_n.itertuples():
        rows = res.rows.sort_values("n")
        above = rows.loc[rows["ci_low"] >= r.target, "n"]
        below = rows.loc[rows["ci_high"] < r.target, "n"]
        # every size lies on one side of the target unless the cap was reached
        for row in rows.itertuples():
            straddles = row.ci_low < r.target <= row.ci_high
            assert not straddles or row.studies == 4800
        if r.bound in ("exact", "at_most"):
            assert r.n == above.min() and set(rows.n[rows.n < r.n]) <= set(below)
            assert (r.bound == "at_most") == (r.n == 4)
        elif r.bound == "not_reached":
            assert len(below) == 3


@pytest.mark.parametrize("method", ["monte-carlo", "auto"])
def test_sizes_are_independent_of_the_other_sizes_in_the_sweep(method):
    a = pw.power(PAPER, participants=[6, 8], studies=300, seed=4, metrics="collisions",
                 method=method)
    b = pw.power(PAPER, participants=[8], studies=300, seed=4, metrics="collisions",
                 method=method)
    pd.testing.assert_frame_equal(a.rows[a.rows.n == 8].reset_index(drop=True), b.rows)


def test_json_keys_and_am_power_callable_after_module_import():
    import assistme_study.power  # noqa: F401 - makes the package attribute the module

    res = am.power(PAPER, participants=[4, 6], studies=20, max_studies=20, seed=1)
    d = res.to_dict()
    for key in ("level", "alpha", "tests", "metrics", "rows", "min_n", "seed", "engine",
                "source_uncertainty", "max_studies"):
        assert key in d
    assert d["source_uncertainty"] == "bayesian-bootstrap"       # the default for trials
    assert set(d["rows"][0]) >= {"n", "metric", "test", "studies", "rejections", "power",
                                 "ci_low", "ci_high", "method", "degenerate",
                                 "power_excluding_degenerate"}
    assert set(d["min_n"][0]) >= {"metric", "test", "target", "n", "bound"}
    assert {r["method"] for r in d["rows"]} == {"exact", "monte-carlo"}
    for r in d["rows"]:                       # an exact row has no Monte Carlo counts
        assert (r["studies"] is None) == (r["method"] == "exact") == (r["degenerate"] is None)
    json.dumps(d, allow_nan=False)
    assert d["tests"] == list(pw.TESTS) and d["metrics"] == list(pw.METRIC_NAMES)


def test_cache_resumes_an_interrupted_sweep(tmp_path, monkeypatch):
    kw = dict(participants=[4, 6], studies=100, chunk_size=25, seed=3, metrics="collisions",
              method="monte-carlo", max_studies=100)
    ref = pw.power(PAPER, **kw)
    calls = []
    real = pw.run_chunk

    def counting(*a):
        calls.append(a[2:4])
        return real(*a)

    monkeypatch.setattr(pw, "run_chunk", counting)

    def stop(done, total):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        pw.power(PAPER, cache=tmp_path, progress=stop, **kw)
    assert len(list(tmp_path.glob("*.json"))) == 3
    calls.clear()
    res = pw.power(PAPER, cache=tmp_path, **kw)
    assert len(calls) == 8 - 3                              # only the missing chunks ran
    pd.testing.assert_frame_equal(res.rows, ref.rows)
    calls.clear()
    pw.power(PAPER, cache=tmp_path, **kw)
    assert calls == []


def test_dask_local_cluster_gives_the_same_bytes():
    pytest.importorskip("distributed")
    # rounds (60 -> 120 -> 240 studies) and an exact size: the rounds depend only on the
    # counts of the rounds before, not on the order in which the chunks finish
    kw = dict(participants=[4, 8], studies=60, max_studies=240, chunk_size=20, seed=5,
              metrics="score,collisions", method="monte-carlo", tests="chi2,conover")

    def blob(r):
        d = r.to_dict()
        d.pop("engine")
        return json.dumps(d, sort_keys=True).encode()

    local = pw.power(PAPER, **kw)
    one = pw.power(PAPER, workers=1, processes=False, **kw)
    two = pw.power(PAPER, workers=2, processes=False, **kw)
    assert blob(local) == blob(one) == blob(two)
    assert two.engine.startswith("dask LocalCluster (2 workers)")
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster:
        there = pw.power(PAPER, scheduler=cluster.scheduler_address, **kw)
    assert blob(there) == blob(local) and there.engine.startswith("dask (")


@pytest.mark.parametrize(("kwargs", "exc", "match"), [
    ({"participants": [1]}, ParameterError, "participants must be whole numbers >= 2"),
    ({"studies": 0}, ParameterError, "studies must be"),
    ({"metrics": "speed"}, ParameterError, "metrics must be among"),
    ({"tests": "anova"}, ParameterError, "tests must be among"),
    ({"level": 1.0}, ParameterError, r"level must be in \(0, 1\)"),
    ({"level": 0}, ParameterError, r"level must be in \(0, 1\)"),
    ({"alpha": -1}, ParameterError, "alpha must be a finite number >= 0"),
    ({"p_adjust": "sidak"}, ParameterError, "p_adjust must be one of"),
    ({"pairs": ["NA-XX"]}, ParameterError, "not a pair of the conditions"),
    ({"max_studies": 5}, ParameterError, r"max_studies must be >= studies \(10\)"),
    ({"source_uncertainty": "jackknife"}, ParameterError, "source_uncertainty must be one"),
    ({"method": "fast"}, ParameterError, "method must be one of auto, exact, monte-carlo"),
    ({"participants": [10**10]}, ParameterError,
     r"participants: 10,000,000,000 per study is above the cap of 10,000 \(.* TiB"),
    ({"studies": 10**11}, ParameterError,
     r"studies: 100,000,000,000 studies per size is above the cap of 10,000,000 \(the "
     r"sweep would simulate about 1e\+13 participants\)"),
    ({"max_studies": 10**11}, ParameterError, "max_studies: .* above the cap of 10,000,000"),
    ({"participants": [10_000], "chunk_size": 10_000}, ParameterError,
     r"chunk_size: a chunk of 10,000 studies of 10,000 participants x 3 conditions needs "
     r"about .* GiB of memory; the cap is 2\.0 GiB"),
    ({"participants": [5000, 6000, 7000], "max_studies": 10**6}, ParameterError,
     r"max_studies: up to 1,000,000 studies per size would draw about 1\.6e\+11 .* the "
     r"cap is 1e\+10"),
    ({"pool_size": 10**9}, ParameterError, "pool_size: 1,000,000,000 is above the cap"),
    ({"scheduler": "tcp://[::1"}, ParameterError,
     r"scheduler: 'tcp://\[::1' is not a valid address \(Invalid IPv6 URL\)"),
    ({"scheduler": "file:///x"}, ParameterError,
     "scheduler: file:// is not a protocol a Dask scheduler listens on"),
    ({"scheduler": "tcp://host:99999"}, ParameterError, "is not a valid address"),
    ({"scheduler": "tcp://:8786"}, ParameterError, "names no host"),
    ({"scheduler": "host:8786"}, ParameterError, "scheduler must be an address such as"),
    ({"method": "exact", "participants": [40], "null": True}, ParameterError,
     r"method: exact at n = 40 \(score\) has [\d,]+ compositions, above the cap"),
    ({"timeout": 0}, ParameterError, "timeout must be a number of seconds"),
])
def test_bad_parameters(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        pw.power(PAPER, **{"studies": 10, **kwargs})


def test_fewer_than_two_complete_blocks(tmp_path):
    f = tmp_path / "one.csv"
    f.write_text("participant,condition,time_s,collisions\n1,NA,100,0\n1,RB,110,1\n"
                 "1,ASC,105,0\n2,NA,100,0\n")
    with pytest.raises(DataError, match="need at least 2 complete blocks"):
        pw.power(str(f), studies=10)


def test_pool_without_simulator_is_one_clear_error():
    import importlib.util

    if importlib.util.find_spec("assistme_study.sim") is not None:
        pytest.skip("the simulated pool is installed")
    with pytest.raises(ParameterError, match="simulated participant pool"):
        pw.power(pool="impaired", studies=10)


def test_pool_adapter_simulates_once_and_resamples(monkeypatch):
    # the interface of the simulated pool (issue 13): simulate_study(participants=, seed=,
    # pool=) -> object with .trials (a TrialTable)
    import sys
    import types

    calls = []

    def simulate_study(*, participants, seed, pool):
        calls.append((participants, seed, pool))
        rng = np.random.default_rng(seed)
        blocks = np.stack([100 + rng.normal(size=(participants, 3)) * 5 + [0, 9, 4],
                           rng.poisson(0.5, size=(participants, 3))], axis=-1)
        return types.SimpleNamespace(trials=frame_from_blocks(blocks))

    fake = types.ModuleType("assistme_study.sim")
    fake.simulate_study = simulate_study
    monkeypatch.setitem(sys.modules, "assistme_study.sim", fake)
    res = pw.power(pool="impaired", participants=[4, 8], studies=100, pool_size=300, seed=9,
                   metrics="time", tests="chi2")
    assert calls == [(300, 9, "impaired")]
    assert res.source.startswith("simulated pool impaired (300 participants, seed 9)")
    assert res.rows["power"].iloc[-1] > res.rows["power"].iloc[0]


def test_pairs_with_hyphenated_labels():
    trials = frame_from_blocks(synthetic(8), conds=("NA", "ASC-2D", "RB"))
    res = pw.power(trials, participants=[4], studies=20, tests="conover", metrics="time",
                   pairs=["ASC-2D-NA", "RB-ASC-2D"])
    assert res.rows["pair"].tolist() == ["NA-ASC-2D", "ASC-2D-RB"]
